"""``psp fit``: split the human scores, fit FMs (with and without synthetic rows) and baselines, evaluate.

Thin: parses the flags into a :class:`psp.fitting.FitRequest`, makes the one library call
:func:`psp.fitting.fit` (which validates everything before writing anything, outputs atomically) and prints
its summary.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from generator.rollout.selection import PREDICTION_SELECTIONS
from psp.experiment import BAYES_FM, PRESETS, SWEEP
from psp.fitting import (
    LEADERBOARD_ROWS,
    LEADERBOARD_SWEEPS,
    RECOMMENDER_SEEDS,
    SEEDS,
    SPLITS,
    FitRequest,
    FitResult,
    fit,
    print_notes,
)
from psp.fm_kinds import FM_KINDS
from psp.tables import DEFAULT_N_REF

EPILOG = (
    """examples:
  psp fit --workspace WS --synthetic K                paper protocol; configs none, K; 5 seeds
  psp fit --workspace WS --synthetic K,oracle         also the oracle diagnostic (fm:oracle, player_sim:oracle)
  psp fit --workspace WS --synthetic K --n-ref 1      K rows generated with 1 style exemplar instead of 5
  psp fit --workspace WS --synthetic K,KP             configs none, K, KP
  psp fit --workspace WS --synthetic K,P,KP,KP-own    also psp's earlier KP (own-pair K + the experts' P rows)
  psp fit --workspace WS --synthetic K,P,KP           all three; P's rows as P.csv's plan says (see below)
  psp fit --workspace WS --synthetic K,K-agents       also agents-only: N from the population agents' rows
                                                      (psp generate --agents-per-map A), no own-player row
  psp fit --workspace WS --synthetic oracle,oracle-agents   the same two with the oracle diagnostic
  psp fit --workspace WS --sweep --seeds 5            embedding sweep 1 2 4 8 16 32 64
  psp fit --scores my_scores.csv --split pairs --out fit-out
                                                      your own table: random 10 % of pairs held out
  psp fit --workspace LB --split maps                 held-out maps: 20 % of the maps, every play on them a
                                                      test pair; mean, player_bias, map_features and the FMs
                                                      fm:map_features, fm:K-agents, fm:K-agents+map_features
  psp fit --workspace LB --split maps --synthetic K-agents,oracle-agents,oracle-agents+map_features
                                                      also the panel moved by the donor world's own motion
                                                      model (psp generate --synthetic oracle --generator WORLD)
  psp fit --workspace WS --model sgd --preset tuned   the mini-batch SGD FM instead of the Bayesian one
  psp fit --workspace WS --seeds 5 --workers 2        the FM runs in 2 local processes (same files as 1)
  psp fit --workspace WS --sweep --backend ray --address HEAD:6379
                                                      the runs as Ray tasks on a cluster (psp[ray]; every node
                                                      sees WS at the same path)
models (--model):
  bayes  (default) Bayesian FM by Gibbs sampling (psp.fm_bayes): per-group priors learnt from the data,
         posterior-mean predictions; at most --iters sweeps (default 100; a pilot chain chooses how many).
         Chosen as default by measurement: on the planted peers table (benchmarks/fm_peers.py) it has lower
         MSE than the tuned SGD FM and than myFM at equal or lower fit time, and on the planted paper protocol
         lower than the SGD FM; on a tiny 1.3 k-row sample table the SGD FM was better (benchmarks/RESULTS.md).
         Runs on the CPU (NumPy).
  sgd    mini-batch FM with lazy AdamW and early stopping (psp.fm); --preset paper|tuned, --epochs.
synthetic tables (WS/synthetic/SOURCE.csv):
  K.csv, P.csv  player_id,map_id,score,source[,n_ref,n_traj,selection,exemplars,seed]. Where a table has
                several generator variants, the prediction rows are exemplars=own, selection=best, the largest
                n_traj present and n_ref = --n-ref (default 5); the other variants are diagnostics and are left
                out, never averaged in. Repeats of the chosen variant (seeds) are averaged.
  P.csv         holds the rows of its latest plan (WS/synthetic/P.json: mode, origin). Configurations P and KP
                use them by plan (KP as the paper builds it: K's own-pair rows + the experts' P rows + the
                same experts' K rows, the rollouts P tracked; KP-own leaves those K rows out):
                  --physics paper --from K   (the paper's P rows) the expert reference players' tracked K
                                             rollouts (exemplars=expert) on every map of N ∪ R; never a row of
                                             a test pair's own player on its test map (the rule of the
                                             agents-only configurations)
                  --physics pairs            each grid pair's own P row, joined like K's rows
                  --physics paper --from human   not used: fresh world plays carry the world's true traits
                                             of the players (the oracle's information; a physics diagnostic)
  oracle.csv    the world's own motion model replaying the true player: a diagnostic upper bound, fitted only
                when named in --synthetic, never combined with other sources, never in the recommender.
outputs (DIR = --out, default WS/fit):
  DIR/metrics.json      {"configs": {name: {"mse", "mse_se", "r", "n", "fit_seconds", ...}}, "sweep": ...,
                         "meta": {..., "synthetic": {source: {"rows", "n_ref", "n_traj"}}}}
  DIR/predictions.csv   player_id,map_id,y_true,y_pred,model,seed,embed for every test pair and model
  DIR/runs/, models/    saved FM runs (re-running skips finished ones) and baselines
  DIR/recommender/      FM ensemble on all rows, used by `psp recommend`
held-out maps (--split maps): the maps' features come from the workspace's map files (psp.mapfeatures, cached
  in WS); fm:K-agents needs K.csv's agent rows (psp generate --agents-per-map A), fm:oracle-agents oracle.csv's
  (psp generate --synthetic oracle --generator WORLD --agents-per-map A; only when named). metrics.json also holds
  "within_map" (per model: MSE ± SE, r, within-map r) and "by_difficulty" (the same per difficulty level).
"""
    + f"""leaderboard scale: from {LEADERBOARD_ROWS:,} human training rows on, --seeds defaults to 1 (not {SEEDS}) and
  --recommender-seeds to 0 (not {RECOMMENDER_SEEDS}): no recommender unless asked for; and the Bayesian FM runs one
  chain of --iters sweeps (default {LEADERBOARD_SWEEPS}) with no pilot chain choosing how many (psp.fitting).
"""
)


EXECUTOR_GROUP = "executor (the FM runs of the experiment; the recommender fits in this process)"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        help="fit FMs + baselines on score tables and evaluate them",
        description="Split the human scores (paper protocol or random pairs), fit "
        "factorization machines with and without synthetic rows and the "
        "baselines, and evaluate them on the same held-out pairs. Inputs are "
        "validated before anything is written.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _input_flags(p.add_argument_group("inputs"))
    _split_flags(p.add_argument_group("split"))
    _model_flags(p.add_argument_group("model"))
    _executor_flags(
        p.add_argument_group("executor (the FM runs of the experiment; the recommender fits in this process)")
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (default WS/fit)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _input_flags(src) -> None:
    src.add_argument("--workspace", type=Path, help="workspace with scores/human.csv and synthetic/{K,P,oracle}.csv")
    src.add_argument("--scores", type=Path, help="your own score table (CSV/Parquet: player_id,map_id,score[,source])")
    src.add_argument(
        "--synthetic",
        default=None,
        help="synthetic configurations to fit besides 'none', comma-separated from K,P,KP,KP-own,"
        "oracle,K-agents,oracle-agents (default: each of K,P,KP whose sources exist; the oracle "
        "diagnostic only when named); --split maps: from map_features,K-agents,"
        "K-agents+map_features,oracle-agents,oracle-agents+map_features (default: those of the first three the "
        "workspace has inputs for)",
    )
    src.add_argument(
        "--n-ref",
        type=int,
        default=DEFAULT_N_REF,
        help=f"which K/P rows to use: those generated with this many style exemplars (default "
        f"{DEFAULT_N_REF}; tables without an n_ref column are used as they are)",
    )
    src.add_argument(
        "--selection",
        choices=PREDICTION_SELECTIONS,
        default=None,
        help="which K rows to use: skill-matched (the candidate at the player's skill quantile) or "
        "best-of-n (the paper's rule); default skill where K.csv has such rows, else best",
    )
    src.add_argument(
        "--map-features",
        default=None,
        help="comma-separated numeric columns of WS/world/maps.csv to add as FM features",
    )
    src.add_argument(
        "--effort-features",
        action="store_true",
        help="also the maps' mean physics effort and energy from WS/synthetic/P.csv as FM features",
    )


def _split_flags(sp) -> None:
    sp.add_argument(
        "--split",
        choices=SPLITS,
        default=None,
        help="protocol (default: paper for --workspace, pairs for --scores; maps: held-out maps)",
    )
    sp.add_argument("--seed", type=int, default=0, help="split seed (default 0)")
    sp.add_argument(
        "--test-fraction",
        type=float,
        default=None,
        help="pairs: held-out share of the pairs (default 0.1); maps: of the maps (default 0.2)",
    )
    sp.add_argument("--n-size", type=int, default=1000, help="paper: cap on |N| (default 1000)")
    sp.add_argument("--holdout-maps", type=float, default=0.1, help="paper: held-out map fraction (0.1)")
    sp.add_argument("--holdout-players", type=float, default=0.1, help="paper: held-out player fraction (0.1)")
    sp.add_argument("--drop-top", type=float, default=0.01, help="paper: most-played map fraction dropped (0.01)")
    sp.add_argument(
        "--max-n-share",
        type=float,
        default=0.7,
        help="paper: N takes at most this share of the matched maps so R is not empty (1 = paper)",
    )


def _model_flags(fm) -> None:
    fm.add_argument(
        "--model",
        choices=tuple(sorted(FM_KINDS)),
        default="bayes",
        help="FM kind: 'bayes' (default: Gibbs-sampled Bayesian FM) or 'sgd' (see below)",
    )
    fm.add_argument(
        "--iters",
        type=int,
        default=None,
        help=f"bayes: most Gibbs sweeps, the first fifth burn-in; when 10 %% of the human rows make "
        f">= 200, a pilot chain on the other 90 %% chooses how many (default {BAYES_FM['n_iter']}; at leaderboard "
        f"scale {LEADERBOARD_SWEEPS} sweeps and no pilot, see below)",
    )
    fm.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="tuned",
        help="sgd: FM hyper-parameters, 'paper' (dropout 0.5, lr 3e-4) or 'tuned' (default; see benchmarks/RESULTS.md)",
    )
    fm.add_argument("--embed", type=int, default=16, help="embedding size (default 16)")
    fm.add_argument("--sweep", action="store_true", help=f"also fit embedding sizes {' '.join(map(str, SWEEP))}")
    fm.add_argument(
        "--seeds",
        type=int,
        default=None,
        help=f"seeds per configuration (default {SEEDS}; 1 at leaderboard scale, see below)",
    )
    fm.add_argument("--epochs", type=int, default=None, help="sgd: maximum epochs (default 200)")
    fm.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    fm.add_argument(
        "--recommender-seeds",
        type=int,
        default=None,
        help=f"models in the recommender ensemble (0 skips it; default {RECOMMENDER_SEEDS}; 0 at leaderboard scale)",
    )


def _executor_flags(ex) -> None:
    ex.add_argument(
        "--workers",
        type=int,
        default=1,
        help="FM runs at once, one process each with one torch thread (default 1: this process); "
        "with --backend ray and no --address, the CPUs of the local Ray instance. A Bayesian "
        "FM on >= 50 000 rows also runs its pilot chain in a second thread (same samples)",
    )
    ex.add_argument(
        "--backend",
        default="local",
        choices=("local", "ray"),
        help="where the runs go: local processes (default) or Ray tasks (pip install 'psp[ray]')",
    )
    ex.add_argument(
        "--address", default=None, help="with --backend ray: a running Ray cluster (host:port, ray://host:port or auto)"
    )


def run(args) -> int:
    """The command: one request, one library call, its notes and summary printed."""
    result = fit(FitRequest.from_namespace(args))
    print_notes(result)
    _print_summary(result)
    if result.p_info is not None:
        print(f"P rows: {_p_words(result.p_info)}")
    return 0


def _p_words(info: dict) -> str:
    """What P's fitted rows are, in words."""
    if info.get("plan") == "paper":
        return (
            f"the paper's plan: {info['rows']} rows of {len(info['players'])} expert reference players "
            f"({', '.join(info['players'])}) on the maps of N ∪ R, tracked from their K rollouts"
        )
    return f"{info['rows']} rows of the grid pairs' own players"


def _print_summary(result: FitResult) -> None:
    metrics, within = result.metrics, result.metrics.get("within_map", {})
    print(f"split {result.split}: {result.n_train} training pairs, {result.n_test} test pairs")
    fmt = lambda v, f: "nan" if v is None or v != v else format(v, f)  # noqa: E731
    extra = f" {'within r':>8}" if within else ""
    print(f"{'model':<14} {'mse':>9} {'± se':>9} {'r':>7}{extra} {'n':>6} {'fit s':>7}")
    for name, m in metrics["configs"].items():
        w = f" {fmt(within.get(name, {}).get('within_map_r'), '.3f'):>8}" if within else ""
        print(
            f"{name:<14} {fmt(m['mse'], '.5f'):>9} {fmt(m['mse_se'], '.5f'):>9} {fmt(m['r'], '.3f'):>7}{w} "
            f"{m['n']:>6} {fmt(m['fit_seconds'], '.2f'):>7}"
        )
    for level, models in metrics.get("by_difficulty", {}).items():
        print(
            f"  {level}: "
            + ", ".join(f"{n} {fmt(m['mse'], '.4f')} (r {fmt(m['within_map_r'], '.2f')})" for n, m in models.items())
        )
    out = result.out
    print(f"wrote {out / 'metrics.json'}, {out / 'predictions.csv'}", file=sys.stderr)
