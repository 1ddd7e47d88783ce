"""Difficulty files of format v2 (``_version`` 2.x, and 1.x-style files without a version).

* ``_notes``: ``_type`` 0 left/red, 1 right/blue, 3 bomb (2 is an unused legacy type the game never
  spawns: skipped and counted in metadata); ``_lineIndex``, ``_lineLayer``, ``_cutDirection``.
* ``_obstacles``: ``_type`` 0 full-height wall (layer 0, height 5), 1 crouch wall (layer 2, height 3),
  2 (v2.6) free wall placed by ``_lineLayer`` / ``_height``.
* ``_events`` of ``_type`` 100 are BPM changes the game honours (value in ``_floatValue``).
* ``_customData._BPMChanges`` (and legacy ``_BPMChanges`` / ``_bpmChanges``) are editor metadata the game
  ignores; they are kept in metadata only (the king-for-a-day replay proves it, see tests).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generator.errors import MapError

from ._fields import column, describe, get, items
from ._raw import RawObjects, none_as_dot

_SENTINEL = -(2**31 - 1)


def parse_v2(d: dict, f: Path) -> RawObjects:
    """A v2 difficulty file's notes, bombs, walls, BPM events and custom data (see the module docstring)."""
    raw = RawObjects(version=get(d, "_version", f, "", "str", ""))
    _read_notes(raw, d, f)
    _read_walls(raw, d, f)
    _read_bpm_events(raw, d, f)
    cd = d.get("_customData") if isinstance(d.get("_customData"), dict) else {}
    changes = cd.get("_BPMChanges", cd.get("_bpmChanges", d.get("_BPMChanges", d.get("_bpmChanges"))))
    if changes is not None:
        raw.meta["_BPMChanges"] = changes
    if isinstance(cd.get("_bookmarks"), list):
        raw.meta["bookmarks"] = cd["_bookmarks"]
    return raw


def _read_notes(raw: RawObjects, d: dict, f: Path) -> None:
    """``_notes`` into colour notes and bombs (type 2 skipped and counted); bad types and directions refused."""
    notes = items(d, "_notes", f)
    t = column(notes, "_type", f, "_notes", "int")
    bad = np.flatnonzero(~np.isin(t, (0, 1, 2, 3)))
    if bad.size:
        i = int(bad[0])
        raise MapError(
            f"note type must be 0 (red), 1 (blue) or 3 (bomb), found {t[i]}", file=f, field=f"_notes[{i}]._type"
        )
    beat = column(notes, "_time", f, "_notes")
    x = column(notes, "_lineIndex", f, "_notes", "int")
    y = column(notes, "_lineLayer", f, "_notes", "int")
    dirn = column(notes, "_cutDirection", f, "_notes", "int", default=_SENTINEL)
    colour = (t == 0) | (t == 1)
    bad = np.flatnonzero(colour & (dirn == _SENTINEL))
    if bad.size:
        raise MapError("missing field (expected an integer)", file=f, field=f"_notes[{int(bad[0])}]._cutDirection")
    bad = np.flatnonzero(colour & ((dirn < 0) | (dirn > 9)))
    if bad.size:
        i = int(bad[0])
        raise MapError(
            f"cut direction must be 0-9, found {dirn[i]}",
            file=f,
            field=f"_notes[{i}]._cutDirection",
            hint="Mapping Extensions precision directions are not supported",
        )
    raw.note_beat, raw.note_x, raw.note_y = beat[colour], x[colour], y[colour]
    raw.note_c, raw.note_d = t[colour], dirn[colour]
    raw.note_a = np.zeros(int(colour.sum()))
    none_as_dot(raw)
    bomb = t == 3
    raw.bomb_beat, raw.bomb_x, raw.bomb_y = beat[bomb], x[bomb], y[bomb]
    raw.meta["skipped_type2_notes"] = int((t == 2).sum())


def _read_walls(raw: RawObjects, d: dict, f: Path) -> None:
    """``_obstacles`` into walls: full and crouch walls by type, free (type 2) walls by their own layer and height."""
    obs = items(d, "_obstacles", f)
    ot = column(obs, "_type", f, "_obstacles", "int")
    bad = np.flatnonzero(~np.isin(ot, (0, 1, 2)))
    if bad.size:
        i = int(bad[0])
        raise MapError(
            f"obstacle type must be 0 (full), 1 (crouch) or 2 (free, v2.6), found {ot[i]}",
            file=f,
            field=f"_obstacles[{i}]._type",
            hint="Mapping Extensions wall types are not supported",
        )
    raw.wall_beat = column(obs, "_time", f, "_obstacles")
    raw.wall_dur = column(obs, "_duration", f, "_obstacles")
    raw.wall_x = column(obs, "_lineIndex", f, "_obstacles", "int")
    raw.wall_w = column(obs, "_width", f, "_obstacles", "int")
    free = ot == 2
    layer = column(obs, "_lineLayer", f, "_obstacles", "int", default=_SENTINEL)
    height = column(obs, "_height", f, "_obstacles", "int", default=_SENTINEL)
    for arr, key in ((layer, "_lineLayer"), (height, "_height")):
        bad = np.flatnonzero(free & (arr == _SENTINEL))
        if bad.size:
            raise MapError(
                "missing field (type 2 walls need it; expected an integer)",
                file=f,
                field=f"_obstacles[{int(bad[0])}].{key}",
            )
    raw.wall_y = np.where(free, layer, np.where(ot == 1, 2, 0)).astype(np.int64)
    raw.wall_h = np.where(free, height, np.where(ot == 1, 3, 5)).astype(np.int64)


def _read_bpm_events(raw: RawObjects, d: dict, f: Path) -> None:
    """BPM change events (``_events`` of type 100), errors naming the index in the full ``_events`` list."""
    events = d.get("_events")
    if events is not None:
        if not isinstance(events, list):
            raise MapError(f"expected a JSON array, found {describe(events)}", file=f, field="_events")
        idx = [i for i, e in enumerate(events) if isinstance(e, dict) and e.get("_type") == 100]
        if idx:
            rows = [events[i] for i in idx]
            try:
                raw.bpm_beats = column(rows, "_time", f, "_events")
                raw.bpm_values = column(rows, "_floatValue", f, "_events")
            except MapError as exc:  # report the index in the full _events list
                j = int(exc.field.split("[")[1].split("]")[0]) if exc.field and "[" in exc.field else 0
                key = exc.field.rsplit(".", 1)[-1] if exc.field else ""
                raise MapError(
                    exc.problem + " (BPM change event, type 100)", file=f, field=f"_events[{idx[j]}].{key}"
                ) from None
            raw.meta["bpm_events"] = [
                {"beat": float(b), "bpm": float(m)} for b, m in zip(raw.bpm_beats, raw.bpm_values)
            ]
