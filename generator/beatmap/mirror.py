"""Left-handed mirroring, as the game's left-handed mode does it.

Lanes flip around the grid centre (note/bomb x → 3 − x, exact lane position pos_x → 3 − pos_x, wall
left edge x → 3 − x − (w − 1)), colours swap (red ↔ blue), horizontal cut directions swap (left ↔ right,
up-left ↔ up-right, down-left ↔ down-right; up, down and dot stay) and angles (v3 angle offsets, chain
link slopes) change sign. Objects are re-sorted by (time, x, y). Mirroring twice gives the original map.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .types import Beatmap, Bombs, ColorNotes, Walls

MIRROR_DIRECTION = np.array([0, 1, 3, 2, 5, 4, 7, 6, 8], dtype=np.int64)


def mirror(bm: Beatmap) -> Beatmap:
    """The left-handed version of ``bm`` (a new Beatmap; ``bm`` is unchanged)."""
    n = bm.notes
    d = np.where((n.direction >= 0) & (n.direction <= 8), n.direction, 0)
    direction = np.where((n.direction >= 0) & (n.direction <= 8), MIRROR_DIRECTION[d], n.direction)
    pos_x = 3.0 - n.pos_x
    nx = 3 - n.x
    order = np.lexsort((n.y, nx, n.time))
    notes = ColorNotes(
        time=n.time[order],
        beat=n.beat[order],
        x=nx[order],
        y=n.y[order],
        color=(1 - n.color)[order],
        direction=direction[order],
        angle=(-n.angle)[order] + 0.0,
        kind=n.kind[order],
        pos_x=pos_x[order],
        pos_y=n.pos_y[order],
    )
    b = bm.bombs
    bx = 3 - b.x
    order = np.lexsort((b.y, bx, b.time))
    bombs = Bombs(time=b.time[order], beat=b.beat[order], x=bx[order], y=b.y[order])
    w = bm.walls
    wx = 3 - w.x - (w.w - 1)
    order = np.lexsort((w.y, wx, w.time))
    walls = Walls(
        time=w.time[order],
        beat=w.beat[order],
        duration=w.duration[order],
        x=wx[order],
        y=w.y[order],
        w=w.w[order],
        h=w.h[order],
    )
    meta = dict(bm.metadata)
    meta["left_handed"] = not bm.metadata.get("left_handed", False)
    if "arc_tail_notes" in meta:  # indices follow the notes through the re-sort
        inv = np.empty_like(order := np.lexsort((n.y, nx, n.time)))
        inv[order] = np.arange(order.shape[0])
        meta["arc_tail_notes"] = sorted(inv[np.asarray(meta["arc_tail_notes"], dtype=np.int64)].tolist())
    return dataclasses.replace(bm, notes=notes, bombs=bombs, walls=walls, metadata=meta)
