"""Population agents on N: the agents-only configurations (fm:K-agents, fm:oracle-agents) against the FM
without synthetic rows, the player + map biases and the paper's configuration (fm:K, fm:oracle).

Reads the fit folders written by ``psp fit --workspace WS --synthetic K,K-agents,oracle,oracle-agents --out DIR``
(one per panel size A, each from a workspace whose synthetic tables were made with
``psp generate --agents-per-map A``) and prints, per folder, MSE ± SE and r on N for every configuration, and
the Wilcoxon signed-rank test of the per-pair squared errors (seeds averaged) of each agents-only and paper
configuration against fm:none and biases.

    .venv/bin/python benchmarks/agents.py A=8:WS8/fit-a8 A=32:WS32/fit-a32
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the package, not benchmarks/generator.py

import pandas as pd  # noqa: E402

from reports.stats import wilcoxon_paired  # noqa: E402

SHOW = ("mean", "biases", "fm:none", "fm:K", "fm:K-agents", "fm:oracle", "fm:oracle-agents")
TESTED = ("fm:K", "fm:K-agents", "fm:oracle", "fm:oracle-agents")
REFERENCES = ("fm:none", "biases")


def per_pair(pred: pd.DataFrame, model: str) -> pd.DataFrame:
    """A model's prediction per test pair (mean over its seeds)."""
    g = pred[pred["model"] == model].groupby(["player_id", "map_id"], as_index=False)
    return g.agg(y_true=("y_true", "first"), y_pred=("y_pred", "mean"))


def report(label: str, folder: Path) -> None:
    metrics = json.loads((folder / "metrics.json").read_text())["configs"]
    pred = pd.read_csv(folder / "predictions.csv", dtype={"player_id": str, "map_id": str})
    print(f"\n{label} ({folder})")
    print(f"{'model':<18} {'mse':>8} {'± se':>8} {'r':>6}")
    for name in SHOW:
        if name in metrics:
            m = metrics[name]
            r = "nan" if m.get("r") is None else f"{m['r']:.3f}"
            print(f"{name:<18} {m['mse']:>8.4f} {m['mse_se']:>8.4f} {r:>6}")
    for name in TESTED:
        if name not in metrics:
            continue
        a = per_pair(pred, name)
        for ref in REFERENCES:
            both = a.merge(per_pair(pred, ref), on=["player_id", "map_id"], suffixes=("", "_ref"))
            t = wilcoxon_paired(both["y_true"], both["y_pred"], both["y_pred_ref"])
            print(
                f"  {name} vs {ref}: Wilcoxon p = {t.p:.2g} (n {t.n}, rank-biserial {t.effect:+.2f}; "
                f"negative: {name} has the smaller errors)"
            )


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    for arg in argv:
        label, _, folder = arg.partition(":")
        report(label, Path(folder))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
