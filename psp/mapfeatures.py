"""What a map file says about how hard a map is: cheap, standard features of one difficulty, per map_id.

The baseline a leaderboard user would try first (issue 24, item 4) is a regressor on these, and the FM can take
them as side features. Each feature reads only the map file (a :class:`generator.beatmap.types.Beatmap`), never
a play. Where a feature follows a community tool's definition, that tool is named.

=====================  =======================================================================================
feature                meaning
=====================  =======================================================================================
n_notes                colour notes, chain links included (what the game scores; BeatSaver counts heads only)
duration_s             the song's length as the map defines it (last object's end, or the audio length)
nps                    n_notes / duration_s (BeatSaver's "notes per second")
peak_nps               the most notes in any PEAK_WINDOW_S window, per second (a map's hardest stretch)
njs                    note jump speed, m/s
reaction_time_s        half the jump duration: how long a note is in view before it is to be cut
jump_distance          metres a note travels while it jumps (the game's half-jump rule)
bpm                    the Info file's base tempo
difficulty_rank        0 Easy … 4 ExpertPlus (the difficulty's label; mappers rate within a song by it)
dot_share              share of notes that are dots (direction any): easier to cut, no set swing
double_share           share of notes with a note of the other hand within DOUBLE_WINDOW_S (both hands at once)
swing_angle_mean       mean angle (degrees) between one hand's consecutive arrow directions; 180 is clean flow
reset_share            share of one hand's consecutive arrows at most RESET_ANGLE apart: the hand swings the same
                       way twice and must reset in between (a "parity break" in mappers' terms)
hand_travel_mean       mean distance in grid cells (lanes × layers) between one hand's consecutive notes
hand_gap_median_s      median time between one hand's consecutive notes (speed of the fastest hand work)
crossover_share        share of notes that lie on the far side of the other hand's latest note (crossed arms)
n_bombs, bombs_ps      bombs and bombs per second
n_walls, wall_share    walls, and the share of the song a wall is on screen (sum of durations / duration, ≤ 1
                       counted as given: overlapping walls add)
n_chain_links          chain links (v3 burst sliders): many quick small cuts
=====================  =======================================================================================

:func:`map_features` takes beatmaps by map_id; :func:`workspace_map_features` reads every map of a workspace (a
world, a leaderboard or ingested replays) and caches the table under it (``Workspace.map_features_csv``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from generator.beatmap import load_beatmap
from generator.beatmap.info import DIFFICULTIES
from generator.beatmap.types import DIRECTION_DOT, KIND_CHAIN_LINK, Beatmap
from generator.errors import WorkspaceError
from generator.ingest.store import STORE_KIND
from generator.io import write_csv_atomic
from psp.workspace import Workspace

FEATURES_VERSION = 1  # bump when a feature's definition changes: cached tables are rebuilt
PEAK_WINDOW_S = 4.0  # window of peak_nps (seconds): about two bars at 120 BPM, a pattern's length
DOUBLE_WINDOW_S = 0.01  # notes of both hands this close are one "double" (the game spawns them together)
RESET_ANGLE = 45.0  # degrees: one direction step (8 directions, 45° apart) or less counts as the same way
# cut-direction unit vectors by the map files' direction codes 0-7 (up, down, left, right, up-left, up-right,
# down-left, down-right; BSMG wiki "Map format"); 8 (dot) has none
_S = np.sqrt(0.5)
DIRECTION_VECTORS = np.array([[0, 1], [0, -1], [-1, 0], [1, 0], [-_S, _S], [_S, _S], [-_S, -_S], [_S, -_S]])
FEATURES = [
    "n_notes",
    "duration_s",
    "nps",
    "peak_nps",
    "njs",
    "reaction_time_s",
    "jump_distance",
    "bpm",
    "difficulty_rank",
    "dot_share",
    "double_share",
    "swing_angle_mean",
    "reset_share",
    "hand_travel_mean",
    "hand_gap_median_s",
    "crossover_share",
    "n_bombs",
    "bombs_ps",
    "n_walls",
    "wall_share",
    "n_chain_links",
]


def _peak_nps(t: np.ndarray) -> float:
    if not len(t):
        return 0.0
    ends = np.searchsorted(t, t + PEAK_WINDOW_S, side="left")
    return float((ends - np.arange(len(t))).max() / PEAK_WINDOW_S)


def _hand_features(bm: Beatmap) -> dict:
    """Swing angle, resets, travel and gaps over each hand's consecutive notes (both hands pooled)."""
    n = bm.notes
    angles, travel, gaps = [], [], []
    for c in (0, 1):
        idx = np.flatnonzero(n.color == c)
        if len(idx) < 2:
            continue
        a, b = idx[:-1], idx[1:]
        travel.append(np.hypot(n.pos_x[b] - n.pos_x[a], n.pos_y[b] - n.pos_y[a]))
        gaps.append(n.time[b] - n.time[a])
        arrows = idx[(n.direction[idx] >= 0) & (n.direction[idx] < DIRECTION_DOT)]
        if len(arrows) >= 2:
            u, v = DIRECTION_VECTORS[n.direction[arrows[:-1]]], DIRECTION_VECTORS[n.direction[arrows[1:]]]
            angles.append(np.degrees(np.arccos(np.clip((u * v).sum(1), -1.0, 1.0))))
    cat = lambda parts: np.concatenate(parts) if parts else np.zeros(0)  # noqa: E731
    angles, travel, gaps = cat(angles), cat(travel), cat(gaps)
    return {
        "swing_angle_mean": float(angles.mean()) if len(angles) else np.nan,
        "reset_share": float((angles <= RESET_ANGLE + 1e-9).mean()) if len(angles) else np.nan,
        "hand_travel_mean": float(travel.mean()) if len(travel) else np.nan,
        "hand_gap_median_s": float(np.median(gaps)) if len(gaps) else np.nan,
    }


def _pair_features(bm: Beatmap) -> dict:
    """Doubles and crossovers: each note against the other hand's notes."""
    n = bm.notes
    double = np.zeros(len(n), bool)
    cross = np.zeros(len(n), bool)
    for c, sign in ((0, 1), (1, -1)):  # left hand crossed when right of the right hand, and vice versa
        mine, other = np.flatnonzero(n.color == c), np.flatnonzero(n.color == 1 - c)
        if not len(mine) or not len(other):
            continue
        t_other = n.time[other]
        j = np.clip(np.searchsorted(t_other, n.time[mine]), 0, len(other) - 1)
        near = np.minimum(np.abs(t_other[j] - n.time[mine]), np.abs(t_other[np.maximum(j - 1, 0)] - n.time[mine]))
        double[mine] = near <= DOUBLE_WINDOW_S
        last = np.searchsorted(t_other, n.time[mine] + DOUBLE_WINDOW_S, side="right") - 1  # latest, doubles too
        ok = last >= 0
        cross[mine[ok]] = sign * (n.pos_x[mine[ok]] - n.pos_x[other[last[ok]]]) > 0
    k = max(len(n), 1)
    return {"double_share": float(double.sum() / k), "crossover_share": float(cross.sum() / k)}


def beatmap_features(bm: Beatmap) -> dict:
    """The features of one difficulty (see the module docstring's table)."""
    n = bm.notes
    dur = float(bm.song_duration) if bm.song_duration > 0 else np.nan
    rank = DIFFICULTIES.index(bm.difficulty) if bm.difficulty in DIFFICULTIES else np.nan
    out = {
        "n_notes": int(len(n)),
        "duration_s": dur,
        "nps": len(n) / dur,
        "peak_nps": _peak_nps(n.time),
        "njs": float(bm.njs),
        "reaction_time_s": float(bm.jump_duration) / 2.0,
        "jump_distance": float(bm.jump_distance),
        "bpm": float(bm.bpm),
        "difficulty_rank": rank,
        "dot_share": float((n.direction == DIRECTION_DOT).mean()) if len(n) else np.nan,
        "n_bombs": int(len(bm.bombs)),
        "bombs_ps": len(bm.bombs) / dur,
        "n_walls": int(len(bm.walls)),
        "wall_share": float(np.sum(bm.walls.duration)) / dur,
        "n_chain_links": int((n.kind == KIND_CHAIN_LINK).sum()),
    }
    out.update(_hand_features(bm))
    out.update(_pair_features(bm))
    return {k: out[k] for k in FEATURES}


def map_features(beatmaps: Mapping[str, Beatmap]) -> pd.DataFrame:
    """One row of :data:`FEATURES` per map_id (the index), in sorted map_id order."""
    rows = {str(mid): beatmap_features(bm) for mid, bm in beatmaps.items()}
    frame = pd.DataFrame.from_dict(rows, orient="index", columns=FEATURES).sort_index()
    frame.index.name = "map_id"
    return frame


def workspace_maps(ws: Workspace) -> pd.DataFrame:
    """maps.csv with each map's folder resolved: map_id, path, difficulty, characteristic (world maps are
    Standard). Works for a world, a leaderboard (both under ``world/maps/``) and ingested replays
    (``replays/maps/``)."""
    maps = pd.read_csv(
        ws.require(ws.maps_csv, "map table", "make the workspace with psp world or psp ingest"),
        dtype={"map_id": str, "folder": str, "difficulty": str},
        keep_default_na=False,
    )
    for col in ("map_id", "folder", "difficulty"):
        if col not in maps.columns:
            raise WorkspaceError(f"the map table has no {col} column", file=ws.maps_csv, field=col)
    base = ws.replay_maps_dir if ws.read_manifest().get("kind") == STORE_KIND else ws.maps_dir
    out = maps[["map_id", "difficulty"]].copy()
    out["path"] = [str(base / f) for f in maps["folder"]]
    out["characteristic"] = maps["characteristic"] if "characteristic" in maps.columns else "Standard"
    return out


def workspace_beatmap(row) -> Beatmap:
    """The Beatmap of one :func:`workspace_maps` row."""
    return load_beatmap(Path(row["path"]), row["difficulty"], row["characteristic"] or "Standard")


def workspace_map_features(ws: Workspace, refresh: bool = False) -> pd.DataFrame:
    """:func:`map_features` of every map in the workspace's maps.csv, cached at ``ws.map_features_csv``.

    The cache is used when it holds exactly maps.csv's map ids and this code's FEATURES_VERSION; else (or with
    ``refresh``) every map is read again and the cache rewritten atomically. A map that does not load is a
    MapError naming its file: the workspace's maps were all loadable when it was made."""
    maps = workspace_maps(ws)
    path = ws.map_features_csv
    if path.exists() and not refresh:
        cached = pd.read_csv(path, dtype={"map_id": str}).set_index("map_id")
        if (
            list(cached.columns) == FEATURES + ["features_version"]
            and (cached["features_version"] == FEATURES_VERSION).all()
            and sorted(cached.index) == sorted(maps["map_id"])
        ):
            return cached[FEATURES].sort_index()
    frame = map_features({r["map_id"]: workspace_beatmap(r) for _, r in maps.iterrows()})
    write_csv_atomic(path, frame.assign(features_version=FEATURES_VERSION).reset_index())
    return frame
