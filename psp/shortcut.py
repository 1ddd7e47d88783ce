"""The skill quantile of each grid pair, as a skill-matched rollout job has it (``psp report --skill-ranks``).

Skill-matched selection (``generator.rollout.selection``) keeps each chunk's candidate at the player's skill
quantile: the mean percentile of the job's exemplar plays' scores among the train and ref plays of their maps
(``generator.rollout.grid.JobMaker.skill``). The report's shortcut baseline reads the agent panel's K scores on the
map at that quantile, with no rollout of the player. This module remakes each quantile exactly: the skill job of
the pair (N_ref 5, 32 candidates, own exemplars) for every seed K.csv has, its exemplars drawn from the job's own
seed by the workspace's job maker. Written to :func:`ranks_path` (player_id, map_id, seed, rank, n_exemplars).

The baseline's rule has its one home here (:func:`panel_rows`, :func:`shortcut_baseline`): the report's Q3 reads it
for the partial r, and the ``shortcut`` synthetic source (``psp.sources.shortcut``) writes it as rows the FM fits.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import WorkspaceError
from generator.io import write_csv_atomic
from generator.rollout.grid import Variant, plan
from generator.rollout.selection import prediction_selection
from psp.playermodel import job_maker, load_generator
from psp.report_files import ranks_path
from psp.workspace import Workspace

PAIR = ["player_id", "map_id"]
N_REF = 5
N_TRAJ = 32
AGENT = "agent"  # the agent panel's rows in K.csv (psp.agents)
RANKS_COMMAND = "psp report --workspace WS --skill-ranks"
AGENTS_COMMAND = "psp generate --workspace WS --synthetic K --agents-per-map 8"


def skill_ranks(ws: Workspace, n_ref: int = N_REF) -> pd.DataFrame:
    """Each grid pair's skill quantile per seed of its own-exemplar K rows (skill jobs at ``n_ref``)."""
    path = ws.synthetic_csv("K")
    if not path.exists():
        raise WorkspaceError(
            "no K rows whose pairs to rank", file=path, hint="psp generate --workspace WS --synthetic K"
        )
    k = pd.read_csv(path, dtype={"player_id": str, "map_id": str})
    if "exemplars" in k.columns:
        k = k[k["exemplars"].astype(str).str.strip().str.lower() == "own"]
    seeds = sorted(int(s) for s in k["seed"].dropna().unique()) if "seed" in k.columns else [0]
    _, model, cache, reader, _ = load_generator(ws)
    maker = job_maker(cache, model, reader)
    pairs = k[PAIR].drop_duplicates()
    jobs = pd.concat([plan(pairs, [Variant(n_ref, 32, "skill")], s) for s in seeds], ignore_index=True)
    made = [maker.job(j) for j in jobs.itertuples()]
    jobs["rank"] = [m[0].rank for m in made]
    jobs["n_exemplars"] = [m[1] for m in made]
    return jobs[PAIR + ["seed", "rank", "n_exemplars"]]


def write_skill_ranks(ws: Workspace, n_ref: int = N_REF) -> Path:
    rows = skill_ranks(ws, n_ref)
    write_csv_atomic(ranks_path(ws), rows)
    return ranks_path(ws)


def _text(frame: pd.DataFrame, col: str) -> pd.Series:
    return frame[col].astype(str).str.strip().str.lower()


def panel_rows(k: pd.DataFrame) -> pd.DataFrame:
    """The agent panel's K rows the shortcut reads: those at the main settings (N_ref 5, 32 candidates, the agent
    rows' prediction selection) when there are any, else every agent row (a column the table lacks reads as its
    main value; a table without ``exemplars`` has no agent rows)."""
    if "exemplars" not in k.columns:
        return k.iloc[:0]
    agents = k[_text(k, "exemplars") == AGENT]
    keep = np.ones(len(agents), dtype=bool)
    for col, want in (("n_ref", N_REF), ("n_traj", N_TRAJ)):
        if col in agents.columns:
            keep &= pd.to_numeric(agents[col], errors="coerce").to_numpy() == float(want)
    if "selection" in agents.columns and len(agents):
        rule = prediction_selection(agents["selection"].dropna().astype(str)) or "best"
        keep &= (_text(agents, "selection") == rule).to_numpy()
    main = agents[keep]
    return main if len(main) else agents


def shortcut_baseline(ranks: pd.DataFrame, agents: pd.DataFrame, pairs: pd.DataFrame) -> pd.DataFrame:
    """Per pair: the agent panel's K scores on the pair's map read at the pair's skill quantile (the mean over
    its jobs' ranks, ``rank`` in 0–1, clipped; numpy's linear quantile); pairs whose map has no agent rows are
    left out. Columns: player_id, map_id, rank, baseline."""
    q = ranks.groupby(PAIR, as_index=False)["rank"].mean().merge(pairs[PAIR].drop_duplicates(), on=PAIR)
    by_map = {m: np.sort(g.to_numpy(float)) for m, g in agents.groupby("map_id")["score"]}
    q = q[q["map_id"].isin(by_map)].copy()
    q["baseline"] = [
        float(np.quantile(by_map[m], min(max(float(r), 0.0), 1.0))) for m, r in zip(q["map_id"], q["rank"])
    ]
    return q.reset_index(drop=True)
