"""Skill-matched against best-of-n selection: how each calibrates to the human scores, and what the skill
quantile alone would give.

Reads a workspace whose K.csv holds both selections' rows for the grid pairs (``psp generate --workspace WS
--synthetic K --selection best,skill``) and prints, per selection at n_ref 5 and 32 candidates with the pairs'
own exemplars: the mean K score, Pearson r with the human score pooled over pairs and within maps (map means
removed, maps with two or more pairs). Then the control: each skill job's rank (the mean percentile of its
exemplar plays on their maps, remade by the job maker from the job's seed) used as the prediction by itself, and
the partial within-map r of the skill rows given that rank — what the rollouts add beyond the player's percentile.
With rows of several seeds (``psp generate --seed S`` again) each seed is printed alone, then their mean per
pair (what ``psp fit`` reads: repeats of a variant are averaged).
With an agent panel in K.csv (``psp generate --agents-per-map A``) the report's shortcut baseline too: the panel's K
scores on the map read at the pair's rank (no rollout of the player), and each selection's partial within-map r
beyond it on N. ``--fm`` then fits the paper's FM (``psp.experiment.run_paper``, configurations none and K) with
the K rows of each selection and with the baseline in their place, on the same pairs: the FM's MSE on N with and
without the player's own rollouts.
The FM side is ``psp fit --selection best`` against ``--selection skill`` (benchmarks/agents.py compares fits).

    .venv/bin/python benchmarks/selection.py --workspace WS [--fm] [--seeds 3] [--model bayes]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the package, not benchmarks/generator.py

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

PAIR = ["player_id", "map_id"]


def within(frame: pd.DataFrame, cols: list[str]) -> pd.DataFrame:
    """``cols`` with their map means removed, on maps with two or more pairs."""
    multi = frame[frame.groupby("map_id")["map_id"].transform("size") >= 2].copy()
    for c in cols:
        multi[c] = multi[c] - multi.groupby("map_id")[c].transform("mean")
    return multi


def r(a, b) -> float:
    """Pearson r; NaN with fewer than 3 values (the N grid has one pair a map: no within-map r)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.corrcoef(a, b)[0, 1]) if len(a) >= 3 else float("nan")


def partial_r(y, x, z) -> float:
    """Pearson r of y and x once a linear fit on z is removed from both."""
    Z = np.c_[np.ones(len(z)), np.asarray(z, float)]
    res = [v - Z @ np.linalg.lstsq(Z, v, rcond=None)[0] for v in (np.asarray(y, float), np.asarray(x, float))]
    return r(*res)


def ranks(ws) -> pd.DataFrame:
    """Each own pair's rank per seed as its skill job had it (psp.shortcut: the job maker, the job's own seed);
    read from WS/synthetic/K.runs/skill-ranks.csv when ``psp report --skill-ranks`` wrote it."""
    from psp.report_files import ranks_path
    from psp.shortcut import skill_ranks

    path = ranks_path(ws)
    return pd.read_csv(path, dtype={"player_id": str, "map_id": str}) if path.exists() else skill_ranks(ws)


def shortcut_lines(k_all: pd.DataFrame, got: dict, q: pd.DataFrame, test: pd.DataFrame) -> pd.DataFrame | None:
    """The agent-panel baseline on N (reports.selection_questions) and each selection's partial r beyond it."""
    from reports.selection_questions import shortcut_baseline

    agents = k_all[(k_all["exemplars"] == "agent") & (k_all["n_ref"] == 5)]
    if not len(agents):
        print("(no agent panel in K.csv: psp generate --agents-per-map A for the shortcut baseline)")
        return None
    base = shortcut_baseline(q, agents, q[PAIR])
    on_n = base.merge(test[PAIR + ["score"]], on=PAIR)
    w = within(on_n, ["baseline", "score"])
    print(
        f"{'agents at the rank, N':<28} {len(on_n):>6} {on_n['baseline'].mean():>7.3f} "
        f"{r(on_n['baseline'], on_n['score']):>9.3f} {r(w['baseline'], w['score']):>9.3f}"
    )
    for sel, both in got.items():
        f = within(both.merge(on_n[PAIR + ["baseline"]], on=PAIR), ["k", "score", "baseline"])
        print(
            f"partial within-map r({sel} K, human | agents at the rank) on N = "
            f"{partial_r(f['score'], f['k'], f['baseline']):.3f} ({len(f)} pairs)"
        )
    return base


def fm_lines(ws, got: dict, base: pd.DataFrame | None, seeds: int, model: str) -> None:
    """FM none and K on N with each selection's K rows, and with the baseline as the K rows (same pairs)."""
    import tempfile

    from psp.experiment import run_paper
    from psp.splits import read_split

    split = read_split(ws.splits_dir / "paper")
    tables = {sel: both[PAIR + ["k"]].rename(columns={"k": "score"}) for sel, both in got.items()}
    if base is not None:
        tables["agents at the rank (no rollout)"] = base[PAIR + ["baseline"]].rename(columns={"baseline": "score"})
    print(f"\n{'FM (' + model + ') on N, K rows from':<36} {'MSE fm:none':>12} {'MSE fm:K':>10} {'r fm:K':>8}")
    for name, rows in tables.items():
        with tempfile.TemporaryDirectory() as out:
            m = run_paper(
                split,
                rows.assign(source="K"),
                out,
                configs=("none", "K"),
                seeds=range(seeds),
                model=model,
                progress=False,
            )["configs"]
        print(f"{name:<36} {m['fm:none']['mse']:>12.5f} {m['fm:K']['mse']:>10.5f} {m['fm:K']['r']:>8.3f}")


def _line(label: str, both: pd.DataFrame) -> pd.DataFrame:
    """Print the mean, pooled and within-map r of ``both`` (PAIR, k, score); return it."""
    w = within(both, ["k", "score"])
    print(
        f"{label:<28} {len(both):>6} {both['k'].mean():>7.3f} {r(both['k'], both['score']):>9.3f} "
        f"{r(w['k'], w['score']):>9.3f}"
    )
    return both


def main(argv: list[str] | None = None) -> int:
    from psp.workspace import Workspace

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", type=Path, required=True)
    ap.add_argument(
        "--fm", action="store_true", help="also fit the paper FM with each selection's rows and with the baseline"
    )
    ap.add_argument("--seeds", type=int, default=3, help="FM seeds (default 3)")
    ap.add_argument("--model", default="bayes", help="FM kind: bayes or sgd (default bayes)")
    args = ap.parse_args(argv)
    ws = Workspace.at(args.workspace)
    human = pd.read_csv(ws.human_csv, dtype={"player_id": str, "map_id": str})[PAIR + ["score"]]
    k_all = pd.read_csv(
        ws.synthetic_csv("K"), dtype={"player_id": str, "map_id": str, "selection": str, "exemplars": str}
    )
    k = k_all[(k_all["n_ref"] == 5) & (k_all["n_traj"] == 32) & (k_all["exemplars"] == "own")]
    print(f"{'rows':<28} {'pairs':>6} {'mean':>7} {'pooled r':>9} {'within r':>9}")
    print(f"{'human, all plays':<28} {len(human):>6} {human['score'].mean():>7.3f}")
    got = {}
    for sel in ("best", "skill"):
        rows = k[k["selection"] == sel]
        if not len(rows):
            print(f"{sel:<28} (no rows: psp generate --selection {sel})")
            continue
        seeds = sorted(rows["seed"].unique())
        for seed in seeds if len(seeds) > 1 else []:
            one = rows[rows["seed"] == seed].groupby(PAIR, as_index=False)["score"].mean()
            _line(f"{sel}, seed {seed}", one.rename(columns={"score": "k"}).merge(human, on=PAIR))
        part = rows.groupby(PAIR, as_index=False)["score"].mean()
        got[sel] = _line(
            sel if len(seeds) == 1 else f"{sel}, mean of {len(seeds)} seeds",
            part.rename(columns={"score": "k"}).merge(human, on=PAIR),
        )
    if not got:
        return 0
    q = ranks(ws)
    q = q.groupby(PAIR, as_index=False)["rank"].mean()
    if "skill" in got:
        both = got["skill"].merge(q.rename(columns={"rank": "q"}), on=PAIR)
        w = within(both, ["k", "score", "q"])
        print(
            f"{'skill rank alone (control)':<28} {len(both):>6} {both['q'].mean():>7.3f} "
            f"{r(both['q'], both['score']):>9.3f} {r(w['q'], w['score']):>9.3f}"
        )
        print(
            f"partial within-map r(skill K, human | rank) = {partial_r(w['score'], w['k'], w['q']):.3f}; "
            f"within-map r(skill K, rank) = {r(w['k'], w['q']):.3f}"
        )
    from psp.splits import read_split

    test = read_split(ws.splits_dir / "paper").test
    base = shortcut_lines(k_all, got, q, test)
    if args.fm:
        fm_lines(ws, got, base, args.seeds, args.model)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
