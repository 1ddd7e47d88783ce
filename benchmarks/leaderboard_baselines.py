"""Baselines on held-out maps (issue 24): which regressor the map-features baseline uses, by measurement.

On a workspace's human table (a world, or a leaderboard made by ``psp ingest --scores``), whole maps are held
out (``psp.splits.maps_split``, stratified by difficulty) for several seeds, and each baseline is fitted on the
rest and scored on every play of the held-out maps: the mean, player bias only, and player bias + map features
with a ridge or a histogram gradient-boosting regressor (``psp.baselines.MapFeaturesBaseline``). Prints MSE ± SE,
pooled r and within-map r (``reports.metrics``) per model, averaged over seeds, and the per-seed MSEs.

    .venv/bin/python benchmarks/leaderboard_baselines.py --workspace WS [--seeds 0,1,2] [--test-fraction 0.2]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from psp.baselines import MapFeaturesBaseline, MeanBaseline, PlayerBiasBaseline  # noqa: E402
from psp.mapfeatures import workspace_map_features  # noqa: E402
from psp.splits import maps_split  # noqa: E402
from psp.tables import load_scores  # noqa: E402
from psp.workspace import Workspace  # noqa: E402
from reports.metrics import mse_se, pearson_r, within_pearson_r  # noqa: E402


def models(features: pd.DataFrame, seed: int) -> dict:
    return {
        "mean": MeanBaseline(),
        "player_bias": PlayerBiasBaseline(),
        "map_features[ridge]": MapFeaturesBaseline(features=features, regressor="ridge", seed=seed),
        "map_features[hgb]": MapFeaturesBaseline(features=features, regressor="hgb", seed=seed),
    }


def run(ws: Workspace, seeds: list[int], test_fraction: float) -> pd.DataFrame:
    table = load_scores(ws.human_csv)
    features = workspace_map_features(ws)
    strata = pd.read_csv(ws.maps_csv, dtype={"map_id": str}).set_index("map_id")["difficulty"]
    rows = []
    for seed in seeds:
        split = maps_split(table, test_fraction=test_fraction, seed=seed, strata=strata)
        for name, est in models(features, seed).items():
            t0 = time.perf_counter()
            pred = est.fit(split.train).predict(split.test)
            y = split.test["score"].to_numpy()
            m = mse_se(y, pred)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                w = within_pearson_r(y, pred, split.test["map_id"].to_numpy())
            rows.append(
                {
                    "seed": seed,
                    "model": name,
                    "mse": m.value,
                    "se": m.se,
                    "r": pearson_r(y, pred),
                    "within_r": w.value,
                    "n_test": len(y),
                    "n_test_maps": len(split.holdout_maps),
                    "seconds": time.perf_counter() - t0,
                }
            )
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", required=True, type=Path)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--test-fraction", type=float, default=0.2)
    args = ap.parse_args()
    ws = Workspace.at(args.workspace)
    res = run(ws, [int(s) for s in args.seeds.split(",")], args.test_fraction)
    summary = res.groupby("model", sort=False).agg(
        mse=("mse", "mean"),
        se=("se", "mean"),
        r=("r", "mean"),
        within_r=("within_r", "mean"),
        n_test=("n_test", "mean"),
        seconds=("seconds", "mean"),
    )
    man = ws.read_manifest()
    print(
        f"workspace {ws.root} (kind {man.get('kind')}, {man.get('counts', {}).get('plays')} plays); "
        f"held-out maps, test fraction {args.test_fraction}, seeds {args.seeds}"
    )
    print(summary.to_string(float_format=lambda v: f"{v:.5f}"))
    print("\nper seed MSE:")
    print(
        res.pivot(index="seed", columns="model", values="mse")[list(summary.index)].to_string(
            float_format=lambda v: f"{v:.5f}"
        )
    )


if __name__ == "__main__":
    main()
