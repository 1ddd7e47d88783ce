"""Our FMs vs Mean, Biases, Surprise SVD and myFM on tables of several shapes: MSE, r and fit time side by side.

Ours: the SGD FM (``psp.fm.FMRegressor``, tuned preset; ``--models "fm (paper"`` adds the paper preset) and the
Bayesian FM by Gibbs sampling (``psp.fm_bayes.BayesianFMRegressor``, the ``psp fit`` default, ``BAYES_FM``).
"bayes fm (before 2026-12-16)" (libFM's unit-scale precision hyper-priors, embeddings started at sd 0.1) and
"bayes fm (before 2026-12-19)" (a fixed 100 sweeps, linear weights started at zero) are earlier defaults, and
"bayes fm (fixed 100 sweeps)" is today's start without the pilot chain that chooses the number of sweeps; they
are kept so that every run measures what each change did.

Tables (each on ``--seeds`` pairs splits, 10 % test pairs):
  planted public-style         600 players × 400 maps, density 0.15, rank 4, noise 0.05 (psp.tables.planted_tables)
  leaderboard (near ceiling)   top 10 of 200 maps, ~320 players, half with ≤ 2 plays, sd 0.034 (leaderboard_table)
  leaderboard (interactions)   the same shape with strong player × map structure (interaction 0.5)
  with --workspace WS          the world's human table, and its top 10 per map (psp.tables.top_per_map)
  with --csv T ...             any score tables
For every split, myFM rank 16 is re-run with ``n_iter`` set from its measured time per iteration so that its
fit time equals our default's: the equal-time comparison.

Usage:
    .venv/bin/python benchmarks/fm_peers.py                         # planted tables, 3 splits each
    .venv/bin/python benchmarks/fm_peers.py --workspace WS --seeds 5
    .venv/bin/python benchmarks/fm_peers.py --models "bayes,myFM" --tables leaderboard

Surprise and myFM are optional (``.venv/bin/pip install myfm scikit-surprise``); missing ones are reported
and skipped. Timings are wall-clock on the current machine; under shared load they vary between runs.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import psp.fm_bayes as fm_bayes  # noqa: E402
from psp.baselines import BiasesBaseline, MeanBaseline  # noqa: E402
from psp.experiment import BAYES_FM, PRESETS  # noqa: E402
from psp.fm import FMRegressor  # noqa: E402
from psp.fm_bayes import BayesianFMRegressor  # noqa: E402
from psp.splits import pairs_split  # noqa: E402
from psp.tables import leaderboard_table, load_scores, planted_tables, top_per_map  # noqa: E402
from psp.workspace import Workspace  # noqa: E402

DEFAULT = "bayes fm (default)"
MATCH_RANK = 16


def surprise_svd(train, test, seed, scale=1.0):
    """Surprise's SVD with default hyper-parameters; ``scale`` multiplies scores first (its defaults assume
    1-5 star ratings, so scale=5 is the fairer use on [0, 1] scores) and divides predictions after."""
    from surprise import SVD, Dataset, Reader

    df = train[["player_id", "map_id", "score"]].assign(score=train.score * scale)
    data = Dataset.load_from_df(df, Reader(rating_scale=(0, scale)))
    algo = SVD(random_state=seed)
    algo.fit(data.build_full_trainset())
    return np.array([algo.predict(u, i).est for u, i in zip(test.player_id, test.map_id)]) / scale


def _import_myfm():
    """myFM 0.4 imports ``pkg_resources`` (gone from setuptools >= 81); give it a tiny stand-in if needed."""
    try:
        import pkg_resources  # noqa: F401
    except ImportError:
        import importlib.metadata as md
        import types

        shim = types.ModuleType("pkg_resources")
        shim.DistributionNotFound = md.PackageNotFoundError
        shim.get_distribution = lambda name: types.SimpleNamespace(version=md.version(name))
        sys.modules["pkg_resources"] = shim
    import myfm

    return myfm


def myfm_predict(train, test, seed, rank=16, n_iter=200):
    myfm = _import_myfm()
    from sklearn.preprocessing import OneHotEncoder

    enc = OneHotEncoder(handle_unknown="ignore")
    Xtr = enc.fit_transform(train[["player_id", "map_id"]])
    model = myfm.MyFMRegressor(rank=rank, random_seed=seed)
    with contextlib.redirect_stderr(io.StringIO()):  # myFM prints a progress bar per iteration
        model.fit(Xtr, train["score"].to_numpy(), n_iter=n_iter, n_kept_samples=n_iter - n_iter // 5)
    return np.clip(model.predict(enc.transform(test[["player_id", "map_id"]])), 0, 1)


def ours(params):
    def run(train, test, seed):
        return FMRegressor(**params, seed=seed, unknown="ignore").fit(train.assign(source="human")).predict(test)

    return run


def ours_bayes(**params):
    """Our Bayesian FM; ``run.sweeps`` collects the number of sweeps each fit ran (the pilot chain chooses it)."""

    def run(train, test, seed):
        fm = BayesianFMRegressor(**params, seed=seed, unknown="ignore").fit(train.assign(source="human"))
        run.sweeps.append(fm.n_epochs_)
        return fm.predict(test)

    run.sweeps = []
    return run


def bayes_before(train, test, seed):
    """The default until 2026-12-16: unit precision hyper-prior rates (libFM's βλ = 1) and init sd 0.1."""
    unit, start = fm_bayes._precision_rates, fm_bayes._initial_state
    fm_bayes._precision_rates = lambda y, k: np.full(k + 1, fm_bayes.BL)
    fm_bayes._initial_state = lambda *args: (np.zeros(args[-1]), 0.1)
    try:
        return ours_bayes(**dict(BAYES_FM, init_std=0.1, tune_fraction=None))(train, test, seed)
    finally:
        fm_bayes._precision_rates, fm_bayes._initial_state = unit, start


def bayes_fixed(train, test, seed):
    """Today's default without the pilot chain: always ``n_iter`` sweeps, linear weights started at the biases."""
    return ours_bayes(**dict(BAYES_FM, tune_fraction=None))(train, test, seed)


def bayes_before_tuning(train, test, seed):
    """The default until 2026-12-19: a fixed ``n_iter`` sweeps and the linear weights started at zero."""
    start = fm_bayes._initial_state

    def zero_biases(*args):
        biases, std = start(*args)
        return np.zeros_like(biases), std

    fm_bayes._initial_state = zero_biases
    try:
        return bayes_fixed(train, test, seed)
    finally:
        fm_bayes._initial_state = start


def baseline(cls):
    def run(train, test, seed):
        model = cls(unknown="ignore") if cls is BiasesBaseline else cls()
        return model.fit(train).predict(test)

    return run


MODELS = {
    "mean": baseline(MeanBaseline),
    "biases": baseline(BiasesBaseline),
    "fm (tuned preset)": ours(PRESETS["tuned"]),
    "fm (paper preset)": ours(PRESETS["paper"]),
    DEFAULT: ours_bayes(**BAYES_FM),
    "bayes fm (before 2026-12-16)": bayes_before,
    "bayes fm (before 2026-12-19)": bayes_before_tuning,
    "bayes fm (fixed 100 sweeps)": bayes_fixed,
    "bayes fm (k8, 100 it)": ours_bayes(**dict(BAYES_FM, embed_dim=8)),
    "surprise SVD (x5 scale)": lambda tr, te, seed: surprise_svd(tr, te, seed, scale=5.0),
    "myFM (rank 16, 200 it)": myfm_predict,
    "myFM (rank 10, 200 it)": lambda tr, te, seed: myfm_predict(tr, te, seed, rank=10),
    "myFM (rank 8, 100 it)": lambda tr, te, seed: myfm_predict(tr, te, seed, rank=8, n_iter=100),
}
SKIPPED_BY_DEFAULT = ("fm (paper preset)",)  # slow on the world's table; --models "fm (paper" adds it
MATCHED = f"myFM r{MATCH_RANK} equal time"


def _score(pred, y):
    ok = ~np.isnan(pred)
    mse = float(np.mean((pred[ok] - y[ok]) ** 2))
    r = float(np.corrcoef(pred[ok], y[ok])[0, 1]) if pred[ok].std() > 0 else float("nan")
    return mse, r


def _timed(fn, train, test, seed):
    t0 = time.perf_counter()
    pred = fn(train, test, seed)
    return pred, time.perf_counter() - t0


def _matched_myfm(train, test, seed, budget_s: float) -> tuple[np.ndarray, float, int]:
    """myFM rank 16 with n_iter set so that its time equals ``budget_s`` (from a 20-iteration probe)."""
    _, probe_s = _timed(lambda tr, te, s: myfm_predict(tr, te, s, rank=MATCH_RANK, n_iter=20), train, test, seed)
    n_it = max(5, int(round(budget_s / (probe_s / 20))))
    pred, secs = _timed(lambda tr, te, s: myfm_predict(tr, te, s, rank=MATCH_RANK, n_iter=n_it), train, test, seed)
    return pred, secs, n_it


def _describe(name: str, table: pd.DataFrame) -> None:
    plays = table.player_id.value_counts()
    print(
        f"\n## {name}: {len(table)} rows, {table.player_id.nunique()} players "
        f"({(plays <= 2).mean():.0%} with <= 2 plays), {table.map_id.nunique()} maps, "
        f"scores {table.score.min():.3f}-{table.score.max():.3f}, sd {table.score.std():.3f}"
    )


def bench(name: str, table: pd.DataFrame, seeds: list[int], models: dict) -> list[dict]:
    """Every model on each seed's pairs split; prints per-model mean MSE, worst/best seed, r and time."""
    _describe(name, table)
    out = []
    for seed in seeds:
        split = pairs_split(table, test_fraction=0.1, seed=seed)
        train, test = split.train, split.test
        y = test.score.to_numpy()
        if "truth" in table.columns:
            t = test.merge(table[["player_id", "map_id", "truth"]], on=["player_id", "map_id"])
            out.append(
                dict(
                    data=name,
                    model="noise floor",
                    seed=seed,
                    mse=float(((t.score - t.truth) ** 2).mean()),
                    r=float("nan"),
                    fit_seconds=0.0,
                )
            )
        for mname, fn in models.items():
            try:
                pred, secs = _timed(fn, train, test, seed)
            except ImportError as exc:
                print(f"{mname}: skipped ({exc.name} not installed)")
                continue
            out.append(
                dict(
                    data=name,
                    model=mname,
                    seed=seed,
                    **dict(zip(("mse", "r"), _score(pred, y))),
                    fit_seconds=secs,
                    **({"n_iter": fn.sweeps[-1]} if getattr(fn, "sweeps", None) else {}),
                )
            )
        mine = [o for o in out if o["model"] == DEFAULT and o["seed"] == seed]
        if mine:
            try:
                pred, secs, n_it = _matched_myfm(train, test, seed, mine[0]["fit_seconds"])
                out.append(
                    dict(
                        data=name,
                        model=MATCHED,
                        seed=seed,
                        **dict(zip(("mse", "r"), _score(pred, y))),
                        fit_seconds=secs,
                        n_iter=n_it,
                    )
                )
            except ImportError:
                pass
    _print(out)
    return out


def _print(rows: list[dict]) -> None:
    df = pd.DataFrame(rows)
    print(f"{'model':<30} {'MSE mean':>10} {'worst/best':>10} {'r':>7} {'fit s':>7}   per-seed MSE")
    for mname, g in df.groupby("model", sort=False):
        extra = f"  ({', '.join(str(int(n)) for n in g.n_iter)} it)" if "n_iter" in g and g.n_iter.notna().all() else ""
        ratio = g.mse.max() / g.mse.min() if g.mse.min() > 0 else float("nan")
        print(
            f"{mname:<30} {g.mse.mean():>10.3e} {ratio:>10.2f} {g.r.mean():>7.3f} {g.fit_seconds.mean():>7.2f}   "
            + " ".join(f"{m:.2e}" for m in g.mse)
            + extra
        )
    if DEFAULT in set(df.model) and MATCHED in set(df.model):
        a = df[df.model == DEFAULT].mse.to_numpy()
        b = df[df.model == MATCHED].mse.to_numpy()
        print(
            f"default vs equal-time myFM: {a.mean():.3e} vs {b.mean():.3e} "
            f"({'at or below' if a.mean() <= b.mean() else 'ABOVE'}; lower on {int((a <= b).sum())}/{len(a)} splits)"
        )


def tables(args) -> list[tuple[str, pd.DataFrame]]:
    out = [
        (
            "planted public-style",
            planted_tables(n_players=600, n_maps=400, density=0.15, noise=0.05, seed=args.table_seed)[0].frame,
        ),
        ("leaderboard (near ceiling)", leaderboard_table(seed=args.table_seed).frame),
        ("leaderboard (interactions)", leaderboard_table(interaction=0.5, base=0.68, seed=args.table_seed).frame),
    ]
    if args.workspace:
        world = load_scores(Workspace.at(args.workspace).human_csv).human
        out += [("world human table", world.frame), ("world top 10 per map", top_per_map(world, 10).frame)]
    out += [(path.name, load_scores(path, default_source="human").human.frame) for path in args.csv]
    if args.tables:
        out = [(n, t) for n, t in out if any(n.startswith(p) for p in args.tables.split(","))]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", type=Path, help="also benchmark WS/scores/human.csv and its top 10 per map")
    ap.add_argument("--csv", type=Path, nargs="*", default=[], help="more score tables")
    ap.add_argument("--seeds", type=int, default=3, help="pairs splits per table (default 3)")
    ap.add_argument("--table-seed", type=int, default=0, help="seed of the planted tables")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--models", default=None, help="comma-separated subset of model names (prefix match)")
    ap.add_argument("--tables", default=None, help="comma-separated subset of table names (prefix match)")
    ap.add_argument("--out", type=Path, help="write every row (table, model, seed, MSE, r, time) to this CSV")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    models = (
        {k: v for k, v in MODELS.items() if k not in SKIPPED_BY_DEFAULT}
        if not args.models
        else {k: v for k, v in MODELS.items() if any(k.startswith(p) for p in args.models.split(","))}
    )
    print(
        f"machine: {os.cpu_count()} CPU cores; torch threads {args.threads} (our FMs fit on one thread); "
        f"load average {os.getloadavg()[0]:.2f}; timings under shared load"
    )
    rows = []
    for name, frame in tables(args):
        rows += bench(name, frame, list(range(args.seeds)), models)
    if args.out:
        pd.DataFrame(rows).to_csv(args.out, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
