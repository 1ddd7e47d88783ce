"""``psp playtest``'s library half: a panel of population agents plays one brand-new map, and the numbers a
map's designer wants come out — scores per skill band, failures per second, per grid cell and cut direction,
bombs and walls hit, and where the map sits among the workspace's maps of its difficulty.

The panel is :func:`psp.agents.agent_panel` of the workspace's paper split (A agents, one per skill stratum of
the main players). Agents are grouped into ``N_BANDS`` skill bands of consecutive strata (quarters of the
population by mean human score). Every agent's rollout (psp.coldstart: 5 exemplars, best of 32 candidates per
chunk) is rescored by TorchSaber (``simulate_batch``) for its per-note outcomes. The report itself is drawn
by ``reports.playtest``; this module returns plain tables.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from generator.errors import TableError, WorkspaceError
from psp.workspace import Workspace

N_BANDS = 4            # skill quarters of the population: few enough that each band holds several agents at A = 32


@dataclass
class PlaytestData:
    map_id: str
    title: str                     # song name · difficulty
    difficulty: str
    duration: float                # song seconds
    panel: pd.DataFrame            # player_id, skill, stratum, band, band_label, score, bombs_hit, walls_hit
    notes: pd.DataFrame            # one row per (agent, note): player_id, band, note, time, x, y, direction, failed
    note_times: np.ndarray         # (N,) seconds of the colour notes (density)
    n_bombs: int
    n_walls: int
    percentile: dict = field(default_factory=dict)   # how the map ranks among the workspace's maps of its difficulty
    seconds: float = 0.0


def band_labels(panel: pd.DataFrame, n_bands: int = N_BANDS) -> pd.DataFrame:
    """``panel`` (sorted by stratum) with ``band`` (0 weakest) and ``band_label`` (skill range of the band)."""
    panel = panel.sort_values("stratum").reset_index(drop=True)
    k = max(1, min(int(n_bands), len(panel)))
    band = (np.arange(len(panel)) * k) // max(1, len(panel))
    labels = {}
    for b in range(k):
        s = panel["skill"][band == b]
        name = "weakest" if b == 0 else "strongest" if b == k - 1 else f"band {b + 1}"
        labels[b] = f"{name} (skill {s.min():.2f}-{s.max():.2f})"
    return panel.assign(band=band, band_label=[labels[b] for b in band])


def _outcomes(m, rollouts: dict, panel: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per-agent score, bombs and walls hit, and per-note failures (miss or bad cut), from TorchSaber."""
    from generator.torchsaber.simulate import simulate_batch
    from generator.torchsaber.types import OUTCOME_GOOD

    heights = panel.set_index("player_id")["height"]
    bm, rows, notes = m.beatmap, [], []
    for r in panel.itertuples():
        ro = rollouts[(r.player_id, m.map_id)]
        res = simulate_batch(bm, ro.poses[None], ro.times, float(heights[r.player_id]))[0]
        rows.append((r.player_id, float(res.score), int(res.bomb_hit.sum()), int(res.wall_hit.sum())))
        notes.append(pd.DataFrame({"player_id": r.player_id, "band": r.band, "note": np.arange(len(bm.notes.time)),
                                   "time": bm.notes.time, "x": bm.notes.x, "y": bm.notes.y,
                                   "direction": bm.notes.direction, "failed": res.outcome != OUTCOME_GOOD}))
    scores = pd.DataFrame(rows, columns=["player_id", "score", "bombs_hit", "walls_hit"])
    return scores, pd.concat(notes, ignore_index=True)


def map_percentile(ws: Workspace, difficulty: str, mean_score: float, nps: float) -> dict:
    """Where a map of ``mean_score`` (the panel's mean) and ``nps`` sits among the workspace's maps of
    ``difficulty``: the share of them with a higher mean human score (easier) and with fewer notes per second."""
    if not ws.maps_csv.exists():
        return {}
    maps = pd.read_csv(ws.maps_csv, dtype={"map_id": str})
    if "difficulty" not in maps.columns:
        return {}
    same = maps[maps["difficulty"].astype(str).str.lower() == difficulty.lower()]
    out = {"difficulty": difficulty, "maps": int(len(same))}
    if not len(same):
        return out
    if "nps" in same.columns:
        out["denser_than"] = float((same["nps"].to_numpy(float) < nps).mean())
    if ws.human_csv.exists():
        human = pd.read_csv(ws.human_csv, usecols=["map_id", "score"], dtype={"map_id": str})
        means = human[human["map_id"].isin(set(same["map_id"]))].groupby("map_id")["score"].mean()
        if len(means):
            out["harder_than"] = float((means.to_numpy(float) > mean_score).mean())
            out["scored_maps"] = int(len(means))
    return out


def playtest(ws: Workspace, map_dir, difficulty: str | None = None, n_agents: int = 32, seed: int = 0,
             progress=None, n_traj: int | None = None) -> PlaytestData:
    """Play ``n_agents`` agents on one difficulty (default the hardest Standard one) of the map at ``map_dir``."""
    import time

    from generator.beatmap.info import DIFFICULTIES
    from psp.agents import AGENT, agent_panel
    from psp.coldstart import read_new_maps, roll_out
    from psp.generate import grid_split

    t0 = time.perf_counter()
    if not ws.root.is_dir():
        raise WorkspaceError("workspace folder not found", file=ws.root)
    if n_agents < 1:
        raise TableError(f"expected --agents >= 1, got {n_agents}", field="--agents")
    maps = read_new_maps(map_dir, difficulty)
    m = max(maps, key=lambda x: DIFFICULTIES.index(x.difficulty)) if difficulty is None else maps[0]
    panel = agent_panel(grid_split(ws), n_agents, seed)
    todo = panel.assign(map_id=m.map_id, role=AGENT)[["player_id", "map_id", "role"]]
    rollouts, heights = roll_out(ws, [m], todo, seed, progress, **({"n_traj": n_traj} if n_traj else {}))
    panel = band_labels(panel).assign(height=lambda f: f["player_id"].map(heights))
    scores, notes = _outcomes(m, rollouts, panel)
    panel = panel.merge(scores, on="player_id")
    bm = m.beatmap
    nps = len(bm.notes.time) / max(bm.song_duration, 1e-9)
    title = f"{bm.metadata.get('song_name') or m.map_id} · {m.difficulty}"
    return PlaytestData(m.map_id, title, m.difficulty, float(bm.song_duration), panel, notes,
                        np.asarray(bm.notes.time, float), int(len(bm.bombs.time)), int(len(bm.walls.time)),
                        map_percentile(ws, m.difficulty, float(panel["score"].mean()), nps),
                        round(time.perf_counter() - t0, 1))
