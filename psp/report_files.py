"""Where the report's optional analyses live in a workspace (next to what they are made from), kept free of heavy
imports so that ``reports.inputs`` can find them without loading torch:

* ``plan_rows_path`` — the latest rows of one kind of P plan (``psp generate --synthetic P``), kept when a later
  plan's rows replace P.csv: Q5's control;
* ``ranks_path`` — each K pair's skill quantile as its jobs had it (``psp report --skill-ranks``);
* ``style_path`` — the oracle player classifier's answer (``psp report --style``);
* ``traces_path`` — an elite and a novice player's hand traces on one held-out map (``psp report --traces``).
"""

from __future__ import annotations

from pathlib import Path

from psp.workspace import Workspace


def plan_rows_path(ws: Workspace, origin: str, mode: str) -> Path:
    """The latest rows of P plans of ``origin`` (K or human) × ``mode`` (paper or pairs)."""
    return ws.synthetic_runs("P") / f"rows-{origin}-{mode}.csv"


def ranks_path(ws: Workspace) -> Path:
    return ws.synthetic_runs("K") / "skill-ranks.csv"


def style_path(ws: Workspace) -> Path:
    return ws.synthetic_runs("K") / "style.json"


def traces_path(ws: Workspace) -> Path:
    return ws.synthetic_runs("K") / "traces.npz"
