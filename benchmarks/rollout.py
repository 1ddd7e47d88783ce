"""Rollout speed and the time to generate a workspace's synthetic grid.

Needs a workspace with a trained player model (``psp train-generator``) and its paper split. Prints:
1. stepping jobs together vs one at a time on the same ``--jobs`` N pairs (n_ref 5, ``--n-traj``): rollouts/s,
   chunk-steps × candidates per second, and the share of time in the model vs TorchSaber;
2. the wall time of the whole N ∪ R grid (n_ref 5, ``--n-traj``) in shards of ``--shard-size``, written to a
   scratch folder (the workspace is not touched), with the pooled and within-map Pearson r of its K scores
   against the human scores of the same pairs;
3. with ``--personal``: where the personal signal goes. On R (several held-out players per map) K rows for
   n_traj 1 and 32 × n_ref 0 and 5: mean score, within-map r with the human scores, and the player-level r
   (each player's mean K against their mean human score over the same maps, map means removed first).

    .venv/bin/python benchmarks/rollout.py --workspace WS [--jobs 48] [--n-traj 32] [--threads 2] [--device cpu]
                                           [--skip-grid] [--personal]

Old against new code (speed and whether the rows are the same): ``benchmarks/rollout_compare.py``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from generator.rollout.grid import Variant, plan, run_plan  # noqa: E402
from generator.rollout.rollout import rollout_many  # noqa: E402
from psp.generate import grid_pairs, grid_split, job_maker, load_player_model  # noqa: E402
from psp.workspace import Workspace  # noqa: E402


def _report(label: str, n_jobs: int, seconds: float, t: dict) -> None:
    other = seconds - t.get("model", 0.0) - t.get("torchsaber", 0.0)
    print(
        f"{label:<22} {n_jobs / seconds:6.2f} rollouts/s  {t['candidates'] / seconds:8.0f} chunk-steps×candidates/s"
        f"  model {100 * t['model'] / seconds:4.1f} %  TorchSaber {100 * t['torchsaber'] / seconds:4.1f} %"
        f"  other {100 * other / seconds:4.1f} %  ({seconds:.1f} s)"
    )


def within_map_r(frame: pd.DataFrame, a: str, b: str) -> float:
    g = frame.groupby("map_id")
    keep = g[a].transform("size") >= 2
    f = frame[keep]
    da = f[a] - f.groupby("map_id")[a].transform("mean")
    db = f[b] - f.groupby("map_id")[b].transform("mean")
    return float(np.corrcoef(da, db)[0, 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--jobs", type=int, default=48)
    ap.add_argument("--n-traj", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--shard-size", type=int, default=48)
    ap.add_argument("--skip-grid", action="store_true")
    ap.add_argument("--personal", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    ws = Workspace.at(args.workspace)
    split = grid_split(ws)
    model, _, cache, reader = load_player_model(ws, split, device=args.device)
    maker = job_maker(cache, model, reader)
    variant = Variant(5, args.n_traj)
    cfg = variant.config()
    print(f"{args.device}, {args.threads} threads, model preset {model.cfg.preset}, n_traj {args.n_traj}")

    jobs = plan(split.test.iloc[: args.jobs], [variant], seed=0)
    made = [maker.job(r)[0] for r in jobs.itertuples()]
    for j in made[:2]:  # warm-up
        rollout_many(model, [j], cfg, device=args.device)
    t, t0 = {}, time.perf_counter()
    together = rollout_many(model, made, cfg, device=args.device, timings=t)
    _report(f"{len(made)} jobs together", len(made), time.perf_counter() - t0, t)
    t, t0 = {}, time.perf_counter()
    alone = [rollout_many(model, [j], cfg, device=args.device, timings=t)[0] for j in made]
    _report("one job at a time", len(made), time.perf_counter() - t0, t)
    diff = max(abs(a.score - b.score) for a, b in zip(together, alone))
    print(f"largest score difference, together vs alone: {diff:.2e}")

    if not args.skip_grid:
        grid(model, maker, split, variant, args)
    if args.personal:
        personal(model, maker, split, args)


def grid(model, maker, split, variant, args) -> None:
    pairs = grid_pairs(split, ("N", "R"))
    jobs = plan(pairs, [variant], seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        t, t0 = {}, time.perf_counter()
        rows = run_plan(
            model, jobs, maker, tmp, shard_size=args.shard_size, device=args.device, keep_trajectories=True, timings=t
        )
        seconds = time.perf_counter() - t0
    _report(f"grid N ∪ R ({len(jobs)} jobs)", len(jobs), seconds, t)
    print(f"grid wall time {seconds / 60:.2f} min for {len(jobs)} jobs (N {len(split.test)}, R {len(split.train)})")
    human = pd.concat([split.test, split.train])[["player_id", "map_id", "score"]].rename(columns={"score": "human"})
    m = rows.merge(human, on=["player_id", "map_id"])
    print(
        f"K (n_ref 5) vs human on {len(m)} pairs: mean {m['score'].mean():.3f} vs {m['human'].mean():.3f}, "
        f"pooled r {np.corrcoef(m['score'], m['human'])[0, 1]:.3f}, "
        f"within-map r {within_map_r(m, 'score', 'human'):.3f}"
    )


def player_r(frame: pd.DataFrame, a: str, b: str) -> float:
    """r over players of their mean (map-mean-removed) scores: the skill the rows carry, not the maps'."""
    f = frame.copy()
    for c in (a, b):
        f[c] = f[c] - f.groupby("map_id")[c].transform("mean")
    g = f.groupby("player_id")[[a, b]].mean()
    return float(np.corrcoef(g[a], g[b])[0, 1])


def personal(model, maker, split, args) -> None:
    human = split.train[["player_id", "map_id", "score"]].rename(columns={"score": "human"})
    variants = [Variant(r, t) for t in (1, args.n_traj) for r in (0, 5)]
    jobs = plan(split.train, variants, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rows = run_plan(
            model, jobs, maker, tmp, shard_size=args.shard_size, device=args.device, keep_trajectories=False
        )
    print(
        f"personal signal on R ({len(split.train)} pairs, {split.train['map_id'].nunique()} maps, "
        f"{split.train['player_id'].nunique()} players; {time.perf_counter() - t0:.0f} s):"
    )
    print(f"  human mean {human['human'].mean():.3f}")
    for v in variants:
        m = rows[(rows["n_ref"] == v.n_ref) & (rows["n_traj"] == v.n_traj)].merge(human, on=["player_id", "map_id"])
        print(
            f"  n_traj {v.n_traj:>2}, n_ref {v.n_ref}: mean {m['score'].mean():.3f}  pooled r "
            f"{np.corrcoef(m['score'], m['human'])[0, 1]:.3f}  within-map r {within_map_r(m, 'score', 'human'):.3f}"
            f"  player-level r {player_r(m, 'score', 'human'):.3f}"
        )


if __name__ == "__main__":
    main()
