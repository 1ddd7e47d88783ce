"""What the player sees coming: the colour notes, bombs and walls ahead of a chunk, as padded feature arrays.

Objects of many maps live in one :class:`ObjectTable` (per kind: time-sorted rows of every map, with map
offsets), so gathering the game state of a batch is ``searchsorted`` plus one fancy index — no Python loop
over items. An object is in the window of a chunk whose first keyframe is at ``t`` when its time-to-arrival
``Δt = time − t`` lies in ``(lookahead_lo, lookahead_hi]``; walls count while any part of them is ahead
(end − t > lookahead_lo and start − t ≤ lookahead_hi). The earliest ``max_*`` objects are kept.

Time-to-arrival is coded as the raw Δt plus sin/cos of 2πΔt/P for periods P from 0.1 s to 4 s
(``batch.TIME_PERIODS``): the released code kept only components slower than 1 rad/s, which turn by
0.017 rad in one frame, so the network could not tell when a note arrives to within a frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generator.beatmap._raw import direction_vectors
from generator.beatmap.types import Beatmap

from .batch import BOMB_DIM, NOTE_DIM, TIME_PERIODS, WALL_DIM
from .config import ModelConfig

N_KINDS = 4  # KIND_NORMAL, CHAIN_HEAD, CHAIN_LINK, ARC_HEAD
MAP_KEY_STRIDE = 1e5  # s; longer than any song (maps of over a day are refused by the readers long before)


def time_code(dt: np.ndarray) -> np.ndarray:
    """(...,) seconds → (..., TIME_DIM): Δt, then sin and cos of 2πΔt/P for each period P."""
    dt = np.asarray(dt, np.float64)
    ang = 2.0 * np.pi * dt[..., None] / np.asarray(TIME_PERIODS)
    return np.concatenate([dt[..., None], np.sin(ang), np.cos(ang)], axis=-1)


def note_static(bm: Beatmap) -> np.ndarray:
    """(n, 12) per-note features that do not depend on time: lane, layer, colour, cut vector, dot, angle, kind."""
    n = bm.notes
    k = len(n)
    color = np.zeros((k, 2))
    color[np.arange(k), np.clip(np.asarray(n.color), 0, 1)] = 1.0
    kind = np.zeros((k, N_KINDS))
    kind[np.arange(k), np.clip(np.asarray(n.kind), 0, N_KINDS - 1)] = 1.0
    cut = direction_vectors(np.asarray(n.direction), np.asarray(n.angle, np.float64)) if k else np.zeros((0, 2))
    dot = ~((np.asarray(n.direction) >= 0) & (np.asarray(n.direction) <= 7))
    return np.column_stack(
        [
            (np.asarray(n.pos_x, np.float64) - 1.5) / 1.5,
            np.asarray(n.pos_y, np.float64) - 1.0,
            color,
            cut,
            dot.astype(np.float64),
            np.asarray(n.angle, np.float64) / 45.0,
            kind,
        ]
    )


@dataclass(frozen=True)
class KindRows:
    """One object kind over many maps: rows of map m are ``off[m]:off[m+1]``, sorted by ``time``."""

    time: np.ndarray  # (R,) float64 song seconds (walls: start)
    static: np.ndarray  # (R, S) float32 time-free features
    end: np.ndarray  # (R,) float64 end time (= time for notes and bombs)
    off: np.ndarray  # (M+1,) int64
    reach: np.ndarray  # (M,) float64 longest end − time in the map (how far back a window must look)
    key: np.ndarray  # (R,) float64 map index × MAP_KEY_STRIDE + time: one sorted search key for all maps


@dataclass(frozen=True)
class ObjectTable:
    notes: KindRows
    bombs: KindRows
    walls: KindRows

    @property
    def n_maps(self) -> int:
        return len(self.notes.off) - 1


def _kind_rows(times, statics, ends) -> KindRows:
    counts = [len(t) for t in times]
    off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    reach = np.array([float(np.max(e - t)) if len(t) else 0.0 for t, e in zip(times, ends)])
    cat = lambda parts, shape: np.concatenate(parts) if parts else np.zeros(shape)  # noqa: E731
    time = cat(times, (0,)).astype(np.float64)
    key = np.repeat(np.arange(len(counts), dtype=np.float64), counts) * MAP_KEY_STRIDE + time
    return KindRows(time, cat(statics, (0, 0)).astype(np.float32), cat(ends, (0,)).astype(np.float64), off, reach, key)


def object_table(beatmaps: list[Beatmap]) -> ObjectTable:
    """The objects of ``beatmaps`` (map index = list position), each kind sorted by time within its map."""
    nt, ns, bt, bs, wt, ws, we = [], [], [], [], [], [], []
    for bm in beatmaps:
        o = np.argsort(np.asarray(bm.notes.time), kind="stable")
        nt.append(np.asarray(bm.notes.time, np.float64)[o])
        ns.append(note_static(bm)[o])
        o = np.argsort(np.asarray(bm.bombs.time), kind="stable")
        bt.append(np.asarray(bm.bombs.time, np.float64)[o])
        bs.append(
            np.column_stack(
                [(np.asarray(bm.bombs.x, np.float64) - 1.5) / 1.5, np.asarray(bm.bombs.y, np.float64) - 1.0]
            )[o]
            if len(bm.bombs)
            else np.zeros((0, 2))
        )
        w = bm.walls
        o = np.argsort(np.asarray(w.time), kind="stable")
        start = np.asarray(w.time, np.float64)[o]
        dur = np.asarray(w.duration, np.float64)[o]
        wt.append(start)
        we.append(start + dur)
        ws.append(
            np.column_stack(
                [
                    (np.asarray(w.x, np.float64)[o] - 1.5) / 1.5,
                    np.asarray(w.y, np.float64)[o] - 1.0,
                    np.asarray(w.w, np.float64)[o],
                    np.asarray(w.h, np.float64)[o],
                    dur,
                ]
            )
            if len(w)
            else np.zeros((0, 5))
        )
    return ObjectTable(_kind_rows(nt, ns, nt), _kind_rows(bt, bs, bt), _kind_rows(wt, ws, we))


def _window_rows(rows: KindRows, map_idx: np.ndarray, t: np.ndarray, lo: float, hi: float, cap: int):
    """Row indices (B, cap) and mask of the earliest ``cap`` objects in each item's window."""
    # candidates: rows whose start lies in (t + lo − reach, t + hi] (one searchsorted over every map's rows,
    # keyed by map then time); then keep those that end after t + lo
    base = map_idx * MAP_KEY_STRIDE
    a = np.searchsorted(rows.key, base + t + lo - rows.reach[map_idx], side="right")
    b = np.searchsorted(rows.key, base + t + hi, side="right")
    a = np.clip(a, rows.off[map_idx], rows.off[map_idx + 1])
    b = np.clip(b, rows.off[map_idx], rows.off[map_idx + 1])
    span = int(np.max(b - a)) if len(t) else 0
    idx = a[:, None] + np.arange(span)[None, :]  # (B, span)
    ok = idx < b[:, None]
    idx = np.where(ok, idx, 0)
    if len(rows.time):
        ok &= rows.end[idx] - t[:, None] > lo
    # keep the earliest `cap` of the accepted rows (they are already in time order)
    rank = np.cumsum(ok, axis=1) - 1
    ok &= rank < cap
    width = int(min(cap, ok.sum(1).max())) if len(t) else 0
    out = np.zeros((len(t), width), np.int64)
    mask = np.zeros((len(t), width), bool)
    r, c = np.nonzero(ok)
    out[r, rank[r, c]] = idx[r, c]
    mask[r, rank[r, c]] = True
    return out, mask


def gather(table: ObjectTable, map_idx: np.ndarray, t: np.ndarray, cfg: ModelConfig) -> dict[str, np.ndarray]:
    """Game state of B chunk starts (map index, song time of the chunk's first keyframe) as float32 arrays.

    Returns ``notes (B, n, NOTE_DIM)``, ``notes_mask (B, n)``, and the same for bombs and walls, where n is the
    largest count in the batch (≤ the config's cap). Padded rows are zeros.
    """
    map_idx = np.asarray(map_idx, np.int64)
    t = np.asarray(t, np.float64)
    lo, hi = cfg.lookahead_lo, cfg.lookahead_hi
    out = {}
    for name, rows, cap, dim in (
        ("notes", table.notes, cfg.max_notes, NOTE_DIM),
        ("bombs", table.bombs, cfg.max_bombs, BOMB_DIM),
        ("walls", table.walls, cfg.max_walls, WALL_DIM),
    ):
        idx, mask = _window_rows(rows, map_idx, t, lo, hi, cap)
        feat = np.zeros(idx.shape + (dim,), np.float32)
        if idx.size:
            dt = rows.time[idx] - t[:, None]
            parts = [time_code(dt), rows.static[idx]]
            if name == "walls":
                parts.append((rows.end[idx] - t[:, None])[..., None])
            feat = np.concatenate(parts, axis=-1).astype(np.float32)
            feat[~mask] = 0.0
        out[name] = feat
        out[f"{name}_mask"] = mask
    return out
