"""shortcut: the baseline that isolates the skill-quantile shortcut, as rows the FM can fit beside K.

Skill-matched K rows keep each chunk's candidate at the player's skill quantile, read from the exemplar plays'
scores: a shortcut that feeds the player's score percentile into K. This source has no rollout of the player at
all (no exemplar motion): each grid pair's row is the agent panel's K scores on the pair's map read at the pair's
skill quantile (:func:`psp.shortcut.shortcut_baseline`, the rule Q3's partial r uses). Its inputs are the pairs'
skill ranks (``psp report --skill-ranks``: ``WS/synthetic/K.runs/skill-ranks.csv``) and the agent panel's rows in
K.csv (``psp generate --synthetic K --agents-per-map 8``); it writes ``WS/synthetic/shortcut.csv`` (one row per
grid pair that has a quantile and agent rows on its map) and ``shortcut.json``. ``fm:shortcut`` against ``fm:K``
on N says how much the player's own rollouts add beyond the shortcut. A diagnostic: fitted alone and only when
named (``psp fit --synthetic K,shortcut``), never in the recommender.
"""

from __future__ import annotations

import sys
import time

import pandas as pd

from generator.errors import TableError, WorkspaceError
from generator.io import file_digest, write_csv_atomic, write_json_atomic
from psp.playermodel import grid_split
from psp.report_files import ranks_path
from psp.shortcut import AGENTS_COMMAND, PAIR, RANKS_COMMAND, panel_rows, shortcut_baseline
from psp.sources.base import FitConfig, GenerateRequest, Source, check_k_split, grid_pairs, own_rows
from psp.splits import split_fingerprint
from psp.workspace import Workspace

SHORTCUT = "shortcut"  # the source's name: its rows' source, its table and its fit configuration
COLUMNS = ["player_id", "map_id", "score", "source"]


def _read(path, what: str, hint: str) -> pd.DataFrame:
    """A CSV the shortcut needs; a WorkspaceError naming the command that writes it when it is missing."""
    if not path.exists():
        raise WorkspaceError(f"the shortcut baseline needs {what}", file=path, hint=hint)
    return pd.read_csv(path, dtype={"player_id": str, "map_id": str})


def shortcut_inputs(ws: Workspace) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(skill ranks, the agent panel's K rows): the refusal names the command to run for whichever is missing."""
    ranks = _read(ranks_path(ws), "each pair's skill quantile (skill-ranks.csv)", RANKS_COMMAND)
    if not {*PAIR, "rank"} <= set(ranks.columns):
        raise TableError("skill ranks need player_id, map_id and rank", file=ranks_path(ws), hint=RANKS_COMMAND)
    k = _read(ws.synthetic_csv("K"), "the agent panel's K rows", AGENTS_COMMAND)
    agents = panel_rows(k)
    if not len(agents):
        raise WorkspaceError(
            "the shortcut baseline needs the agent panel's K rows; K.csv has none (exemplars agent)",
            file=ws.synthetic_csv("K"),
            field="exemplars",
            hint=AGENTS_COMMAND,
        )
    return ranks, agents


def plan_shortcut(ws: Workspace, req: GenerateRequest, split, cache=None, panels=()) -> pd.DataFrame:
    """The pairs the shortcut reads: every grid pair (N, R or both, each once)."""
    return grid_pairs(split, req.grid)


def shortcut_rows(ws: Workspace, req: GenerateRequest, split) -> tuple[pd.DataFrame, dict]:
    """The rows (one per grid pair with a quantile and agent rows on its map) and the counts of pairs left out."""
    ranks, agents = shortcut_inputs(ws)
    pairs = plan_shortcut(ws, req, split)
    ranked = pairs.merge(ranks[PAIR].drop_duplicates(), on=PAIR)
    base = shortcut_baseline(ranks, agents, pairs)
    rows = pd.DataFrame(
        {"player_id": base["player_id"], "map_id": base["map_id"], "score": base["baseline"], "source": SHORTCUT}
    )
    left = {
        "pairs": int(len(pairs)),
        "no_rank": int(len(pairs) - len(ranked)),
        "no_agent_rows": int(len(ranked) - len(rows)),
    }
    return rows[COLUMNS], left


def generate_shortcut(ws: Workspace, req: GenerateRequest, progress: bool = True, panels=()) -> dict:
    """The agent panel's scores read at each grid pair's skill quantile → WS/synthetic/shortcut.csv (rewritten
    whole; no rollout, so no run folder) and shortcut.json (the split, the inputs' digests, the pairs left out).
    The pairs left out (no skill rank, or no agent rows on the map) are counted on stderr."""
    t0 = time.perf_counter()
    split = grid_split(ws)
    check_k_split(ws, split)  # agent rows (and the ranks made from K's jobs) of another split are refused
    rows, left = shortcut_rows(ws, req, split)
    if not len(rows):
        raise WorkspaceError(
            "no grid pair has both a skill quantile and agent rows on its map",
            file=ranks_path(ws),
            hint=f"{RANKS_COMMAND}; {AGENTS_COMMAND}",
        )
    if left["no_rank"] or left["no_agent_rows"]:
        print(
            f"shortcut: left out {left['no_agent_rows']} pairs whose map has no agent rows and {left['no_rank']} "
            f"without a skill rank (of {left['pairs']} grid pairs)",
            file=sys.stderr,
        )
    write_csv_atomic(ws.synthetic_csv(SHORTCUT), rows)
    meta = {
        "source": SHORTCUT,
        "split": split_fingerprint(split),
        "grid": list(req.grid),
        "inputs": {"skill_ranks": file_digest(ranks_path(ws)), "K": file_digest(ws.synthetic_csv("K"))},
        "rows": int(len(rows)),
        "left_out": left,
    }
    write_json_atomic(ws.synthetic_meta(SHORTCUT), meta)
    return {
        "source": SHORTCUT,
        "jobs": left["pairs"],
        "rows": int(len(rows)),
        "left_out": left,
        "seconds": round(time.perf_counter() - t0, 1),
        "output": str(ws.synthetic_csv(SHORTCUT)),
        "summary": [{"count": int(len(rows)), "mean": float(rows["score"].mean())}],
    }


def refuse_shortcut(req: GenerateRequest) -> None:
    """The flags of rollout runs the shortcut has no use for (it reads K's rows, it plays nothing)."""
    taken = {
        "--agents-per-map": bool(req.agents_per_map),
        "--experts": bool(req.experts),
        "--elite": req.elite or req.elite_paper,
        "--generator": req.generator is not None,
        "--max-jobs": req.max_jobs is not None,
    }
    for flag, given in taken.items():
        if given:
            raise TableError(
                f"{flag} belongs to a rollout run; the {SHORTCUT} baseline reads K's agent rows and plays nothing",
                field=flag,
                hint=f"{AGENTS_COMMAND}, then psp generate --workspace WS --synthetic {SHORTCUT}",
            )


SOURCE = Source(
    name=SHORTCUT,
    plan=plan_shortcut,
    generate=generate_shortcut,
    refuse=refuse_shortcut,
    load=lambda load: own_rows(load, SHORTCUT),
    configs=(FitConfig(SHORTCUT, (SHORTCUT,)),),
    diagnostic=True,
    hint=f"psp generate --workspace WS --synthetic {SHORTCUT} (after {RANKS_COMMAND})",
)
