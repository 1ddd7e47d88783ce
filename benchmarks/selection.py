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
The FM side is ``psp fit --selection best`` against ``--selection skill`` (benchmarks/agents.py compares fits).

    .venv/bin/python benchmarks/selection.py --workspace WS
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # the package, not benchmarks/generator.py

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


def ranks(ws, rows: pd.DataFrame) -> pd.Series:
    """Each skill row's rank as its job had it (psp.generate's job maker, the job's own seed)."""
    from generator.rollout.grid import Variant, plan
    from psp.generate import job_maker, load_generator

    _, model, cache, reader, _ = load_generator(ws)
    maker = job_maker(cache, model, reader)
    seeds = sorted(rows["seed"].unique())
    jobs = pd.concat([plan(rows[PAIR].drop_duplicates(), [Variant(5, 32, "skill")], int(s)) for s in seeds])
    jobs["rank"] = [maker.job(j)[0].rank for j in jobs.itertuples()]
    return jobs.groupby(PAIR)["rank"].mean()


def _line(label: str, both: pd.DataFrame) -> pd.DataFrame:
    """Print the mean, pooled and within-map r of ``both`` (PAIR, k, score); return it."""
    w = within(both, ["k", "score"])
    print(f"{label:<28} {len(both):>6} {both['k'].mean():>7.3f} {r(both['k'], both['score']):>9.3f} "
          f"{r(w['k'], w['score']):>9.3f}")
    return both


def main(argv: list[str] | None = None) -> int:
    from psp.workspace import Workspace

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", type=Path, required=True)
    args = ap.parse_args(argv)
    ws = Workspace.at(args.workspace)
    human = pd.read_csv(ws.human_csv, dtype={"player_id": str, "map_id": str})[PAIR + ["score"]]
    k = pd.read_csv(ws.synthetic_csv("K"), dtype={"player_id": str, "map_id": str, "selection": str,
                                                  "exemplars": str})
    k = k[(k["n_ref"] == 5) & (k["n_traj"] == 32) & (k["exemplars"] == "own")]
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
        got[sel] = _line(sel if len(seeds) == 1 else f"{sel}, mean of {len(seeds)} seeds",
                         part.rename(columns={"score": "k"}).merge(human, on=PAIR))
    if "skill" in got:
        both = got["skill"].merge(ranks(ws, k[k["selection"] == "skill"]).rename("q").reset_index(), on=PAIR)
        w = within(both, ["k", "score", "q"])
        print(f"{'skill rank alone (control)':<28} {len(both):>6} {both['q'].mean():>7.3f} "
              f"{r(both['q'], both['score']):>9.3f} {r(w['q'], w['score']):>9.3f}")
        print(f"partial within-map r(skill K, human | rank) = {partial_r(w['score'], w['k'], w['q']):.3f}; "
              f"within-map r(skill K, rank) = {r(w['k'], w['q']):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
