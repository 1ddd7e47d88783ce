"""``psp playtest``'s library half: a panel of population agents plays one brand-new map, and the numbers a
map's designer wants come out — scores per skill band, failures per second, per grid cell and cut direction,
bombs and walls hit, and where the map sits among the workspace's maps of its difficulty.

The panel is :func:`psp.agents.agent_panel` of the workspace's paper split (A agents, one per skill stratum of
the main players). Agents are grouped into ``N_BANDS`` skill bands of consecutive strata (quarters of the
population by mean human score). Every agent's rollout (psp.coldstart: 5 exemplars, 32 candidates per chunk, the
workspace's prediction selection — skill-matched where K.csv has such rows, else best, and skill-matched without
K rows — or the caller's ``selection``, recorded in ``PlaytestData.selection``) is rescored by TorchSaber
(``simulate_batch``) for its per-note outcomes. The report itself is drawn by ``reports.playtest``; this module
returns plain tables.

A workspace without motion (a leaderboard) plays a donor's panel (psp.donor: ``generator``, or the link psp
generate --generator recorded): the donor's model, strata and exemplars; the map's percentile is still taken
among the leaderboard's own maps.

``motion="world"`` moves the panel with the donor world's own motion model instead (the hand-built model its
human plays come from: the agents' true traits, fresh draws keyed by the new map's id) and ``top`` puts the
population's strongest players in the panel's last strata (psp.agents.agent_panel). The learned model's play on
dense real maps falls far below real top players; the world's motion model, on a world with the skill tail
(``psp world --skill-tail 2``), reaches their level. It is the world's model of a player, not a learned one.

Observed per-note outcomes (``observed``: a CSV ``map_id,player_id,t,good``, t the note's song time in seconds,
good 1 for a good cut, 0 for a miss or bad cut) are matched to the map's notes by time, and the panel's failure
share of each note is scored against them: the per-note AUROC (``observed_auroc``; 0.5 is chance), over all
observed rows, and per skill band.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.stats import rankdata

from generator.beatmap.info import DIFFICULTIES
from generator.errors import TableError, WorkspaceError
from generator.torchsaber.simulate import simulate_batch
from generator.torchsaber.types import OUTCOME_GOOD
from psp.agents import AGENT, agent_panel
from psp.coldstart import N_TRAJ, read_new_maps, roll_out, workspace_selection
from psp.donor import model_home, world_panel_plays, world_players
from psp.generate import grid_split
from psp.workspace import Workspace

N_BANDS = 4  # skill quarters of the population: few enough that each band holds several agents at A = 32
OBSERVED_COLUMNS = ("map_id", "player_id", "t", "good")
MATCH_TOL = 0.03  # s: an observed row's t within this of a note's time (half the 0.06 s between 1/16 notes at
# 250 BPM, so a row never takes its neighbour's note)
SAME_TIME = 1e-3  # s: notes closer than this are one time (a double): a row's t cannot tell them apart
MOTIONS = ("model", "world")  # who moves the agents: the player model, or the donor world's own motion model


@dataclass
class PlaytestData:
    map_id: str
    title: str  # song name · difficulty
    difficulty: str
    duration: float  # song seconds
    panel: pd.DataFrame  # player_id, skill, stratum, band, band_label, score, bombs_hit, walls_hit
    notes: pd.DataFrame  # one row per (agent, note): player_id, band, note, time, x, y, direction, failed
    note_times: np.ndarray  # (N,) seconds of the colour notes (density)
    n_bombs: int
    n_walls: int
    percentile: dict = field(default_factory=dict)  # how the map ranks among the workspace's maps of its difficulty
    seconds: float = 0.0
    observed: dict = field(default_factory=dict)  # observed_auroc and its counts (psp playtest --observed)
    observed_notes: pd.DataFrame | None = None  # matched rows: player_id, t, time, failed, predicted
    generator: str | None = None  # the donor workspace whose model played (psp.donor)
    beatmap: object = None  # the map as played (for psp playtest --viewer)
    trajectories: dict = field(default_factory=dict)  # player_id -> (times (F,), poses (F, 3, 7)) of its rollout
    viewer: str = ""  # the viewer page's file name beside the report (--viewer)
    n_traj: int = N_TRAJ  # candidates per chunk of the rollouts
    selection: str = "best"  # which candidate each chunk kept (generator.rollout.selection); "" for world motion
    motion: str = "model"  # MOTIONS: the player model's rollouts, or the world's own motion model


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


@dataclass(frozen=True)
class WorldPlay:
    """An agent's play by the world's own motion model: what the playtest reads of a rollout."""

    times: np.ndarray  # (F,) song seconds
    poses: np.ndarray  # (F, 3, 7) in the game's frame for the agent's height
    result: object  # TorchSaber's SimResult of the play


def world_plays(players: pd.DataFrame, m, panel: pd.DataFrame, seed: int) -> tuple[dict, dict]:
    """The panel's agents on map ``m``, played by the world's own motion model with their true traits
    (``players``: psp.donor.world_players) and fresh draws keyed by the map's id: ({(player, map_id):
    WorldPlay}, {player: height})."""
    plays = {}
    for ids, poses, times, res in world_panel_plays(players, panel["player_id"], m.beatmap, m.map_id, seed):
        plays.update({(p, m.map_id): WorldPlay(times, poses[i], res[i]) for i, p in enumerate(ids)})
    heights = players.assign(player_id=players["player_id"].astype(str)).set_index("player_id")["height"]
    return plays, {p: float(heights[p]) for p in panel["player_id"].astype(str)}


def _outcomes(m, rollouts: dict, panel: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per-agent score, bombs and walls hit, and per-note failures (miss or bad cut), from TorchSaber: the
    verdict the rollout scored its trajectory with (``Rollout.result``), else the trajectory simulated anew."""
    heights = panel.set_index("player_id")["height"]
    bm, rows, notes = m.beatmap, [], []
    for r in panel.itertuples():
        ro = rollouts[(r.player_id, m.map_id)]
        res = (
            ro.result
            if ro.result is not None
            else simulate_batch(bm, ro.poses[None], ro.times, float(heights[r.player_id]))[0]
        )
        rows.append((r.player_id, float(res.score), int(res.bomb_hit.sum()), int(res.wall_hit.sum())))
        notes.append(
            pd.DataFrame(
                {
                    "player_id": r.player_id,
                    "band": r.band,
                    "note": np.arange(len(bm.notes.time)),
                    "time": bm.notes.time,
                    "x": bm.notes.x,
                    "y": bm.notes.y,
                    "direction": bm.notes.direction,
                    "failed": res.outcome != OUTCOME_GOOD,
                }
            )
        )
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


def read_observed(path) -> pd.DataFrame:
    """The per-note outcomes of ``path`` (``map_id,player_id,t,good``, optionally ``difficulty`` as psp's
    leaderboard export writes); TableError naming the file, row and field of the first bad value (a missing
    column, an empty id, t not a finite number ≥ 0, good not 0 or 1)."""
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise TableError("observed per-note outcomes not found", file=path, field="--observed")
    try:
        rows = pd.read_csv(path, dtype={"map_id": str, "player_id": str}, keep_default_na=False)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise TableError(f"unreadable CSV ({exc})", file=path) from None
    missing = [c for c in OBSERVED_COLUMNS if c not in rows.columns]
    if missing:
        raise TableError(
            f"missing column {missing[0]!r} (expected {','.join(OBSERVED_COLUMNS)})", file=path, field=missing[0]
        )
    t = pd.to_numeric(rows["t"], errors="coerce")
    good = pd.to_numeric(rows["good"], errors="coerce")
    checks = (
        ("map_id", rows["map_id"].str.strip() == "", "an empty map_id"),
        ("player_id", rows["player_id"].str.strip() == "", "an empty player_id"),
        ("t", ~(np.isfinite(t) & (t >= 0)), "t is not a song time in seconds (a finite number >= 0)"),
        ("good", ~good.isin([0, 1]), "good is not 0 or 1"),
    )
    for col, bad, why in checks:
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise TableError(f"row {i + 2}: {why} ({rows[col].iloc[i]!r})", file=path, field=col)
    out = pd.DataFrame(
        {
            "map_id": rows["map_id"].str.strip(),
            "player_id": rows["player_id"].str.strip(),
            "t": t.astype(float),
            "good": good.astype(int),
        }
    )
    if "difficulty" in rows.columns:
        out["difficulty"] = rows["difficulty"].astype(str).str.strip()
    return out


def auroc(score, label) -> float | None:
    """The area under the ROC curve of ``score`` for ``label`` (1 = positive), ties counted half (Mann-Whitney);
    None when one class is absent."""
    score, label = np.asarray(score, float), np.asarray(label, bool)
    n_pos, n_neg = int(label.sum()), int((~label).sum())
    if not n_pos or not n_neg:
        return None
    ranks = rankdata(score)
    return float((ranks[label].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def observed_rows(obs: pd.DataFrame, names: list[str], difficulty: str, path=None) -> pd.DataFrame:
    """The rows of ``obs`` for this map: those whose map_id is one of ``names`` (the playtest's map_id, the
    folder's or zip's name, with or without ``-<difficulty>``), else all rows of a file that holds one map; with a
    ``difficulty`` column, only the rows of ``difficulty``."""
    if "difficulty" in obs.columns:
        obs = obs[obs["difficulty"].str.lower() == difficulty.lower()]
        if not len(obs):
            raise TableError(f"no row of difficulty {difficulty!r}", file=path, field="difficulty")
    mine = obs[obs["map_id"].isin(names)]
    if len(mine):
        return mine.reset_index(drop=True)
    ids = obs["map_id"].unique()
    if len(ids) == 1:
        return obs.reset_index(drop=True)
    raise TableError(
        f"no row for this map (looked for map_id {', '.join(repr(n) for n in names)}; the file holds "
        f"{len(ids)} other maps)",
        file=path,
        field="map_id",
    )


def match_observed(data: PlaytestData, obs: pd.DataFrame) -> tuple[dict, pd.DataFrame]:
    """Score the panel's per-note failure share against ``obs`` (this map's observed rows): the per-note AUROC
    over every matched row, and per band. A row matches the note time nearest its t within ``MATCH_TOL``; notes
    of one time (``SAME_TIME``) share their mean failure share."""
    times = np.asarray(data.note_times, float)
    order = np.argsort(times, kind="stable")
    group = np.empty(len(times), np.int64)
    group[order] = np.cumsum(np.r_[0, np.diff(times[order]) > SAME_TIME])
    g_time = pd.Series(times).groupby(group).min().to_numpy()
    fail = data.notes.assign(group=group[data.notes["note"].to_numpy()])
    share = fail.groupby("group")["failed"].mean().reindex(range(len(g_time))).to_numpy(float)
    band_share = fail.groupby(["band", "group"])["failed"].mean().unstack("group").reindex(columns=range(len(g_time)))
    t = obs["t"].to_numpy(float)
    if not len(g_time):
        raise TableError("the map has no colour notes to match observed outcomes to", field="--observed")
    j = np.searchsorted(g_time, t)
    lo, hi = np.clip(j - 1, 0, len(g_time) - 1), np.clip(j, 0, len(g_time) - 1)
    at = np.where(np.abs(g_time[lo] - t) <= np.abs(g_time[hi] - t), lo, hi)
    ok = np.abs(g_time[at] - t) <= MATCH_TOL
    rows = pd.DataFrame(
        {
            "player_id": obs["player_id"].to_numpy()[ok],
            "t": t[ok],
            "time": g_time[at[ok]],
            "failed": obs["good"].to_numpy()[ok] == 0,
            "predicted": share[at[ok]],
        }
    )
    by_band = {}
    for b, label in data.panel.drop_duplicates("band").set_index("band")["band_label"].items():
        by_band[str(label)] = auroc(band_share.loc[b].to_numpy(float)[at[ok]], rows["failed"])
    out = {
        "observed_auroc": auroc(rows["predicted"], rows["failed"]),
        "rows": int(len(obs)),
        "matched": int(ok.sum()),
        "unmatched": int((~ok).sum()),
        "players": int(rows["player_id"].nunique()),
        "failures": int(rows["failed"].sum()),
        "by_band": by_band,
        "match_tolerance_s": MATCH_TOL,
    }
    return out, rows


def playtest(
    ws: Workspace,
    map_dir,
    difficulty: str | None = None,
    n_agents: int = 32,
    seed: int = 0,
    progress=None,
    n_traj: int | None = None,
    generator=None,
    observed=None,
    selection: str | None = None,
    motion: str = "model",
    top: int = 0,
) -> PlaytestData:
    """Play ``n_agents`` agents on one difficulty (default the hardest Standard one) of the map at ``map_dir``,
    with ws's player model or a donor's (``generator``, else the manifest's link: psp.donor); ``observed``: a
    per-note outcome CSV scored against the panel's failures (:func:`match_observed`); ``selection``: which
    candidate each chunk keeps (generator.rollout.selection; default the workspace's, :func:`workspace_selection`);
    ``motion="world"``: the donor world's own motion model moves the agents instead (:func:`world_plays`);
    ``top``: the panel's last ``top`` agents are the population's strongest (psp.agents.agent_panel)."""
    import time

    t0 = time.perf_counter()
    if not ws.root.is_dir():
        raise WorkspaceError("workspace folder not found", file=ws.root)
    if n_agents < 1:
        raise TableError(f"expected --agents >= 1, got {n_agents}", field="--agents")
    if motion not in MOTIONS:
        raise TableError(f"expected --motion {' or '.join(MOTIONS)}, got {motion!r}", field="--motion")
    if motion == "world" and (selection or n_traj):
        raise TableError(
            "--selection and --n-traj choose among the learned model's candidates; the world's motion model plays "
            "each agent once",
            field="--selection" if selection else "--n-traj",
        )
    obs = read_observed(observed) if observed is not None else None
    home = model_home(ws, generator)
    players = world_players(home) if motion == "world" else None
    maps = read_new_maps(map_dir, difficulty)
    m = max(maps, key=lambda x: DIFFICULTIES.index(x.difficulty)) if difficulty is None else maps[0]
    if obs is not None:
        stem = m.origin.stem if m.origin.suffix.lower() == ".zip" else m.origin.name
        obs = observed_rows(obs, [m.map_id, stem, f"{stem}-{m.difficulty}"], m.difficulty, observed)
    panel = agent_panel(grid_split(home.ws), n_agents, seed, top=top)
    if motion == "world":
        n_traj, selection = 1, ""
        rollouts, heights = world_plays(players, m, panel, seed)
    else:
        todo = panel.assign(map_id=m.map_id, role=AGENT)[["player_id", "map_id", "role"]]
        n_traj, selection = n_traj or N_TRAJ, selection or workspace_selection(ws, home)
        rollouts, heights = roll_out(ws, [m], todo, seed, progress, n_traj, selection, home=home)
    panel = band_labels(panel).assign(height=lambda f: f["player_id"].map(heights))
    scores, notes = _outcomes(m, rollouts, panel)
    panel = panel.merge(scores, on="player_id")
    bm = m.beatmap
    nps = len(bm.notes.time) / max(bm.song_duration, 1e-9)
    title = f"{bm.metadata.get('song_name') or m.map_id} · {m.difficulty}"
    data = PlaytestData(
        m.map_id,
        title,
        m.difficulty,
        float(bm.song_duration),
        panel,
        notes,
        np.asarray(bm.notes.time, float),
        int(len(bm.bombs.time)),
        int(len(bm.walls.time)),
        map_percentile(ws, m.difficulty, float(panel["score"].mean()), nps),
        generator=str(home.ws.root) if home.donor else None,
        beatmap=bm,
        trajectories={p: (r.times, r.poses) for (p, _), r in rollouts.items()},
        n_traj=int(n_traj),
        selection=selection,
        motion=motion,
    )
    if obs is not None:
        data.observed, data.observed_notes = match_observed(data, obs)
    data.seconds = round(time.perf_counter() - t0, 1)
    return data


def playtest_summary(data: PlaytestData) -> dict:
    """Plain numbers of a playtest (psp playtest --json): the map, the panel's scores per band, the percentile,
    observed_auroc (None without observed outcomes, or with one class only)."""
    bands = data.panel.groupby(["band", "band_label"])["score"].agg(["count", "mean"]).reset_index()
    panel = data.panel[["player_id", "skill", "band", "score"]]
    return {
        "map_id": data.map_id,
        "title": data.title,
        "difficulty": data.difficulty,
        "agents": int(len(data.panel)),
        "mean_score": float(data.panel["score"].mean()),
        "seconds": data.seconds,
        "generator": data.generator,
        "motion": data.motion,
        "n_traj": data.n_traj if data.motion == "model" else None,
        "selection": data.selection or None,
        "bands": [
            {"band": r.band_label, "agents": int(r.count), "mean_score": float(r.mean)} for r in bands.itertuples()
        ],
        "panel": [
            {"player_id": str(r.player_id), "skill": float(r.skill), "band": int(r.band), "score": float(r.score)}
            for r in panel.itertuples()
        ],
        "percentile": data.percentile,
        "observed_auroc": data.observed.get("observed_auroc"),
        "observed": data.observed or None,
    }
