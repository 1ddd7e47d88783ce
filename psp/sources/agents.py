"""The population agents' panel (psp.agents) as a source: A main players, one per skill stratum, who play
every grid map in K's run (``psp generate --agents-per-map A``; rows flagged ``exemplars = agent`` in K.csv,
and in oracle.csv for the oracle diagnostic) and enable the agents-only fit configurations ``K-agents`` and
``oracle-agents`` (R + the panel's rows on the maps of N ∪ R, no own-player row; psp.agents.agent_training_rows).
A donor's panel (psp.donor) writes the same rows on a workspace without motion."""

from __future__ import annotations

import json

import pandas as pd

from generator.io import write_json_atomic
from generator.rollout.grid import Variant, plan
from generator.rollout.selection import prediction_selection
from psp.agents import AGENT, agent_pairs, agent_panel, grid_maps, load_agent_rows, panel_record
from psp.sources.base import FitConfig, GenerateRequest, Source
from psp.workspace import Workspace


def panel_jobs(split, req: GenerateRequest, panel: pd.DataFrame, flag: str) -> pd.DataFrame:
    """A panel's jobs on every grid map, with the largest requested n_ref and n_traj and the predictions'
    selection among the requested ones, flagged ``exemplars = flag`` (psp.agents: population agents or the
    expert reference players)."""
    variant = Variant(max(req.n_ref), max(req.n_traj), prediction_selection(req.selection) or "best", flag)
    return plan(agent_pairs(panel, grid_maps(split, req.grid)), [variant], req.seed)


def plan_agents(ws: Workspace, req: GenerateRequest, split, cache=None, panels=()) -> pd.DataFrame | None:
    """The agent panel's jobs on every grid map (None when the request asks for no agents)."""
    if not req.agents_per_map:
        return None
    return panel_jobs(split, req, agent_panel(split, req.agents_per_map, req.seed, top=req.top_agents), AGENT)


def record_agents(ws: Workspace, table: str, split, req: GenerateRequest, rewritten: bool = False) -> None:
    """Keep the panel of a run with agents in WS/synthetic/<table>.json under ``agents`` (the latest panel:
    psp fit and psp recommend --maps use its players' rows). A table its run rewrites whole (``rewritten``: the
    oracle's) drops the entry when the run has no agents; a table that merges runs (K.csv) keeps it."""
    meta_path = ws.synthetic_meta(table)
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    if not req.agents_per_map:
        if rewritten and meta.pop("agents", None) is not None:
            write_json_atomic(meta_path, meta)
        return
    panel = agent_panel(split, req.agents_per_map, req.seed, top=req.top_agents)
    meta["agents"] = panel_record(panel, req.seed, req.top_agents)
    write_json_atomic(meta_path, meta)


def panel_rows(source: str):
    """The loader of ``source``'s agent rows as a fit uses them (psp.agents.load_agent_rows: the recorded
    panel's selected rows, or None when the table has none)."""

    def rows(ws: Workspace, n_ref: int, selection: str | None):
        return load_agent_rows(ws.synthetic_csv(source), source, n_ref, ws.synthetic_meta(source), selection=selection)

    return rows


SOURCE = Source(
    name="agents",
    plan=plan_agents,
    table="K",
    panel_of="K",
    record=record_agents,
    configs=(
        FitConfig("K-agents", ("K",), agents=True, default=True, rows=panel_rows("K")),
        FitConfig("oracle-agents", ("oracle",), agents=True, rows=panel_rows("oracle")),
    ),
)
