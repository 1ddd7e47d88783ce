"""``psp generate``'s library half: one :class:`GenerateRequest` → :func:`generate` → the registered source it
names (psp.sources: K rollouts, P tracked plays, the oracle) plans its jobs, runs them (local or Ray, resumable)
and writes its rows; the panels registered on that source (the agent and expert panels on K) join its plan.

The names below are the generate side's public ones, wherever they live: the request and the grid
(psp.sources.base), the player model's loading (psp.playermodel).
"""

from __future__ import annotations

from generator.errors import TableError, WorkspaceError
from psp.playermodel import grid_split, job_maker, load_generator, load_player_model
from psp.sources.base import GRIDS, GenerateRequest, check_k_split, grid_pairs
from psp.sources.registry import get, panels_of
from psp.workspace import Workspace

__all__ = [
    "GRIDS",
    "GenerateRequest",
    "check_k_split",
    "generate",
    "grid_pairs",
    "grid_split",
    "job_maker",
    "load_generator",
    "load_player_model",
    "plan_jobs",
]


def plan_jobs(ws: Workspace, req: GenerateRequest, split, cache=None):
    """The job table of ``req.source`` for ``split``'s grid, its panels' jobs included (``cache``: the player
    model's, for K's elite jobs)."""
    source = get(req.source)
    return source.plan(ws, req, split, cache, panels_of(source.name))


def generate(ws: Workspace, req: GenerateRequest, progress: bool = True) -> dict:
    """Run ``req`` (see the module docstring); raises a PspError before writing anything for a bad flag or a
    missing input."""
    req.check()
    if not ws.root.is_dir():
        raise WorkspaceError("workspace folder not found", file=ws.root, hint="build one with `psp world --out WS`")
    source = get(req.source)
    if source.generate is None:
        raise TableError(
            f"{source.name} rows are made by a {source.panel_of} run, not a run of their own",
            field="--synthetic",
            hint=f"psp generate --synthetic {source.panel_of} with the panel's flag",
        )
    source.refuse(req)
    return source.generate(ws, req, progress, panels_of(source.name))
