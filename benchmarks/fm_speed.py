"""Fit time of one FM configuration/seed on ≈25 k rows (paper scale: R + N̂ + R̂), CPU.

The rows mimic the paper's KP configuration: ~8.3 k human rows (R) plus a K and a P synthetic row for each
holdout pair (N̂ + R̂, ~16.7 k), flagged by source. Target: under 5 s on 2 CPU cores. Timings are wall-clock
on a shared machine; the load average is printed with them.

Both FMs: the SGD FM (paper and tuned presets, lazy and dense decay) and the Bayesian FM (Gibbs sampling,
``psp fit`` default: embed 16, 100 sweeps; the sampler is NumPy on one core whatever ``--device``).

Usage: .venv/bin/python benchmarks/fm_speed.py [--repeats 3] [--device cpu] [--only bayes|sgd]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from psp.experiment import (
    BAYES_FM,  # noqa: E402
    PRESETS,  # noqa: E402
)
from psp.fm import FMRegressor  # noqa: E402
from psp.fm_bayes import BayesianFMRegressor  # noqa: E402
from psp.tables import planted_tables  # noqa: E402


def rows_25k(seed: int = 0) -> pd.DataFrame:
    human, synthetic = planted_tables(n_players=420, n_maps=400, density=0.05, seed=seed)
    return pd.concat([human.frame, synthetic.frame], ignore_index=True).drop(columns="truth")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--only", choices=("sgd", "bayes"), default=None)
    args = ap.parse_args(argv)
    rows = rows_25k()
    print(
        f"rows: {len(rows)} ({(rows.source == 'human').sum()} human, {(rows.source != 'human').sum()} synthetic), "
        f"{rows.player_id.nunique()} players, {rows.map_id.nunique()} maps; device {args.device}; "
        f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f} (shared machine)"
    )
    for preset in ("paper", "tuned") if args.only != "bayes" else ():
        for lazy in (True, False):
            times, epochs = [], []
            for r in range(args.repeats):
                t0 = time.perf_counter()
                fm = FMRegressor(**PRESETS[preset], lazy=lazy, seed=r, device=args.device).fit(rows)
                times.append(time.perf_counter() - t0)
                epochs.append(fm.n_epochs_)
            print(
                f"preset {preset:<6} {'lazy ' if lazy else 'dense'} decay: fit {np.median(times):.2f} s median "
                f"(min {min(times):.2f}, max {max(times):.2f}) over {args.repeats} seeds; epochs {epochs}; "
                f"{np.median(times) / np.mean(epochs) * 1000:.0f} ms/epoch; val MSE {fm.val_mse_:.5f}"
            )
    if args.only != "sgd":
        times = []
        for r in range(args.repeats):
            t0 = time.perf_counter()
            fm = BayesianFMRegressor(**BAYES_FM, seed=r).fit(rows)
            times.append(time.perf_counter() - t0)
        print(
            f"bayes  (embed {BAYES_FM['embed_dim']}, {BAYES_FM['n_iter']} sweeps, {fm.n_samples_} samples kept): "
            f"fit {np.median(times):.2f} s median (min {min(times):.2f}, max {max(times):.2f}) over "
            f"{args.repeats} seeds; {np.median(times) / BAYES_FM['n_iter'] * 1000:.1f} ms/sweep; "
            f"posterior noise var {fm.residual_var_:.5f}"
        )
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
