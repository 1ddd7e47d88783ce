"""``psp fit``: split the human scores, fit FMs (with and without synthetic rows) and baselines, evaluate.

Thin: reads the tables, builds the split, calls :mod:`psp.experiment` and :mod:`psp.recommend`, prints a summary.
Everything is validated before anything is written; outputs appear atomically.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from generator.errors import TableError, WorkspaceError
from generator.rollout.selection import PREDICTION_SELECTIONS
from psp.experiment import AGENT_CONFIGS, BAYES_FM, CONFIGS, PRESETS, SWEEP, fit_backend, run_pairs, run_paper
from psp.fm import default_device
from psp.fm_kinds import FM_KINDS
from psp.generate import check_k_split
from psp.recommend import fit_recommender
from psp.splits import check_r, paper_split, pairs_split, write_split
from psp.tables import (DEFAULT_N_REF, DIAGNOSTIC_SOURCES, HUMAN, ORACLE, SYNTHETIC_SOURCES, ScoreTable,
                        load_map_features, load_scores, load_synthetic, synthetic_meta)
from psp.workspace import Workspace

EPILOG = """examples:
  psp fit --workspace WS --synthetic K                paper protocol; configs none, K; 5 seeds
  psp fit --workspace WS --synthetic K,oracle         also the oracle diagnostic (fm:oracle, player_sim:oracle)
  psp fit --workspace WS --synthetic K --n-ref 1      K rows generated with 1 style exemplar instead of 5
  psp fit --workspace WS --synthetic K,KP             configs none, K, KP
  psp fit --workspace WS --synthetic K,P,KP           all three; P's rows as P.csv's plan says (see below)
  psp fit --workspace WS --synthetic K,K-agents       also agents-only: N from the population agents' rows
                                                      (psp generate --agents-per-map A), no own-player row
  psp fit --workspace WS --synthetic oracle,oracle-agents   the same two with the oracle diagnostic
  psp fit --workspace WS --sweep --seeds 5            embedding sweep 1 2 4 8 16 32 64
  psp fit --scores my_scores.csv --split pairs --out fit-out
                                                      your own table: random 10 % of pairs held out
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
                use them by plan:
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
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("fit", help="fit FMs + baselines on score tables and evaluate them",
                              description="Split the human scores (paper protocol or random pairs), fit "
                                          "factorization machines with and without synthetic rows and the "
                                          "baselines, and evaluate them on the same held-out pairs. Inputs are "
                                          "validated before anything is written.", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_argument_group("inputs")
    src.add_argument("--workspace", type=Path,
                     help="workspace with scores/human.csv and synthetic/{K,P,oracle}.csv")
    src.add_argument("--scores", type=Path, help="your own score table (CSV/Parquet: player_id,map_id,score[,source])")
    src.add_argument("--synthetic", default=None,
                     help="synthetic configurations to fit besides 'none', comma-separated from K,P,KP,oracle "
                          "(default: each of K,P,KP whose sources exist; the oracle diagnostic only when named)")
    src.add_argument("--n-ref", type=int, default=DEFAULT_N_REF,
                     help=f"which K/P rows to use: those generated with this many style exemplars (default "
                          f"{DEFAULT_N_REF}; tables without an n_ref column are used as they are)")
    src.add_argument("--selection", choices=PREDICTION_SELECTIONS, default=None,
                     help="which K rows to use: skill-matched (the candidate at the player's skill quantile) or "
                          "best-of-n (the paper's rule); default skill where K.csv has such rows, else best")
    src.add_argument("--map-features", default=None,
                     help="comma-separated numeric columns of WS/world/maps.csv to add as FM features")
    src.add_argument("--effort-features", action="store_true",
                     help="also the maps' mean physics effort and energy from WS/synthetic/P.csv as FM features")
    sp = p.add_argument_group("split")
    sp.add_argument("--split", choices=("paper", "pairs"), default=None,
                    help="protocol (default: paper for --workspace, pairs for --scores)")
    sp.add_argument("--seed", type=int, default=0, help="split seed (default 0)")
    sp.add_argument("--test-fraction", type=float, default=0.1, help="pairs: held-out fraction (default 0.1)")
    sp.add_argument("--n-size", type=int, default=1000, help="paper: cap on |N| (default 1000)")
    sp.add_argument("--holdout-maps", type=float, default=0.1, help="paper: held-out map fraction (0.1)")
    sp.add_argument("--holdout-players", type=float, default=0.1, help="paper: held-out player fraction (0.1)")
    sp.add_argument("--drop-top", type=float, default=0.01, help="paper: most-played map fraction dropped (0.01)")
    sp.add_argument("--max-n-share", type=float, default=0.7,
                    help="paper: N takes at most this share of the matched maps so R is not empty (1 = paper)")
    fm = p.add_argument_group("model")
    fm.add_argument("--model", choices=tuple(sorted(FM_KINDS)), default="bayes",
                    help="FM kind: 'bayes' (default: Gibbs-sampled Bayesian FM) or 'sgd' (see below)")
    fm.add_argument("--iters", type=int, default=None,
                    help=f"bayes: most Gibbs sweeps, the first fifth burn-in; when 10 %% of the human rows make "
                         f">= 200, a pilot chain on the other 90 %% chooses how many (default {BAYES_FM['n_iter']})")
    fm.add_argument("--preset", choices=tuple(PRESETS), default="tuned",
                    help="sgd: FM hyper-parameters, 'paper' (dropout 0.5, lr 3e-4) or 'tuned' (default; see "
                         "benchmarks/RESULTS.md)")
    fm.add_argument("--embed", type=int, default=16, help="embedding size (default 16)")
    fm.add_argument("--sweep", action="store_true", help=f"also fit embedding sizes {' '.join(map(str, SWEEP))}")
    fm.add_argument("--seeds", type=int, default=5, help="seeds per configuration (default 5)")
    fm.add_argument("--epochs", type=int, default=None, help="sgd: maximum epochs (default 200)")
    fm.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    fm.add_argument("--recommender-seeds", type=int, default=3,
                    help="models in the recommender ensemble (0 skips it; default 3)")
    ex = p.add_argument_group("executor (the FM runs of the experiment; the recommender fits in this process)")
    ex.add_argument("--workers", type=int, default=1,
                    help="FM runs at once, one process each with one torch thread (default 1: this process); "
                         "with --backend ray and no --address, the CPUs of the local Ray instance")
    ex.add_argument("--backend", default="local", choices=("local", "ray"),
                    help="where the runs go: local processes (default) or Ray tasks (pip install 'psp[ray]')")
    ex.add_argument("--address", default=None,
                    help="with --backend ray: a running Ray cluster (host:port, ray://host:port or auto)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default WS/fit)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _configs(arg: str | None, available: set[str]) -> list[str]:
    if arg is None:  # the oracle diagnostic only when asked for
        wanted = [c for c in ("K", "P", "KP") if set(CONFIGS[c]) <= available and available]
    else:
        wanted = [c.strip() for c in arg.split(",") if c.strip()]
        for c in wanted:
            if c not in CONFIGS and ORACLE in c:
                raise TableError(f"configuration {c!r} combines oracle with other sources; oracle is a "
                                 f"diagnostic upper bound and is fitted alone", field="--synthetic",
                                 hint="list it as its own configuration, e.g. --synthetic K,oracle")
            if c not in CONFIGS:
                raise TableError(f"unknown configuration {c!r}; expected some of K,P,KP,oracle,K-agents,"
                                 f"oracle-agents",
                                 field="--synthetic")
    return ["none"] + [c for c in dict.fromkeys(wanted) if c != "none"]


def _load_inputs(args) -> tuple[ScoreTable, pd.DataFrame | None, pd.DataFrame | None, Path, Path | None, dict,
                                pd.DataFrame | None]:
    """(human, synthetic rows, map features, out dir, splits dir, synthetic meta, P's reference rows) — all
    validated, nothing written. Synthetic rows are the selected prediction rows of each table
    (psp.tables.select_synthetic); P.csv is read by psp.physics_generate.load_p_rows, which parts its plans."""
    if (args.workspace is None) == (args.scores is None):
        raise WorkspaceError("give exactly one of --workspace WS or --scores FILE", field="--workspace")
    if args.n_ref < 0:
        raise TableError(f"expected --n-ref >= 0, got {args.n_ref}", field="--n-ref")
    features = None
    if args.scores is not None:
        if args.out is None:
            raise WorkspaceError("--scores needs --out DIR", field="--out")
        if args.effort_features:
            raise WorkspaceError("--effort-features reads WS/synthetic/P.csv: it needs --workspace",
                                 field="--effort-features")
        table = load_scores(args.scores, default_source=HUMAN)
        human, synthetic = table.human, table.frame[table.frame["source"] != HUMAN]
        meta = {s: synthetic_meta(synthetic[synthetic["source"] == s]) for s in sorted(synthetic["source"].unique())}
        return human, synthetic, features, args.out, None, meta, None
    ws = Workspace.at(args.workspace)
    if not ws.root.is_dir():
        raise WorkspaceError("workspace folder not found", file=ws.root, hint="build one with `psp world`")
    ws.require(ws.human_csv, "human score table", hint="build the world first: psp world --out WS")
    human = load_scores(ws.human_csv).human
    wanted = None if args.synthetic is None else _configs(args.synthetic, set(SYNTHETIC_SOURCES))
    need = {s for c in (wanted or []) for s in CONFIGS[c]}
    frames, meta, references = [], {}, None
    for s in SYNTHETIC_SOURCES:
        path = ws.synthetic_csv(s)
        if s in need:
            hint = ("write the oracle diagnostic first (the generator's oracle replay)" if s == ORACLE
                    else "generate synthetic scores first (Robo-Saber generator)")
            ws.require(path, f"synthetic table {s}", hint=hint)
        if not (path.exists() and (s in need or (wanted is None and s not in DIAGNOSTIC_SOURCES))):
            continue
        if s == "P":
            p = _p_rows(path, args.n_ref, named=s in need)
            frames += [p.pairs] if p.pairs is not None else []
            references, meta[s] = p.references, p.info()
            continue
        t = load_synthetic(path, s, n_ref=args.n_ref, selection=args.selection)
        frames.append(t.frame)
        meta[s] = synthetic_meta(t)
    synthetic = pd.concat(frames, ignore_index=True) if frames else None
    if args.map_features:
        cols = [c.strip() for c in args.map_features.split(",") if c.strip()]
        features = load_map_features(ws.require(ws.maps_csv, "map statistics"), cols)
    if args.effort_features:
        from psp.physics_generate import map_effort
        effort = map_effort(ws.synthetic_csv("P"))
        features = effort if features is None else features.join(effort, how="left")
    return human, synthetic, features, args.out or ws.fit_dir, ws.splits_dir, meta, references


def _p_rows(path: Path, n_ref: int, named: bool):
    """P.csv's rows as fit uses them (psp.physics_generate.PRows). A table with only the paper plan's rows
    tracked from fresh world plays is refused when P is named (and left out, with a note, when not)."""
    from psp.physics_generate import load_p_rows

    p = load_p_rows(path, n_ref)
    if p.pairs is None and p.references is None and p.left_out:
        why = (f"{path} holds only the paper plan tracked from fresh world plays (--from human): the world's own "
               f"motion model with the reference players' true traits, the oracle's information, so no fit uses it")
        if named:
            raise TableError(why, file=path, field="origin",
                             hint="psp generate --synthetic K --experts 3, then psp generate --synthetic P --from K")
        print(f"note: {why}", file=sys.stderr)
    return p


def run(args) -> int:
    from generator.executor import Backend

    default_device(args.device)  # a bad --device fails before anything is read or written
    if args.workers < 1:
        raise TableError(f"expected --workers >= 1, got {args.workers}", field="--workers")
    backend = fit_backend(Backend(args.backend, workers=args.workers, address=args.address).preflight(),
                          args.device)
    human, synthetic, features, out, splits_dir, synthetic_info, references = _load_inputs(args)
    split_name = args.split or ("paper" if args.workspace is not None else "pairs")
    if split_name == "pairs" and args.synthetic is not None and ORACLE in _configs(args.synthetic, set()):
        raise TableError("the oracle diagnostic is compared only in the paper protocol", field="--synthetic",
                         hint="drop oracle from --synthetic, or use --split paper")
    have = set(synthetic["source"].unique()) if synthetic is not None and len(synthetic) else set()
    have |= {"P"} if references is not None and len(references) else set()
    if split_name == "paper":
        split = paper_split(human, seed=args.seed, drop_top=args.drop_top, holdout_maps=args.holdout_maps,
                            holdout_players=args.holdout_players, n_size=args.n_size, max_n_share=args.max_n_share)
        check_r(split)
        configs = _configs(args.synthetic, have)
        agents, configs = _agents(args, configs)
        for source in ("K", "P"):
            if args.workspace is not None and any(source in CONFIGS[c] for c in configs):
                check_k_split(Workspace.at(args.workspace), split, source)
        missing = sorted({s for c in configs for s in CONFIGS[c]} - have)
        if missing:
            raise TableError(f"no synthetic rows of source {', '.join(missing)}", field="--synthetic",
                             hint="drop those configurations or generate the synthetic table")
    else:
        if references is not None and len(references):
            print("note: P.csv's rows of the paper plan (expert reference players) are used by the paper "
                  "protocol only", file=sys.stderr)
        split, agents = pairs_split(human, test_fraction=args.test_fraction, seed=args.seed), None
    if args.seeds < 1 or args.embed < 1:
        raise TableError("expected --seeds >= 1 and --embed >= 1", field="--seeds")
    if args.iters is not None and args.iters < 2:
        raise TableError(f"expected --iters >= 2, got {args.iters}", field="--iters")
    if args.model == "bayes":
        fm_params = dict(BAYES_FM)
        if args.iters:
            fm_params["n_iter"] = args.iters
    else:
        fm_params = dict(PRESETS[args.preset])
        if args.epochs:
            fm_params["max_epochs"] = args.epochs
    kw = dict(embeds=SWEEP if args.sweep else (args.embed,), main_embed=args.embed, seeds=range(args.seeds),
              fm_params=fm_params, features=features, device=args.device, progress=not args.quiet,
              meta=dict(preset=args.preset, synthetic=synthetic_info), model=args.model, backend=backend)
    # everything validated: start writing
    write_split(split, (splits_dir / split_name) if splits_dir else (out / "split"))
    if split_name == "paper":
        metrics = run_paper(split, synthetic, out, configs=configs, agents=agents, references=references, **kw)
    else:
        metrics = run_pairs(split, synthetic, out, **kw)
    if args.recommender_seeds > 0:
        rows = human.frame[["player_id", "map_id", "score", "source"]]
        if synthetic is not None and len(synthetic):  # predictions only: the oracle diagnostic stays out
            syn = synthetic[~synthetic["source"].isin(DIAGNOSTIC_SOURCES)]
            rows = pd.concat([rows, syn[["player_id", "map_id", "score", "source"]]], ignore_index=True)
        for panel in (agents, references):  # the panels, so that new maps fold in from their rows
            if panel is not None and len(panel):
                ag = panel[~panel["source"].isin(DIAGNOSTIC_SOURCES)]
                rows = pd.concat([rows, ag[["player_id", "map_id", "score", "source"]]], ignore_index=True)
        fit_recommender(rows, seeds=range(args.recommender_seeds), fm_params=dict(fm_params, embed_dim=args.embed),
                        features=features, device=args.device, progress=not args.quiet,
                        model=args.model).save(out / "recommender")
    _print_summary(metrics, split_name, len(split.train), len(split.test), out)
    if split_name == "paper" and "P" in synthetic_info and any("P" in CONFIGS[c] for c in configs):
        print(f"P rows: {_p_words(synthetic_info['P'])}")
    return 0


def _p_words(info: dict) -> str:
    if info.get("plan") == "paper":
        return (f"the paper's plan: {info['rows']} rows of {len(info['players'])} expert reference players "
                f"({', '.join(info['players'])}) on the maps of N ∪ R, tracked from their K rollouts")
    return f"{info['rows']} rows of the grid pairs' own players"


def _agents(args, configs: list[str]) -> tuple[pd.DataFrame | None, list[str]]:
    """The population agents' rows of the sources the agents-only configurations need, and the configurations
    (by default K-agents joins when K.csv holds agent rows). Raises TableError when a named one has none."""
    from psp.agents import load_agent_rows

    if args.workspace is None:
        return None, configs
    ws = Workspace.at(args.workspace)
    named = {CONFIGS[c][0] for c in configs if c in AGENT_CONFIGS}
    frames = {}
    for s in ("K", ORACLE):
        if s not in named and not (args.synthetic is None and s == "K"):
            continue
        try:
            rows = load_agent_rows(ws.synthetic_csv(s), s, args.n_ref, ws.synthetic_meta(s),
                                   selection=args.selection)
        except TableError as exc:
            if s in named or exc.field != "selection":
                raise
            rows = None                # by default the agents join only where they have the selection asked for
        if rows is not None and len(rows):
            frames[s] = rows
    if args.synthetic is None and "K" in frames and "K" in configs:
        configs = configs + ["K-agents"]
    for c in configs:
        if c in AGENT_CONFIGS and CONFIGS[c][0] not in frames:
            raise TableError(f"configuration {c} needs agent rows, but {ws.synthetic_csv(CONFIGS[c][0])} has none",
                             file=ws.synthetic_csv(CONFIGS[c][0]), field="exemplars",
                             hint="psp generate --synthetic SOURCE --agents-per-map A")
    agents = pd.concat(list(frames.values()), ignore_index=True) if frames else None
    return agents, configs


def _print_summary(metrics: dict, split_name: str, n_train: int, n_test: int, out: Path) -> None:
    print(f"split {split_name}: {n_train} training pairs, {n_test} test pairs")
    print(f"{'model':<14} {'mse':>9} {'± se':>9} {'r':>7} {'n':>6} {'fit s':>7}")
    for name, m in metrics["configs"].items():
        fmt = lambda v, f: "nan" if v is None else format(v, f)  # noqa: E731
        print(f"{name:<14} {fmt(m['mse'], '.5f'):>9} {fmt(m['mse_se'], '.5f'):>9} {fmt(m['r'], '.3f'):>7} "
              f"{m['n']:>6} {fmt(m['fit_seconds'], '.2f'):>7}")
    print(f"wrote {out / 'metrics.json'}, {out / 'predictions.csv'}", file=sys.stderr)
