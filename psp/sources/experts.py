"""The expert reference players (psp.agents.expert_panel) as a source: the paper's plan for P rows. E experts
drawn for a seed from the top 5 % of main players play every grid map in K's run (``psp generate --synthetic
K --experts 3``; rows flagged ``exemplars = expert``, the panel recorded in K.json), P tracks exactly those
rollouts (psp.sources.p), and a fit takes the experts' K rows beside their P rows in configuration KP, through
the panels' one rule (psp.agents.agent_training_rows). ``KP-own`` leaves the experts' K rows out: KP − KP-own
is what the untracked rollouts add."""

from __future__ import annotations

import json

import pandas as pd

from generator.io import write_json_atomic
from psp.agents import EXPERT, EXPERT_SHARE, expert_panel, panel_record
from psp.sources.agents import panel_jobs
from psp.sources.base import FitConfig, FitLoad, FitRows, GenerateRequest, Source
from psp.tables import load_synthetic
from psp.workspace import Workspace


def plan_experts(ws: Workspace, req: GenerateRequest, split, cache=None, panels=()) -> pd.DataFrame | None:
    """The expert panel's jobs on every grid map (None when the request asks for no experts)."""
    if not req.experts:
        return None
    return panel_jobs(split, req, expert_panel(split, req.experts, req.seed), EXPERT)


def record_experts(ws: Workspace, table: str, split, req: GenerateRequest) -> None:
    """Keep a K run's expert panel in K.json under ``experts`` (what psp generate --synthetic P --from K
    tracks)."""
    if not req.experts or table != "K":
        return
    meta_path = ws.synthetic_meta(table)
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    meta["experts"] = {**panel_record(expert_panel(split, req.experts, req.seed), req.seed), "share": EXPERT_SHARE}
    write_json_atomic(meta_path, meta)


def load_expert_k(load: FitLoad) -> FitRows | None:
    """The expert reference players' K rows (exemplars ``expert``) on the pairs of the reference rows loaded
    before (P's paper-plan rows): the rollouts the P rows tracked, which configuration KP takes beside them.
    None when there are no reference rows or K.csv has no expert rows. They stay out of the recommender."""
    refs = [r.references for r in load.loaded.values() if r is not None and r.references is not None]
    refs = [r for r in refs if len(r)]
    path = load.path
    if not refs or not path.exists() or "exemplars" not in pd.read_csv(path, nrows=0).columns:
        return None
    if not (pd.read_csv(path, usecols=["exemplars"], dtype=str)["exemplars"] == EXPERT).any():
        return None
    rows = load_synthetic(path, "K", n_ref=load.n_ref, exemplars=EXPERT, selection=load.selection).frame
    references = pd.concat(refs, ignore_index=True)
    keys = pd.MultiIndex.from_frame(references[["player_id", "map_id"]].astype(str))
    rows = rows[pd.MultiIndex.from_frame(rows[["player_id", "map_id"]].astype(str)).isin(keys)]
    if not len(rows):
        return None
    return FitRows(references=rows[["player_id", "map_id", "score", "source"]].reset_index(drop=True), recommend=False)


SOURCE = Source(
    name="experts",
    plan=plan_experts,
    table="K",
    panel_of="K",
    record=record_experts,
    load=load_expert_k,
    configs=(FitConfig("KP-own", ("K", "P"), references=("P",)),),
)
