"""Experiments: synthetic-data configurations × embedding sizes × seeds, plus baselines, on one split.

Paper protocol (``run_paper``): config ``none`` trains the FM on R (human rows) only; ``K``, ``P``, ``KP`` add
the synthetic rows of those sources for the holdout pairs (N̂ + R̂), flagged by source — P's rows of the paper's
plan are instead the expert reference players' rows on the maps of N ∪ R (:func:`training_rows`; KP also takes
the same experts' K rows, KP-own does not); ``oracle`` (a diagnostic upper bound, never combined with other
sources) adds the world-only oracle rows the same way. Held-out-maps protocol (``run_maps``): every play of the
test maps is a test pair; baselines and FMs with map features and the agent panel's rows. Every model is
evaluated on the human scores of N. Pairs protocol (``run_pairs``): one FM (``fm``) on the train rows (plus any
synthetic rows the table has), evaluated on the held-out human pairs — the same pairs for every model.

The FM kind is ``model``: ``sgd`` (:class:`psp.fm.FMRegressor`) or ``bayes`` (:class:`psp.fm_bayes.BayesianFMRegressor`,
Gibbs sampling); both have the same inputs, save/load and ``predict``.

Each FM run (model, embed, seed) is a job on the executor seam (``generator.executor``: this process, forked
local workers or Ray tasks). It is written to ``out/runs/<model>/e<embed>/s<seed>/`` (predictions, run.json,
model.pt) by renaming a finished temp folder, so an interrupted experiment resumes by skipping runs whose
folder exists with the same fingerprint (training data + parameters), whichever backend ran them. The driver
reads the folders and writes the combined ``predictions.csv`` and ``metrics.json`` atomically at the end
(``metrics.json`` last, so a ``metrics.json`` always describes a complete set of predictions). In
``predictions.csv`` the baselines have empty ``seed`` and ``embed``.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from generator.errors import ExecutorError
from generator.executor import Backend, run_jobs
from generator.io import json_safe, remove_leftovers, write_bytes_atomic, write_csv_atomic, write_json_atomic
from psp import __version__
from psp.agents import agent_training_rows
from psp.baselines import BiasesBaseline, MapFeaturesBaseline, MeanBaseline, PlayerBiasBaseline, PlayerSim
from psp.evaluation import held_out_map_metrics, score
from psp.fm import default_device
from psp.fm_kinds import FM_KINDS, fm_class
from psp.sources.registry import fit_configs, tables
from psp.splits import PAIR, Split, check_r
from psp.tables import HUMAN

# The fit configurations (none, K, P, KP, oracle, K-agents, oracle-agents, KP-own, ...) are the registered
# sources' (psp.sources.registry.fit_configs): a configuration's sources, whether it is agents-only (R + a
# panel's rows, no own-player row: psp.agents) and which sources' reference-panel rows it takes (KP as the paper
# builds it: the experts' P rows and the same experts' K rows, the rollouts P tracked; KP-own, a labelled extra
# fitted when named, the experts' P rows only; P: its P rows).
# the FM configurations of the held-out-maps protocol (run_maps): map features, a panel's rows (the learned
# model's K-agents; oracle-agents, the donor world's own motion model, fitted only when named), or both
MAPS_PANELS = ("K-agents", "oracle-agents")
MAPS_CONFIGS = (
    "map_features",
    "K-agents",
    "K-agents+map_features",
    "oracle-agents",
    "oracle-agents+map_features",
)


def maps_panel(config: str) -> str | None:
    """The panel whose rows a held-out-maps configuration takes (None: map features alone)."""
    return next((p for p in MAPS_PANELS if config.startswith(p)), None)


SWEEP = (1, 2, 4, 8, 16, 32, 64)
PRED_COLUMNS = ["player_id", "map_id", "y_true", "y_pred", "model", "seed", "embed"]
PAPER_FM = dict(embed_dim=16, batch_size=512, dropout=0.5, lr=3e-4, weight_decay=0.1)
# Measured on planted tables (benchmarks/RESULTS.md): paper-strength dropout (0.5 on every gathered weight)
# acts as a strong penalty on the interaction terms (held-out MSE ~3-4x the noise floor); this preset keeps
# the paper's optimiser (lazy AdamW, wd 0.1) with a larger step, a per-occurrence L2 instead of dropout, and
# reduce-on-plateau (two x0.3 learning-rate cuts before stopping).
TUNED_FM = dict(
    embed_dim=16,
    batch_size=1024,
    dropout=0.0,
    dropout_linear=0.0,
    lr=5e-3,
    weight_decay=0.1,
    l2=0.005,
    lr_decays=2,
    patience=4,
)
PRESETS = {"paper": PAPER_FM, "tuned": TUNED_FM}
# The Bayesian FM (Gibbs sampling, psp.fm_bayes): no learning rate or regulariser to tune; 100 sweeps (the first
# 20 burn-in) beat the tuned SGD FM and myFM at equal fit time on the planted peers table (benchmarks/RESULTS.md).
BAYES_FM = dict(embed_dim=16, n_iter=100)
# FM kinds (psp.fm_kinds): name -> (estimator class, default hyper-parameters)
MODELS = {kind: (cls, {"sgd": PAPER_FM, "bayes": BAYES_FM}[kind]) for kind, cls in FM_KINDS.items()}


@dataclass(frozen=True)
class Run:
    model: str  # e.g. "fm:KP" or "fm"
    embed: int
    seed: int

    @property
    def folder(self) -> str:
        return f"{self.model.replace(':', '_')}/e{self.embed}/s{self.seed}"


def training_rows(
    split: Split,
    synthetic: pd.DataFrame | None,
    config: str,
    agents: pd.DataFrame | None = None,
    references: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """The training rows of ``config``: R (human, flagged human) + the ``synthetic`` rows of its sources for
    the pairs in N ∪ R (each pair's own player) + the ``references`` rows of its sources — the paper's P plan:
    the expert reference players' rows on the maps of N ∪ R, which enter by the panels' one rule
    (:func:`psp.agents.agent_training_rows`: never a test pair itself) — of the sources its FitConfig's
    ``references`` names (KP: the experts' P and K rows; P, KP-own: P's). An agents-only configuration is R +
    the ``agents`` rows of its source alone, with no own-player row.

    ``synthetic`` rows of other players are not used: P rows of the paper plan come as ``references``
    (psp.physics_generate.load_p_rows), and only when tracked from the panel's K rollouts."""
    r = split.train[PAIR + ["score"]].assign(source=HUMAN)
    cfg = fit_configs()[config]
    sources = cfg.sources
    if cfg.agents:
        return pd.concat([r, agent_training_rows(split, agents, sources)], ignore_index=True)
    parts = [r]
    if sources and synthetic is not None and len(synthetic):
        syn = synthetic[synthetic["source"].isin(sources)]
        syn = syn.merge(split.holdout_pairs.drop_duplicates(), on=PAIR, how="inner")
        parts.append(syn[PAIR + ["score", "source"]])
    refs = cfg.references
    if refs and references is not None and len(references):
        parts.append(agent_training_rows(split, references, refs))
    return pd.concat(parts, ignore_index=True)


def _with_features(rows: pd.DataFrame, features: pd.DataFrame | None) -> pd.DataFrame:
    if features is None or features.shape[1] == 0:
        return rows
    return rows.merge(features, left_on="map_id", right_index=True, how="left")


def _fingerprint(rows: pd.DataFrame, test: pd.DataFrame, params: dict) -> str:
    h = hashlib.sha1(json.dumps(params, sort_keys=True, default=str).encode())
    for frame in (rows, test):
        h.update(pd.util.hash_pandas_object(frame.reset_index(drop=True), index=False).to_numpy().tobytes())
    return h.hexdigest()[:16]


def _predictions(test: pd.DataFrame, y_pred: np.ndarray, model: str, seed, embed) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "player_id": test["player_id"].to_numpy(),
            "map_id": test["map_id"].to_numpy(),
            "y_true": test["score"].to_numpy(float),
            "y_pred": y_pred,
            "model": model,
            "seed": seed,
            "embed": embed,
        }
    )[PRED_COLUMNS]


def _fit_run(
    run: Run,
    rows: pd.DataFrame,
    test: pd.DataFrame,
    fm_params: dict,
    features: tuple,
    out_dir: Path,
    device: str | None,
    model: str = "sgd",
) -> dict:
    """Fit one FM run unless its folder already holds a run with the same fingerprint; return run.json."""
    params = dict(fm_params, embed_dim=run.embed, seed=run.seed, features=features or None, unknown="ignore")
    final = out_dir / "runs" / run.folder
    fp = _fingerprint(rows, test[PAIR + ["score"]], dict(params, fm_model=model) if model != "sgd" else params)
    meta_path = final / "run.json"
    if meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("fingerprint") == fp and (final / "predictions.csv").exists():
                meta["resumed"] = True
                return meta
        except json.JSONDecodeError:
            pass
    cls = MODELS[model][0]
    est = cls(**params, device=device).fit(rows)
    y_pred = est.predict(test)
    meta = dict(
        model=run.model,
        fm_model=model,
        embed=run.embed,
        seed=run.seed,
        fingerprint=fp,
        n_train=len(rows),
        fit_seconds=est.fit_seconds_,
        n_epochs=est.n_epochs_,
        val_mse=est.val_mse_,
        params={k: v for k, v in est.get_params().items() if k != "device"},
        **score(test["score"].to_numpy(float), y_pred),  # MSE ± SE and r: psp.evaluation, their one home
    )
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        _predictions(test, y_pred, run.model, run.seed, run.embed).to_csv(tmp / "predictions.csv", index=False)
        est.save(tmp / "model.pt")
        (tmp / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    meta["resumed"] = False
    return meta


@dataclass(frozen=True)
class FitContext:
    """What every FM run reads: the training sets (features joined), the test rows and the fit settings."""

    train_sets: dict
    test: dict  # model name -> test rows with that model's features joined
    fm_params: dict
    features: dict  # model name -> its feature columns
    out_dir: Path
    device: str | None
    model: str


def fit_job(ctx: FitContext, run: Run) -> dict:
    """One FM run as an executor job: fit (or resume) it into its run folder; returns its run.json."""
    return _fit_run(
        run,
        ctx.train_sets[run.model],
        ctx.test[run.model],
        ctx.fm_params,
        ctx.features[run.model],
        ctx.out_dir,
        ctx.device,
        ctx.model,
    )


def fit_backend(backend: Backend | None, device: str | None) -> Backend:
    """``backend`` (default: this process), with one GPU per Ray task when the fits run on CUDA. Forked local
    workers cannot use CUDA (a CUDA context does not survive a fork), so that combination is refused."""
    backend = (backend or Backend()).validate()
    if default_device(device).type != "cuda":
        return backend
    if backend.kind == "local" and backend.workers > 1:
        raise ExecutorError(
            "CUDA fits cannot run in forked local workers",
            field="--workers",
            hint="use --workers 1, --device cpu, or --backend ray",
        )
    return backend.on_device(True)


def _aggregate(preds: list[pd.DataFrame], runs: list[dict]) -> dict:
    """Seed-aggregated metrics of one (model, embed): MSE over all (pair, seed) predictions; SE from the
    per-pair squared errors averaged over seeds; r averaged over seeds."""
    frame = pd.concat(preds, ignore_index=True)
    frame["se"] = (frame["y_true"] - frame["y_pred"]) ** 2
    per_pair = frame.groupby(PAIR)["se"].mean().dropna()
    n = len(per_pair)
    return dict(
        mse=float(frame["se"].mean()),
        mse_se=float(per_pair.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan"),
        r=_nanmean([r["r"] for r in runs]),
        n=n,
        fit_seconds=float(np.mean([r["fit_seconds"] for r in runs])),
        mse_seeds=[r["mse"] for r in runs],
        seeds=[r["seed"] for r in runs],
        embed=runs[0]["embed"],
        n_train=runs[0]["n_train"],
        n_epochs=[r["n_epochs"] for r in runs],
    )


def _fit_baselines(baselines: dict, test: pd.DataFrame, test_f: pd.DataFrame, out_dir: Path):
    """Fit each baseline (name → (estimator, rows)) in this process, score it on ``test`` and save it under
    ``out_dir/models``; returns (metrics by name, predictions)."""
    configs, preds = {}, []
    for name, (est, rows) in baselines.items():
        t0 = time.perf_counter()
        est.fit(rows)
        secs = time.perf_counter() - t0
        y_pred = est.predict(test_f)
        configs[name] = dict(score(test["score"].to_numpy(float), y_pred), fit_seconds=secs)
        preds.append(_predictions(test, y_pred, name, np.nan, np.nan))
        write_bytes_atomic(out_dir / "models" / f"{name.replace(':', '_')}.pkl", pickle.dumps(est))
    return configs, preds


def _run_fits(context: FitContext, runs: list[Run], backend: Backend, progress: bool) -> list[dict]:
    """The FM runs as executor jobs (each writes its run folder); returns their run.json records."""
    bar = tqdm(total=len(runs), desc="fitting", unit="run", disable=not progress)

    def tick(i: int, _info) -> None:
        bar.set_postfix_str(f"{runs[i].model} e{runs[i].embed} s{runs[i].seed}", refresh=False)
        bar.update(1)

    infos = run_jobs(fit_job, context, runs, backend, on_done=tick)
    bar.close()
    for folder in sorted({(context.out_dir / "runs" / r.folder).parent for r in runs}):
        remove_leftovers(folder)  # no fit is live now: hidden temp folders are a killed worker's
    return infos


def _collect_runs(runs: list[Run], infos: list[dict], out_dir: Path, main_embed: int, configs: dict):
    """Read the run folders back: seed-aggregated metrics per (model, embed) into the sweep, and those of
    ``main_embed`` into ``configs``; returns (sweep, every run's predictions)."""
    results: dict[tuple, list] = {}
    preds, sweep = [], {}
    for run, info in zip(runs, infos):
        pred = pd.read_csv(out_dir / "runs" / run.folder / "predictions.csv", dtype={"player_id": str, "map_id": str})
        results.setdefault((run.model, run.embed), []).append((pred, info))
        preds.append(pred)
    for (name, embed), items in results.items():
        agg = _aggregate([p for p, _ in items], [i for _, i in items])
        sweep.setdefault(name, {})[str(embed)] = agg
        if embed == main_embed:
            configs[name] = agg
    return sweep, preds


def run_experiment(
    train_sets: dict[str, pd.DataFrame],
    test: pd.DataFrame,
    out_dir: str | Path,
    baselines: dict[str, tuple] | None = None,
    embeds: Iterable[int] = (16,),
    main_embed: int = 16,
    seeds: Iterable[int] = range(5),
    fm_params: dict | None = None,
    features: pd.DataFrame | None = None,
    device: str | None = None,
    progress: bool = True,
    meta: dict | None = None,
    model: str = "sgd",
    backend: Backend | None = None,
    model_features: dict | None = None,
    evaluate=None,
) -> dict:
    """Fit every FM model in ``train_sets`` (name → training rows) × ``embeds`` × ``seeds`` and every baseline
    (name → (estimator, rows)), evaluate on ``test`` (human rows), write ``metrics.json``, ``predictions.csv``
    and the models under ``out_dir``; return the metrics dict. ``model`` picks the FM kind (``MODELS``:
    ``sgd`` = :class:`FMRegressor`, ``bayes`` = :class:`BayesianFMRegressor`); ``fm_params`` default to its
    defaults. The FM runs are executor jobs on ``backend`` (default: one after another in this process);
    each writes its own run folder, and this process aggregates the folders. ``model_features`` (name → frame
    or None) gives a model side features other than ``features`` (the held-out-maps protocol fits FMs with
    and without map features on one test set); ``evaluate(predictions) -> dict`` adds entries to the metrics
    from every model's combined predictions before they are written."""
    out_dir = Path(out_dir)
    fm_class(model)  # a clear error for an unknown kind
    fm_params = dict(MODELS[model][1] if fm_params is None else fm_params)
    fm_params.pop("embed_dim", None)
    fm_params.pop("seed", None)
    device = fm_params.pop("device", None) if device is None else device
    fm_params.pop("device", None)
    embeds, seeds = sorted(set(int(e) for e in embeds) | {int(main_embed)}), [int(s) for s in seeds]
    feat_cols = tuple(features.columns) if features is not None else ()
    test_f = _with_features(test.reset_index(drop=True), features)
    feats = {name: (model_features or {}).get(name, features) for name in train_sets}
    cols = {name: tuple(f.columns) if f is not None else () for name, f in feats.items()}
    configs, all_preds = _fit_baselines(baselines or {}, test, test_f, out_dir)
    runs = [Run(name, e, s) for name in train_sets for e in embeds for s in seeds]
    context = FitContext(
        {name: _with_features(rows, feats[name]) for name, rows in train_sets.items()},
        {
            name: test_f if feats[name] is features else _with_features(test.reset_index(drop=True), feats[name])
            for name in train_sets
        },
        fm_params,
        cols,
        out_dir,
        device,
        model,
    )
    infos = _run_fits(context, runs, fit_backend(backend, device), progress)
    sweep, preds = _collect_runs(runs, infos, out_dir, int(main_embed), configs)
    all_preds += preds
    metrics = dict(
        configs=configs,
        sweep=sweep,
        meta=dict(
            meta or {},
            psp_version=__version__,
            fm_model=model,
            fm_params=fm_params,
            main_embed=int(main_embed),
            embeds=embeds,
            seeds=seeds,
            n_test=len(test),
            features=list(feat_cols),
            created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        ),
    )
    if model_features:
        metrics["meta"]["model_features"] = {name: list(c) for name, c in cols.items()}
    predictions = pd.concat(all_preds, ignore_index=True)[PRED_COLUMNS]
    if evaluate is not None:
        metrics.update(evaluate(predictions))
    write_csv_atomic(out_dir / "predictions.csv", predictions)
    write_json_atomic(out_dir / "metrics.json", json_safe(metrics))  # last: marks a finished experiment
    return metrics


def run_paper(
    split: Split,
    synthetic: pd.DataFrame | None,
    out_dir: str | Path,
    configs: Iterable[str] | None = None,
    agents: pd.DataFrame | None = None,
    references: pd.DataFrame | None = None,
    **kw,
) -> dict:
    """The paper's experiment on a ``paper`` split: FM configs (default: ``none`` and the registered sources'
    default configurations, psp.sources.registry: K, P, KP) + Mean, Biases and a Player Sim baseline per
    synthetic source with own-player rows (K, P, oracle). ``synthetic`` holds the already selected rows
    (:func:`psp.tables.load_synthetic`), ``agents`` the agents' rows of the agents-only configurations,
    ``references`` the expert reference players' rows of the paper's P plan (:func:`training_rows`)."""
    check_r(split)
    known = fit_configs()
    if configs is None:
        configs = ["none"] + [c for c, f in known.items() if f.default and not f.agents]
    configs = list(dict.fromkeys(configs))
    for c in configs:
        if c not in known:
            raise ValueError(f"unknown configuration {c!r}; expected one of {', '.join(known)}")
    train_sets = {f"fm:{c}": training_rows(split, synthetic, c, agents, references) for c in configs}
    r = split.train.assign(source=HUMAN)
    baselines = {"mean": (MeanBaseline(), r), "biases": (BiasesBaseline(unknown="ignore"), r)}
    have = set(synthetic["source"].unique()) if synthetic is not None and len(synthetic) else set()
    for src in tables():
        if src in have:
            baselines[f"player_sim:{src}"] = (PlayerSim(src), synthetic)
    meta = dict(kw.pop("meta", {}) or {}, split=split.name, split_seed=split.seed, split_params=split.params)
    return run_experiment(train_sets, split.test, out_dir, baselines=baselines, meta=meta, **kw)


def run_pairs(split: Split, synthetic: pd.DataFrame | None, out_dir: str | Path, **kw) -> dict:
    """The pairs experiment: ``fm`` (train rows + any synthetic rows) vs Mean and Biases on the same test pairs."""
    train = split.train.assign(source=HUMAN)
    rows = train[PAIR + ["score", "source"]]
    if synthetic is not None and len(synthetic):
        rows = pd.concat([rows, synthetic[PAIR + ["score", "source"]]], ignore_index=True)
    baselines = {"mean": (MeanBaseline(), train), "biases": (BiasesBaseline(unknown="ignore"), train)}
    meta = dict(kw.pop("meta", {}) or {}, split=split.name, split_seed=split.seed, split_params=split.params)
    return run_experiment({"fm": rows}, split.test, out_dir, baselines=baselines, meta=meta, **kw)


def run_maps(
    split: Split,
    out_dir: str | Path,
    map_features: pd.DataFrame | None = None,
    agents: dict[str, pd.DataFrame] | None = None,
    configs: Iterable[str] = (),
    difficulty: pd.Series | None = None,
    **kw,
) -> dict:
    """The held-out-maps experiment (a ``maps`` split: every play of the test maps is a test pair) with the
    baselines a user would try first and the FMs, on the same test pairs: ``mean``, ``player_bias`` (a new map
    has no bias) and, given ``map_features`` (map_id → numeric columns, psp.mapfeatures), ``map_features``
    (player bias + a regressor on what the map file says). FM ``configs``: ``map_features`` (R with the map
    features as side features), ``K-agents`` (R + the learned panel's rows, ``agents["K-agents"]``, on every
    map, held-out ones included: :func:`training_rows`), ``oracle-agents`` (the same with the donor world's motion
    model's panel, ``agents["oracle-agents"]``) and each panel ``+map_features``; with none, a plain ``fm`` on R.
    ``metrics.json`` also gets the within-map r and per-difficulty rows (``difficulty``: map_id → level) of
    every model (:func:`psp.evaluation.held_out_map_metrics`)."""
    train = split.train.assign(source=HUMAN)
    rows = train[PAIR + ["score", "source"]]
    baselines = {"mean": (MeanBaseline(), train), "player_bias": (PlayerBiasBaseline(), train)}
    if map_features is not None:
        baselines["map_features"] = (MapFeaturesBaseline(features=map_features), train)
    train_sets, model_features = {}, {}
    for c in configs:
        if c not in MAPS_CONFIGS:
            raise ValueError(f"unknown held-out-maps configuration {c!r}; expected one of {', '.join(MAPS_CONFIGS)}")
        if c.endswith("map_features") and map_features is None:
            raise ValueError(f"configuration {c!r} needs map features")
        panel = maps_panel(c)
        train_sets[f"fm:{c}"] = training_rows(split, None, panel, (agents or {}).get(panel)) if panel else rows
        model_features[f"fm:{c}"] = map_features if c.endswith("map_features") else None
    if not train_sets:
        train_sets, model_features = {"fm": rows}, {"fm": None}
    main_embed = int(kw.get("main_embed", 16))
    meta = dict(kw.pop("meta", {}) or {}, split=split.name, split_seed=split.seed, split_params=split.params)
    return run_experiment(
        train_sets,
        split.test,
        out_dir,
        baselines=baselines,
        meta=meta,
        model_features=model_features,
        evaluate=lambda p: held_out_map_metrics(p, difficulty, main_embed),
        **kw,
    )


def _nanmean(values) -> float:
    v = np.asarray(values, dtype=float)
    return float(v[~np.isnan(v)].mean()) if (~np.isnan(v)).any() else float("nan")
