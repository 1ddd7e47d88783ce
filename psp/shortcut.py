"""The skill quantile of each grid pair, as a skill-matched rollout job has it (``psp report --skill-ranks``).

Skill-matched selection (``generator.rollout.selection``) keeps each chunk's candidate at the player's skill
quantile: the mean percentile of the job's exemplar plays' scores among the train and ref plays of their maps
(``generator.rollout.grid.JobMaker.skill``). The report's shortcut baseline reads the agent panel's K scores on the
map at that quantile, with no rollout of the player. This module remakes each quantile exactly: the skill job of
the pair (N_ref 5, 32 candidates, own exemplars) for every seed K.csv has, its exemplars drawn from the job's own
seed by the workspace's job maker. Written to :func:`ranks_path` (player_id, map_id, seed, rank, n_exemplars).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from generator.errors import WorkspaceError
from generator.io import write_csv_atomic
from generator.rollout.grid import Variant, plan
from psp.playermodel import job_maker, load_generator
from psp.report_files import ranks_path
from psp.workspace import Workspace

PAIR = ["player_id", "map_id"]
N_REF = 5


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
