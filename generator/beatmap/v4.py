"""Difficulty files of format v4 (``version`` 4.x): objects reference shared data by index.

``colorNotes`` {b, r, i} → ``colorNotesData[i]`` {x, y, c, d, a}; ``bombNotes`` {b, r, i} →
``bombNotesData`` {x, y}; ``obstacles`` {b, r, i} → ``obstaclesData`` {d, x, y, w, h}; ``chains``
{hb, tb, hr, tr, i, ci} → head ``colorNotesData[i]``, ``chainsData[ci]`` {tx, ty, c (segment count), s};
``arcs`` {hb, tb, hr, tr, hi, ti, ai} → head/tail ``colorNotesData``, ``arcsData[ai]``. Tempo lives in
the Info's audio data file, not here. Data entries are type-checked; value ranges (colour, direction)
are checked only for entries colour notes actually reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generator.errors import MapError

from ._fields import column, get, items
from ._raw import RawObjects, none_as_dot
from .v3 import check_chains, check_notes


def _index(rows: list, key: str, n_data: int, f: Path, path: str, data_key: str) -> np.ndarray:
    idx = column(rows, key, f, path, "int")
    bad = np.flatnonzero((idx < 0) | (idx >= n_data))
    if bad.size:
        i = int(bad[0])
        raise MapError(
            f"index {idx[i]} out of range: {data_key} has {n_data} entries", file=f, field=f"{path}[{i}].{key}"
        )
    return idx


def parse_v4(d: dict, f: Path) -> RawObjects:
    raw = RawObjects(version=get(d, "version", f, "", "str"))
    nd = items(d, "colorNotesData", f)
    nx, ny = column(nd, "x", f, "colorNotesData", "int"), column(nd, "y", f, "colorNotesData", "int")
    nc, ndir = column(nd, "c", f, "colorNotesData", "int"), column(nd, "d", f, "colorNotesData", "int")
    na = column(nd, "a", f, "colorNotesData", default=0)

    rows = items(d, "colorNotes", f)
    i = _index(rows, "i", len(nd), f, "colorNotes", "colorNotesData")
    raw.note_beat = column(rows, "b", f, "colorNotes")
    raw.note_x, raw.note_y, raw.note_c, raw.note_d, raw.note_a = nx[i], ny[i], nc[i], ndir[i], na[i]
    used = np.unique(i)
    check_notes(nc[used], ndir[used], f, "colorNotesData", rows=used)
    none_as_dot(raw)

    bd = items(d, "bombNotesData", f)
    bx, by = column(bd, "x", f, "bombNotesData", "int"), column(bd, "y", f, "bombNotesData", "int")
    rows = items(d, "bombNotes", f)
    i = _index(rows, "i", len(bd), f, "bombNotes", "bombNotesData")
    raw.bomb_beat, raw.bomb_x, raw.bomb_y = column(rows, "b", f, "bombNotes"), bx[i], by[i]

    od = items(d, "obstaclesData", f)
    ocols = {k: column(od, k, f, "obstaclesData", "number" if k == "d" else "int") for k in ("d", "x", "y", "w", "h")}
    rows = items(d, "obstacles", f)
    i = _index(rows, "i", len(od), f, "obstacles", "obstaclesData")
    raw.wall_beat = column(rows, "b", f, "obstacles")
    raw.wall_dur, raw.wall_x, raw.wall_y = ocols["d"][i], ocols["x"][i], ocols["y"][i]
    raw.wall_w, raw.wall_h = ocols["w"][i], ocols["h"][i]

    cd = items(d, "chainsData", f)
    ccols = {
        k: column(cd, k, f, "chainsData", kind)
        for k, kind in (("tx", "int"), ("ty", "int"), ("c", "int"), ("s", "number"))
    }
    rows = items(d, "chains", f)
    hi = _index(rows, "i", len(nd), f, "chains", "colorNotesData")
    ci = _index(rows, "ci", len(cd), f, "chains", "chainsData")
    if rows:
        check_notes(nc[hi], np.zeros_like(hi), f, "chains", ckey="i")
        check_chains(ccols["c"][ci], ccols["s"][ci], f, "chains", "ci", "ci")
    raw.chains = {
        "hb": column(rows, "hb", f, "chains"),
        "tb": column(rows, "tb", f, "chains"),
        "hx": nx[hi],
        "hy": ny[hi],
        "c": nc[hi],
        "hd": ndir[hi],
        "ha": na[hi],
        "tx": ccols["tx"][ci],
        "ty": ccols["ty"][ci],
        "sc": ccols["c"][ci],
        "s": ccols["s"][ci],
    }

    items(d, "arcsData", f)
    rows = items(d, "arcs", f)
    ah = _index(rows, "hi", len(nd), f, "arcs", "colorNotesData")
    at = _index(rows, "ti", len(nd), f, "arcs", "colorNotesData")
    raw.arcs = {
        "hb": column(rows, "hb", f, "arcs"),
        "tb": column(rows, "tb", f, "arcs"),
        "hx": nx[ah],
        "hy": ny[ah],
        "c": nc[ah],
        "tx": nx[at],
        "ty": ny[at],
    }
    # note-jump-speed events (v4.1) are not modelled: the Beatmap keeps the Info NJS; count them for callers
    njs_events = d.get("njsEvents")
    raw.meta["njs_events"] = len(njs_events) if isinstance(njs_events, list) else 0
    return raw
