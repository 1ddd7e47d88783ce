"""Difficulty files of format v3 (``version`` 3.x).

``colorNotes`` {b, x, y, c, d, a}, ``bombNotes`` {b, x, y}, ``obstacles`` {b, d, x, y, w, h},
``burstSliders`` (chains) {b, x, y, c, d, tb, tx, ty, sc, s}, ``sliders`` (arcs) {b, c, x, y, d, tb, tx, ty,
...}, ``bpmEvents`` {b, m}. The angle offset ``a`` defaults to 0 when absent (the game's loader fills
missing numbers with 0; ``a`` is often omitted by tools); every other field is required.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generator.errors import MapError

from ._fields import check_range, column, get, items
from ._raw import MAX_CHAIN_SEGMENTS, MAX_SQUISH, RawObjects, none_as_dot


def check_notes(
    c: np.ndarray, d: np.ndarray, f: Path, path: str, ckey: str = "c", dkey: str = "d", rows: np.ndarray | None = None
) -> None:
    """Colour 0/1 and cut direction 0-9 (``rows`` maps positions back to file indices for messages).

    9 is the game's ``NoteCutDirection.None``; readers turn it into 8 (any direction), see _raw.py.
    """
    for arr, key, hi, what in ((c, ckey, 1, "colour 0 or 1"), (d, dkey, 9, "cut direction 0-9")):
        bad = np.flatnonzero((arr < 0) | (arr > hi))
        if bad.size:
            i = int(bad[0]) if rows is None else int(rows[bad[0]])
            raise MapError(f"expected {what}, found {arr[bad[0]]}", file=f, field=f"{path}[{i}].{key}")


def check_chains(sc: np.ndarray, s: np.ndarray, f: Path, path: str, key: str, skey: str = "s") -> None:
    check_range(sc, 1, MAX_CHAIN_SEGMENTS, f, path, key, f"a segment count 1-{MAX_CHAIN_SEGMENTS}")
    check_range(s, -MAX_SQUISH, MAX_SQUISH, f, path, skey, f"a squish factor within ±{MAX_SQUISH}")


def parse_v3(d: dict, f: Path) -> RawObjects:
    raw = RawObjects(version=get(d, "version", f, "", "str"))
    rows = items(d, "colorNotes", f)
    raw.note_beat = column(rows, "b", f, "colorNotes")
    raw.note_x = column(rows, "x", f, "colorNotes", "int")
    raw.note_y = column(rows, "y", f, "colorNotes", "int")
    raw.note_c = column(rows, "c", f, "colorNotes", "int")
    raw.note_d = column(rows, "d", f, "colorNotes", "int")
    raw.note_a = column(rows, "a", f, "colorNotes", default=0)
    check_notes(raw.note_c, raw.note_d, f, "colorNotes")
    none_as_dot(raw)

    rows = items(d, "bombNotes", f)
    raw.bomb_beat = column(rows, "b", f, "bombNotes")
    raw.bomb_x = column(rows, "x", f, "bombNotes", "int")
    raw.bomb_y = column(rows, "y", f, "bombNotes", "int")

    rows = items(d, "obstacles", f)
    raw.wall_beat = column(rows, "b", f, "obstacles")
    raw.wall_dur = column(rows, "d", f, "obstacles")
    raw.wall_x = column(rows, "x", f, "obstacles", "int")
    raw.wall_y = column(rows, "y", f, "obstacles", "int")
    raw.wall_w = column(rows, "w", f, "obstacles", "int")
    raw.wall_h = column(rows, "h", f, "obstacles", "int")

    rows = items(d, "burstSliders", f)
    ch = {
        k: column(rows, src, f, "burstSliders", kind)
        for k, src, kind in (
            ("hb", "b", "number"),
            ("hx", "x", "int"),
            ("hy", "y", "int"),
            ("c", "c", "int"),
            ("hd", "d", "int"),
            ("tb", "tb", "number"),
            ("tx", "tx", "int"),
            ("ty", "ty", "int"),
            ("sc", "sc", "int"),
            ("s", "s", "number"),
        )
    }
    ch["ha"] = np.zeros_like(ch["hb"])
    check_notes(ch["c"], ch["hd"], f, "burstSliders")
    check_chains(ch["sc"], ch["s"], f, "burstSliders", "sc")
    raw.chains = ch

    rows = items(d, "sliders", f)
    raw.arcs = {
        k: column(rows, src, f, "sliders", kind)
        for k, src, kind in (
            ("hb", "b", "number"),
            ("hx", "x", "int"),
            ("hy", "y", "int"),
            ("c", "c", "int"),
            ("tb", "tb", "number"),
            ("tx", "tx", "int"),
            ("ty", "ty", "int"),
        )
    }

    rows = items(d, "bpmEvents", f)
    if rows:
        raw.bpm_beats = column(rows, "b", f, "bpmEvents")
        raw.bpm_values = column(rows, "m", f, "bpmEvents")
        raw.meta["bpm_events"] = [{"beat": float(b), "bpm": float(m)} for b, m in zip(raw.bpm_beats, raw.bpm_values)]
    raw.meta["rotation_events"] = len(d.get("rotationEvents") or []) if isinstance(d.get("rotationEvents"), list) else 0
    return raw
