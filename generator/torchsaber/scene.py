"""A map's objects as tensors for one player (:class:`Scene`), and the part of it a window of song time needs.

``prepare_scene`` turns a Beatmap into per-object geometry once per map × player (height, jump
distance); :meth:`Scene.window` cuts out the objects that can count in a stretch of song time, so a
short window of frames is judged on its own few objects instead of the whole map.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from generator.beatmap.types import KIND_ARC_HEAD, KIND_CHAIN_HEAD, KIND_CHAIN_LINK, Beatmap
from generator.errors import SimulationError
from generator.torchsaber.placement import Tracks, WallBoxes, bomb_tracks, note_tracks, wall_boxes


def default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


@dataclass(frozen=True)
class Scene:
    """A map's objects ready to simulate for one player height and jump distance, on one device."""

    beatmap: Beatmap  # the whole map (also in a window's sub-scene)
    height: float  # NaN in a scene of several heights (stack_rows)
    notes: Tracks
    colour: torch.Tensor  # (N,) long
    dot: torch.Tensor  # (N,) bool: takes any swing direction (dots, chain links)
    kind: np.ndarray  # (N,) int64 KIND_*
    scoring_note: torch.Tensor  # (N,) bool: counted in the map score (not chain links)
    bombs: Tracks
    walls: WallBoxes
    device: torch.device
    swing_coef: torch.Tensor  # (3, N) a, b, c: a note's swing share is a·pre + b·post + c (step.note_swing)
    time_sorted: bool = True  # notes and bombs in time order (the Beatmap contract; windows slice them)
    row_heights: tuple[float, ...] | None = None  # a scene of several heights (stack_rows): each time row's

    @property
    def rows(self) -> int | None:
        """Time rows of a scene of several heights (:func:`stack_rows`); None for one height's scene."""
        return None if self.row_heights is None else len(self.row_heights)

    def take_rows(self, index: list[int]) -> Scene:
        """The scene of time rows ``index`` of a scene of several heights (itself for one height's)."""
        if self.row_heights is None:
            return self
        ix = torch.as_tensor(index, device=self.device)

        def pick(t: Tracks) -> Tracks:
            return replace(t, y_end=t.y_end[ix], gravity=t.gravity[ix])

        walls = replace(self.walls, y0=self.walls.y0[ix], y1=self.walls.y1[ix])
        heights = tuple(self.row_heights[i] for i in index)
        return replace(self, notes=pick(self.notes), bombs=pick(self.bombs), walls=walls, row_heights=heights)

    def window(self, lo: float, hi: float, wall_slack: float = 1.0) -> Scene:
        """The sub-scene of the objects that can count at song times [lo, hi]: the notes and bombs due in
        [lo, hi], and the walls whose span [time, time + duration] comes within ``wall_slack`` s of it.

        Every note and bomb is judged on its own, so judging a window's objects gives the same verdicts
        for them as judging the whole map. A wall meets the head before or after its span (by the head's
        depth offset from the arrival plane / njs, well under a second), hence the slack. Notes and bombs
        are sliced when time-sorted (found on the host: no device round trips per field). ``beatmap``
        stays the whole map; per-note tables (``to_results``) need the full scene."""
        n, b = self.notes, self.bombs
        ns, bs = _within(n.time, lo, hi, self.time_sorted), _within(b.time, lo, hi, self.time_sorted)
        wt, wd = host(self.walls.time), host(self.walls.duration)
        wsel = np.flatnonzero((wt <= hi + wall_slack) & (wt + wd >= lo - wall_slack))
        walls = self.walls
        if wsel.size != len(walls):
            walls = walls.take(torch.as_tensor(wsel, device=self.device))
        kind = self.kind[ns] if isinstance(ns, slice) else self.kind[ns.cpu().numpy()]
        return replace(
            self,
            notes=n.take(ns),
            colour=self.colour[ns],
            dot=self.dot[ns],
            kind=kind,
            scoring_note=self.scoring_note[ns],
            swing_coef=self.swing_coef[:, ns],
            bombs=b.take(bs),
            walls=walls,
        )


def stack_rows(rows: list[Scene]) -> Scene:
    """A scene of several heights: time row j of a judgement is judged against ``rows[j]`` (scenes of one map
    and jump timing for players of different heights), so one call scores players of every height instead of
    one call per height (whose fixed cost, ~800 small tensor operations, dominates a reward window).

    Only the height moves objects (the grid's offset: note and bomb end heights and gravities, wall bottoms
    and tops), so those fields become (J, M), one row per time row; everything else is the rows' shared
    value. Each row's objects go through the same arithmetic as in its own scene; :meth:`Scene.window` and
    :meth:`Scene.take_rows` keep the rows."""

    def kind(s: Scene) -> tuple:
        return id(s.beatmap), s.notes.njs, s.notes.hjd, len(s.notes), len(s.bombs), len(s.walls), s.rows

    first = rows[0]
    if any(kind(r) != kind(first) for r in rows) or first.rows is not None:
        raise SimulationError("a scene of several heights stacks one-height scenes of one map and jump timing")

    def tracks(get) -> Tracks:
        t = get(first)
        return replace(
            t,
            y_end=torch.stack([get(r).y_end for r in rows]),
            gravity=torch.stack([get(r).gravity for r in rows]),
        )

    walls = replace(
        first.walls,
        y0=torch.stack([r.walls.y0 for r in rows]),
        y1=torch.stack([r.walls.y1 for r in rows]),
    )
    return replace(
        first,
        height=float("nan"),
        notes=tracks(lambda r: r.notes),
        bombs=tracks(lambda r: r.bombs),
        walls=walls,
        row_heights=tuple(r.height for r in rows),
    )


def prepare_scene(beatmap: Beatmap, height: float, jump_distance: float | None = None, device=None) -> Scene:
    """Per-object geometry of ``beatmap`` (computed once per map × player)."""
    dev = torch.device(device) if device is not None else default_device()
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise SimulationError("CUDA was requested but is not available", field="device", hint="use device='cpu'")
    n = beatmap.notes
    kind = np.asarray(n.kind, dtype=np.int64)
    return Scene(
        beatmap=beatmap,
        height=float(height),
        notes=note_tracks(beatmap, height, jump_distance, dev),
        colour=torch.as_tensor(np.asarray(n.color, dtype=np.int64).clip(0, 1), device=dev),
        # dots, unknown directions and chain links (the game scores a link cut by the right saber in
        # any direction) take any swing direction
        dot=torch.as_tensor(
            (np.asarray(n.direction) == 8)
            | (np.asarray(n.direction) < 0)
            | (np.asarray(n.direction) > 8)
            | (kind == KIND_CHAIN_LINK),
            device=dev,
        ),
        kind=kind,
        scoring_note=torch.as_tensor(kind != KIND_CHAIN_LINK, device=dev),
        bombs=bomb_tracks(beatmap, height, jump_distance, dev),
        walls=wall_boxes(beatmap, height, dev),
        device=dev,
        swing_coef=torch.as_tensor(swing_coefficients(kind), dtype=torch.float32, device=dev),
        time_sorted=bool(
            np.all(np.diff(np.asarray(n.time, np.float64)) >= 0)
            and np.all(np.diff(np.asarray(beatmap.bombs.time, np.float64)) >= 0)
        ),
    )


def swing_coefficients(kind: np.ndarray) -> np.ndarray:
    """(3, N) a, b, c with each note's share of its kind's swing points = a·pre + b·post + c
    (:mod:`generator.torchsaber.simulate`): normal notes 0.7, 0.3, 0; arc heads 0.7, 0, 0.3; chain heads
    1, 0, 0; chain links 0, 0, 1."""
    k = np.asarray(kind)
    link, head, arc = k == KIND_CHAIN_LINK, k == KIND_CHAIN_HEAD, k == KIND_ARC_HEAD
    return np.stack(
        [
            np.where(link, 0.0, np.where(head, 1.0, 0.7)),
            np.where(link | head | arc, 0.0, 0.3),
            np.where(link, 1.0, np.where(arc, 0.3, 0.0)),
        ]
    )


def _within(t: torch.Tensor, lo: float, hi: float, time_sorted: bool) -> slice | torch.Tensor:
    """Which of the times ``t`` (M,) lie in [lo, hi]: a slice when they are sorted (views, no gather),
    else their indices."""
    th = host(t)
    if not time_sorted:
        return torch.as_tensor(np.flatnonzero((th >= lo) & (th <= hi)), device=t.device)
    a = int(np.searchsorted(th, lo, side="left"))
    return slice(a, max(a, int(np.searchsorted(th, hi, side="right"))))


def host(t: torch.Tensor) -> np.ndarray:
    """``t`` as a numpy array (a view on CPU, a copy from a GPU)."""
    return t.detach().numpy() if t.device.type == "cpu" else t.detach().cpu().numpy()
