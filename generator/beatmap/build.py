"""Turn RawObjects (beats) + tempo + Info entries into the typed, time-sorted Beatmap.

Colour notes and chain links share one ColorNotes table (``kind`` tells them apart); a colour note at
the head of a chain becomes ``KIND_CHAIN_HEAD``, one at the head of an arc ``KIND_ARC_HEAD``
(indices of notes at arc tails, whose pre-swing the game grants in full, are listed in
``metadata["arc_tail_notes"]``). Notes and bombs are sorted by (time, x, y), walls by (time, x, y),
with a stable sort so equal keys keep file order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generator.errors import MapError

from ._raw import RawObjects, expand_chain_links
from .info import DifficultyInfo, MapInfo
from .jump import effective_njs, half_jump_beats
from .types import (
    KIND_ARC_HEAD,
    KIND_CHAIN_HEAD,
    KIND_CHAIN_LINK,
    KIND_NORMAL,
    Beatmap,
    Bombs,
    ColorNotes,
    TempoMap,
    Walls,
)

_KEY_DECIMALS = 4  # beats are matched to 1e-4 beat when pairing chain/arc heads with notes


def _note_keys(beat: np.ndarray, x: np.ndarray, y: np.ndarray, c: np.ndarray) -> dict[tuple, list[int]]:
    keys: dict[tuple, list[int]] = {}
    for i, k in enumerate(zip(np.round(beat, _KEY_DECIMALS).tolist(), x.tolist(), y.tolist(), c.tolist())):
        keys.setdefault(k, []).append(i)
    return keys


def _match(keys: dict, beat, x, y, c) -> list[int]:
    out = []
    for k in zip(
        np.round(beat, _KEY_DECIMALS).tolist(), np.asarray(x).tolist(), np.asarray(y).tolist(), np.asarray(c).tolist()
    ):
        out.append(keys.get(k, [-1])[0])
    return out


def build_beatmap(
    raw: RawObjects,
    tempo: TempoMap,
    info: MapInfo,
    di: DifficultyInfo,
    source: Path,
    *,
    audio_length: float | None = None,
    extra_meta: dict | None = None,
) -> Beatmap:
    meta: dict = {}
    kind, is_arc_tail = _head_kinds(raw, tempo, meta)
    notes, meta["arc_tail_notes"] = _colour_notes(raw, tempo, kind, is_arc_tail)
    btime = tempo.to_seconds(raw.bomb_beat)
    order = np.lexsort((raw.bomb_y, raw.bomb_x, btime))
    bombs = Bombs(time=btime[order], beat=raw.bomb_beat[order], x=raw.bomb_x[order], y=raw.bomb_y[order])
    walls, meta["dropped_walls"] = _walls(raw, tempo)

    for arr, what in ((notes.time, "note"), (bombs.time, "bomb"), (walls.time + walls.duration, "wall")):
        if not np.all(np.isfinite(arr)):
            raise MapError(f"{what} times overflow (absurd beat or tempo values)", file=source)
    ends = [0.0]
    for arr in (notes.time, bombs.time, walls.time + walls.duration):
        if arr.shape[0]:
            ends.append(float(arr.max()))
    song_duration = max(ends + ([audio_length] if audio_length else []))

    njs = effective_njs(di.njs, di.difficulty)
    hjb = half_jump_beats(info.bpm, njs, di.offset)
    jd = 2.0 * hjb * 60.0 / info.bpm
    meta.update(
        {
            "song_name": info.song_name,
            "song_sub_name": info.song_sub_name,
            "song_author": info.song_author,
            "level_author": info.level_author,
            "difficulty_label": di.label,
            "info_file": str(info.info_file),
            "info_version": info.version,
            "song_time_offset": info.song_time_offset,
            "audio_file": info.audio_file,
            "njs_in_file": di.njs,
            "left_handed": False,
        }
    )
    meta.update(raw.meta)
    if extra_meta:
        meta.update(extra_meta)
    return Beatmap(
        notes=notes,
        bombs=bombs,
        walls=walls,
        tempo=tempo,
        bpm=float(info.bpm),
        njs=float(njs),
        jump_offset=float(di.offset),
        half_jump_beats=float(hjb),
        jump_duration=float(jd),
        jump_distance=float(njs * jd),
        characteristic=di.characteristic,
        difficulty=di.difficulty,
        song_duration=float(song_duration),
        version=raw.version,
        source=str(source),
        metadata=meta,
    )


def _head_kinds(raw: RawObjects, tempo: TempoMap, meta: dict) -> tuple[np.ndarray, np.ndarray]:
    """Each colour note's kind (arc and chain heads marked) and whether it is an arc's tail; the arcs and chain
    counts go into ``meta``."""
    n = raw.note_beat.shape[0]
    kind = np.full(n, KIND_NORMAL, dtype=np.int64)
    keys = _note_keys(raw.note_beat, raw.note_x, raw.note_y, raw.note_c) if (raw.chains or raw.arcs) else {}
    arc_tail_idx: list[int] = []
    if raw.arcs and raw.arcs["hb"].shape[0]:
        a = raw.arcs
        heads = _match(keys, a["hb"], a["hx"], a["hy"], a["c"])
        tails = _match(keys, a["tb"], a["tx"], a["ty"], a["c"])
        for h in heads:
            if h >= 0:
                kind[h] = KIND_ARC_HEAD
        arc_tail_idx = sorted({t for t in tails if t >= 0})
        meta["arcs"] = [
            {
                "head_beat": float(a["hb"][i]),
                "head_x": int(a["hx"][i]),
                "head_y": int(a["hy"][i]),
                "color": int(a["c"][i]),
                "tail_beat": float(a["tb"][i]),
                "tail_x": int(a["tx"][i]),
                "tail_y": int(a["ty"][i]),
                "head_time": float(tempo.to_seconds(a["hb"][i])),
                "tail_time": float(tempo.to_seconds(a["tb"][i])),
            }
            for i in range(a["hb"].shape[0])
        ]
    if raw.chains and raw.chains["hb"].shape[0]:
        ch = raw.chains
        heads = _match(keys, ch["hb"], ch["hx"], ch["hy"], ch["c"])
        for h in heads:
            if h >= 0:
                kind[h] = KIND_CHAIN_HEAD
        meta["chains"] = int(ch["hb"].shape[0])
        meta["chains_without_head_note"] = int(sum(h < 0 for h in heads))
    is_arc_tail = np.zeros(n, dtype=bool)
    is_arc_tail[arc_tail_idx] = True
    return kind, is_arc_tail


def _colour_notes(raw: RawObjects, tempo: TempoMap, kind: np.ndarray, is_arc_tail: np.ndarray):
    """The colour notes with the chains' links, sorted by (time, x, y), and the sorted positions of arc tails."""
    links = expand_chain_links(raw.chains)
    nl = links["beat"].shape[0]
    beat = np.concatenate([raw.note_beat, links["beat"]])
    pos_x = np.concatenate([raw.note_x.astype(np.float64), links["pos_x"]])
    pos_y = np.concatenate([raw.note_y.astype(np.float64), links["pos_y"]])
    x = np.concatenate([raw.note_x, np.rint(links["pos_x"]).astype(np.int64)])
    y = np.concatenate([raw.note_y, np.rint(links["pos_y"]).astype(np.int64)])
    color = np.concatenate([raw.note_c, links["c"]]).astype(np.int64)
    direction = np.concatenate([raw.note_d, np.full(nl, 8, dtype=np.int64)])
    angle = np.concatenate([raw.note_a, links["angle"]])
    kind = np.concatenate([kind, np.full(nl, KIND_CHAIN_LINK, dtype=np.int64)])
    arc_tail = np.concatenate([is_arc_tail, np.zeros(nl, dtype=bool)])
    time = tempo.to_seconds(beat)
    order = np.lexsort((y, x, time))
    notes = ColorNotes(
        time=time[order],
        beat=beat[order],
        x=x[order],
        y=y[order],
        color=color[order],
        direction=direction[order],
        angle=angle[order],
        kind=kind[order],
        pos_x=pos_x[order],
        pos_y=pos_y[order],
    )
    return notes, np.flatnonzero(arc_tail[order]).tolist()


def _walls(raw: RawObjects, tempo: TempoMap) -> tuple[Walls, int]:
    """The walls sorted by (time, x, y), with the count of those dropped: walls that cannot be touched (no
    duration, width or height)."""
    ok = (raw.wall_dur > 0) & (raw.wall_w > 0) & (raw.wall_h > 0)
    wb, wd = raw.wall_beat[ok], raw.wall_dur[ok]
    wstart = tempo.to_seconds(wb)
    wdur = tempo.to_seconds(wb + wd) - wstart
    wx, wy, ww, wh = raw.wall_x[ok], raw.wall_y[ok], raw.wall_w[ok], raw.wall_h[ok]
    order = np.lexsort((wy, wx, wstart))
    return Walls(
        time=wstart[order], beat=wb[order], duration=wdur[order], x=wx[order], y=wy[order], w=ww[order], h=wh[order]
    ), int((~ok).sum())
