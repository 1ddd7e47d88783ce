"""``psp fit``'s library half: a :class:`FitRequest` (what the command line says) → :func:`fit` → a
:class:`FitResult` (the metrics and what the command prints).

``fit`` reads and validates the inputs (human scores; the synthetic tables' prediction rows, P's plans, the
agent panels; map features), builds the split (``paper``, ``pairs`` or ``maps``), and only then writes: the
split, the experiment (:mod:`psp.experiment`: FM runs + baselines → ``metrics.json``, ``predictions.csv``)
and the recommender ensemble (:mod:`psp.recommend`). Nothing is written when an input is bad.

Leaderboard scale. From ``LEADERBOARD_ROWS`` human training rows on, the defaults change where a run would
be redundant (each choice is overridden by naming the flag): one seed per configuration instead of five (on
the 100 k-play development table the five seeds' MSEs spread over 9e-6, a tenth of one run's SE 8e-5,
benchmarks/fm_scale.py), and no recommender unless ``--recommender-seeds`` asks for one: a fit at this scale is
an evaluation first, and the recommender would double its time (asked for, its FMs have the experiment's
settings; one Bayesian FM already gives a posterior spread, psp.recommend). The Bayesian FM runs one chain of
``LEADERBOARD_SWEEPS`` = 200 sweeps (``--iters`` names another count) and no pilot chain choosing the count
(:func:`_leaderboard_fm`): the pilot costs as much as the chain it tunes, and at this scale it chose the cap (100
of 100 on the 1 M-play table of benchmarks/fm_scale.py, 98–100 on its 100 k development table), so the same CPU
buys twice the sweeps on one chain: test MSE 5.429e-3 at 200 sweeps against 5.452e-3 for the pilot + 100 sweeps
(benchmarks/RESULTS.md, 2026-12-25). What that gives up: the pilot guards against a posterior that overfits,
which was measured on small near-ceiling tables (the world's top 10 per map, 2 000-row leaderboards), not at
this scale; a leaderboard that does needs ``--iters`` set by hand. It also stores every post-burn-in state (160 of
200 sweeps, as myFM keeps) instead of at most 40: the posterior mean of a 1 M-play table with ~5 plays per player
carries Monte Carlo noise that fewer draws leave in (80 of the 160, every second one, gave 5.435e-3 against
5.429e-3), for 1.1 GB of samples at 1 M plays. Below it everything is as before, bit for bit.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

import pandas as pd

from generator.errors import TableError, WorkspaceError
from generator.executor import Backend
from psp.experiment import (
    BAYES_FM,
    MAPS_CONFIGS,
    MAPS_PANELS,
    PRESETS,
    SWEEP,
    fit_backend,
    maps_panel,
    run_maps,
    run_pairs,
    run_paper,
)
from psp.fm import default_device
from psp.mapfeatures import workspace_map_features
from psp.physics_generate import map_effort
from psp.recommend import fit_recommender
from psp.sources.base import FitLoad, check_k_split
from psp.sources.registry import diagnostic, fit_configs, sources, tables
from psp.splits import check_r, maps_split, pairs_split, paper_split, write_split
from psp.tables import DEFAULT_N_REF, HUMAN, ScoreTable, load_map_features, load_scores, synthetic_meta
from psp.workspace import Workspace

LEADERBOARD_ROWS = 200_000  # human training rows from which the leaderboard-scale defaults apply
LEADERBOARD_SWEEPS = 200  # Gibbs sweeps of its one chain at that scale (no pilot chain: see the module docstring)
SEEDS, RECOMMENDER_SEEDS = 5, 3  # the defaults below that scale
TEST_FRACTION = {"pairs": 0.1, "maps": 0.2}
SPLITS = ("paper", "pairs", "maps")


@dataclass(frozen=True)
class FitRequest:
    """Everything ``psp fit`` is asked to do (the command's flags, same names and defaults; None = the
    default that depends on the inputs)."""

    workspace: Path | None = None
    scores: Path | None = None
    synthetic: str | None = None
    n_ref: int = DEFAULT_N_REF
    selection: str | None = None
    map_features: str | None = None
    effort_features: bool = False
    split: str | None = None
    seed: int = 0
    test_fraction: float | None = None
    n_size: int = 1000
    holdout_maps: float = 0.1
    holdout_players: float = 0.1
    drop_top: float = 0.01
    max_n_share: float = 0.7
    model: str = "bayes"
    iters: int | None = None
    preset: str = "tuned"
    embed: int = 16
    sweep: bool = False
    seeds: int | None = None
    epochs: int | None = None
    device: str | None = None
    recommender_seeds: int | None = None
    workers: int = 1
    backend: str = "local"
    address: str | None = None
    out: Path | None = None
    quiet: bool = False

    @classmethod
    def from_namespace(cls, ns) -> FitRequest:
        """The request of parsed command-line arguments (attributes of the same names)."""
        return cls(**{f.name: getattr(ns, f.name) for f in fields(cls) if hasattr(ns, f.name)})


@dataclass(frozen=True)
class FitResult:
    """What a fit wrote and what the command prints: metrics (as in ``metrics.json``), the split's name and
    sizes, the output folder, notes for the user, and P's row information when P's rows were fitted."""

    metrics: dict
    split: str
    n_train: int
    n_test: int
    out: Path
    notes: tuple = ()
    p_info: dict | None = None


@dataclass
class _Inputs:
    human: ScoreTable
    synthetic: pd.DataFrame | None
    features: pd.DataFrame | None
    out: Path
    splits_dir: Path | None
    meta: dict
    references: pd.DataFrame | None  # reference-panel rows (P's paper plan: the expert reference players)
    expert_k: pd.DataFrame | None = None  # reference rows outside the recommender (the same experts' K rows: KP)
    notes: list = field(default_factory=list)


def fit(req: FitRequest) -> FitResult:
    """Run ``psp fit`` for ``req``; see the module docstring. Raises a PspError before writing anything when
    an input or a flag is bad."""
    default_device(req.device)  # a bad --device fails before anything is read or written
    if req.workers < 1:
        raise TableError(f"expected --workers >= 1, got {req.workers}", field="--workers")
    backend = fit_backend(Backend(req.backend, workers=req.workers, address=req.address).preflight(), req.device)
    inp = _load_inputs(req)
    split_name = req.split or ("paper" if req.workspace is not None else "pairs")
    if split_name not in SPLITS:
        raise TableError(f"unknown split {split_name!r}; expected one of {', '.join(SPLITS)}", field="--split")
    named = [] if req.synthetic is None else [c.strip() for c in req.synthetic.split(",")]
    if split_name != "paper" and set(named) & set(diagnostic()):
        raise TableError(
            f"the {sorted(set(named) & set(diagnostic()))[0]} diagnostic is compared only in the paper protocol",
            field="--synthetic",
            hint="drop oracle from --synthetic, or use --split paper",
        )
    split, configs, agents, maps_inputs = _split_and_configs(req, inp, split_name)
    seeds, rec_seeds, scale = _scale_defaults(req, len(split.train))
    if scale and req.recommender_seeds is None:
        inp.notes.append(
            f"note: {len(split.train):,} training rows (leaderboard scale): one seed and no recommender "
            f"by default (--recommender-seeds 1 fits it, --seeds N more seeds)"
            + (
                f"; one chain of {req.iters or LEADERBOARD_SWEEPS} sweeps, no pilot chain"
                if req.model == "bayes"
                else ""
            )
        )
    if seeds < 1 or req.embed < 1:
        raise TableError("expected --seeds >= 1 and --embed >= 1", field="--seeds")
    if req.iters is not None and req.iters < 2:
        raise TableError(f"expected --iters >= 2, got {req.iters}", field="--iters")
    fm_params = _fm_params(req)
    if scale and req.model == "bayes":
        _leaderboard_fm(req, fm_params, scale)
    kw = dict(
        embeds=SWEEP if req.sweep else (req.embed,),
        main_embed=req.embed,
        seeds=range(seeds),
        fm_params=fm_params,
        features=inp.features,
        device=req.device,
        progress=not req.quiet,
        meta=dict(preset=req.preset, synthetic=inp.meta, **({"scale": scale} if scale else {})),
        model=req.model,
        backend=backend,
    )
    # everything validated: start writing
    write_split(split, (inp.splits_dir / split_name) if inp.splits_dir else (inp.out / "split"))
    if split_name == "paper":
        refs = inp.references if inp.expert_k is None else pd.concat([inp.references, inp.expert_k], ignore_index=True)
        metrics = run_paper(split, inp.synthetic, inp.out, configs=configs, agents=agents, references=refs, **kw)
    elif split_name == "maps":
        kw["features"] = None
        metrics = run_maps(split, inp.out, configs=configs, **maps_inputs, **kw)
    else:
        metrics = run_pairs(split, inp.synthetic, inp.out, **kw)
    if rec_seeds > 0:
        _recommender(req, inp, agents, fm_params, rec_seeds)
    p_info = (
        inp.meta.get("P") if split_name == "paper" and any("P" in fit_configs()[c].sources for c in configs) else None
    )
    return FitResult(metrics, split_name, len(split.train), len(split.test), inp.out, tuple(inp.notes), p_info)


def _scale_defaults(req: FitRequest, n_train: int) -> tuple[int, int, dict]:
    """(seeds, recommender seeds, the leaderboard-scale choices made — empty below LEADERBOARD_ROWS)."""
    big = n_train >= LEADERBOARD_ROWS
    seeds = req.seeds if req.seeds is not None else (1 if big else SEEDS)
    rec = req.recommender_seeds if req.recommender_seeds is not None else (0 if big else RECOMMENDER_SEEDS)
    scale = {}
    if big:
        scale = dict(
            rows=int(n_train),
            threshold=LEADERBOARD_ROWS,
            seeds="default 1" if req.seeds is None else "as asked",
            recommender="skipped (the default at this scale)"
            if req.recommender_seeds is None
            else f"{rec} model(s)" + (", the experiment's chosen sweeps" if req.model == "bayes" else ""),
        )
    return seeds, rec, scale


def _fm_params(req: FitRequest) -> dict:
    if req.model == "bayes":
        fm_params = dict(BAYES_FM)
        if req.iters:
            fm_params["n_iter"] = req.iters
    else:
        fm_params = dict(PRESETS[req.preset])
        if req.epochs:
            fm_params["max_epochs"] = req.epochs
    return fm_params


def _leaderboard_fm(req: FitRequest, fm_params: dict, scale: dict) -> None:
    """The Bayesian FM's settings at leaderboard scale (the module docstring says why), into ``fm_params`` and
    the metrics' record of the scale choices (``scale``): one chain of ``LEADERBOARD_SWEEPS`` sweeps (or
    ``--iters``) with no pilot chain, every post-burn-in state stored."""
    sweeps = req.iters or LEADERBOARD_SWEEPS
    fm_params.update(n_iter=sweeps, tune_fraction=None, max_samples=sweeps - sweeps // 5)
    scale.update(max_samples=sweeps - sweeps // 5, sweeps=f"{sweeps}, one chain without a pilot")


def _recommender(req: FitRequest, inp: _Inputs, agents, fm_params: dict, n_models: int):
    """The recommender ensemble on every row (human, the synthetic prediction rows, the panels), saved to
    ``out/recommender``, with the experiment's FM settings (at leaderboard scale: :func:`_leaderboard_fm`'s)."""
    rows = inp.human.frame[["player_id", "map_id", "score", "source"]]
    if inp.synthetic is not None and len(inp.synthetic):  # predictions only: the oracle diagnostic stays out
        syn = inp.synthetic[~inp.synthetic["source"].isin(diagnostic())]
        rows = pd.concat([rows, syn[["player_id", "map_id", "score", "source"]]], ignore_index=True)
    for panel in (agents, inp.references):  # the panels, so that new maps fold in from their rows
        if panel is not None and len(panel):
            ag = panel[~panel["source"].isin(diagnostic())]
            rows = pd.concat([rows, ag[["player_id", "map_id", "score", "source"]]], ignore_index=True)
    fit_recommender(
        rows,
        seeds=range(n_models),
        fm_params=dict(fm_params, embed_dim=req.embed),
        features=inp.features,
        device=req.device,
        progress=not req.quiet,
        model=req.model,
    ).save(inp.out / "recommender")


def _configs(arg: str | None, available: set[str], allowed=None) -> list[str]:
    """["none"] + the configurations named in ``arg`` (each one of ``allowed``, default every registered one),
    or by default each default configuration (psp.sources.base.FitConfig.default) whose sources are
    ``available``; the agents-only ones join later (:func:`_agents`)."""
    configs = fit_configs()
    allowed = tuple(configs) if allowed is None else allowed
    if arg is None:  # the diagnostics only when asked for
        wanted = [
            c.name for c in configs.values() if c.default and not c.agents and set(c.sources) <= available and available
        ]
    else:
        wanted = [c.strip() for c in arg.split(",") if c.strip()]
        for c in wanted:
            mixed = [d for d in diagnostic() if d in c]
            if c not in configs and c not in allowed and mixed:
                raise TableError(
                    f"configuration {c!r} combines {mixed[0]} with other sources; {mixed[0]} is a "
                    f"diagnostic upper bound and is fitted alone",
                    field="--synthetic",
                    hint=f"list it as its own configuration, e.g. --synthetic K,{mixed[0]}",
                )
            if c not in allowed:
                names = ",".join(a for a in allowed if a != "none")
                raise TableError(f"unknown configuration {c!r}; expected some of {names}", field="--synthetic")
    return ["none"] + [c for c in dict.fromkeys(wanted) if c != "none"]


def _split_and_configs(req: FitRequest, inp: _Inputs, split_name: str):
    """(split, configurations, agent rows, the held-out-maps inputs) — validated, nothing written."""
    human, synthetic, references = inp.human, inp.synthetic, inp.references
    have = set(synthetic["source"].unique()) if synthetic is not None and len(synthetic) else set()
    have |= set(references["source"].unique()) if references is not None and len(references) else set()
    if split_name == "maps":
        return _maps_plan(req, inp)
    if split_name == "pairs":
        if references is not None and len(references):
            inp.notes.append(
                "note: P.csv's rows of the paper plan (expert reference players) are used by the paper protocol only"
            )
        frac = TEST_FRACTION["pairs"] if req.test_fraction is None else req.test_fraction
        return pairs_split(human, test_fraction=frac, seed=req.seed), ["none"], None, {}
    split = paper_split(
        human,
        seed=req.seed,
        drop_top=req.drop_top,
        holdout_maps=req.holdout_maps,
        holdout_players=req.holdout_players,
        n_size=req.n_size,
        max_n_share=req.max_n_share,
    )
    check_r(split)
    configs = _configs(req.synthetic, have)
    agents, configs = _agents(req, configs)
    for source in tables():
        if req.workspace is not None and any(source in fit_configs()[c].sources for c in configs):
            check_k_split(Workspace.at(req.workspace), split, source)
    missing = sorted({s for c in configs for s in fit_configs()[c].sources} - have)
    if missing:
        raise TableError(
            f"no synthetic rows of source {', '.join(missing)}",
            field="--synthetic",
            hint="drop those configurations or generate the synthetic table",
        )
    if inp.expert_k is None and references is not None and len(references) and "KP" in configs:
        inp.notes.append(
            "note: K.csv has no rows of the expert reference players, so KP is the own-pair K rows + "
            "the experts' P rows (as KP-own); the paper's KP also takes the experts' K rows "
            "(psp generate --synthetic K --experts N)"
        )
        inp.meta["KP"] = "own-pair K + experts' P (no expert K rows)"
    elif inp.expert_k is not None and "KP" in configs:
        inp.meta["KP"] = f"own-pair K + experts' P + experts' K ({len(inp.expert_k)} rows)"
    return split, configs, agents, {}


def _maps_plan(req: FitRequest, inp: _Inputs):
    """The held-out-maps protocol's split and configurations: map features from the workspace's map files
    (psp.mapfeatures, cached), each panel's rows where its table has them (K-agents: K.csv; oracle-agents:
    oracle.csv, fitted only when named); per-difficulty strata from maps.csv."""
    ws = Workspace.at(req.workspace) if req.workspace is not None else None
    strata = difficulty = features = None
    if ws is not None and ws.maps_csv.exists():
        maps = pd.read_csv(ws.maps_csv, dtype={"map_id": str})
        if "difficulty" in maps.columns:
            strata = difficulty = maps.set_index("map_id")["difficulty"].astype(str)
        features = workspace_map_features(ws)
        if inp.features is not None:  # --map-features / --effort-features join them
            features = features.join(inp.features, how="left")
    frac = TEST_FRACTION["maps"] if req.test_fraction is None else req.test_fraction
    split = maps_split(inp.human, test_fraction=frac, seed=req.seed, strata=strata)
    agents = {}
    if ws is not None:
        for panel in MAPS_PANELS:
            rows = fit_configs()[panel].rows(ws, req.n_ref, req.selection)
            if rows is not None and len(rows):
                agents[panel] = rows
    named = None if req.synthetic is None else _configs(req.synthetic, set(), ("none",) + MAPS_CONFIGS)[1:]
    for c in named or ():
        panel = maps_panel(c)
        if panel and panel not in agents:
            source = fit_configs()[panel].sources[0]
            raise TableError(
                f"configuration {c} needs agent rows",
                file=ws.synthetic_csv(source) if ws else None,
                field="exemplars",
                hint=f"psp generate --synthetic {source} --agents-per-map A"
                + (" --generator WORLD" if source != "K" else ""),
            )
        if c.endswith("map_features") and features is None:
            raise TableError(
                f"configuration {c} needs the workspace's map files",
                field="--synthetic",
                hint="psp fit --workspace WS (a world or an ingested leaderboard)",
            )
    if named is None:  # the oracle panel's configurations are fitted only when named
        if "oracle-agents" in agents:
            inp.notes.append(
                "note: oracle.csv holds the donor world's motion-model panel; name it to fit it "
                "(--synthetic K-agents,oracle-agents,oracle-agents+map_features)"
            )
        panels = {None} | ({"K-agents"} & set(agents))  # map features alone, or the learned panel where it has rows
        named = [
            c
            for c in MAPS_CONFIGS
            if maps_panel(c) in panels and (features is not None or not c.endswith("map_features"))
        ]
    # the recommender folds new maps in from the learned panel's rows; the fit takes every panel's
    return split, named, agents.get("K-agents"), dict(map_features=features, difficulty=difficulty, agents=agents)


def _load_inputs(req: FitRequest) -> _Inputs:
    """The human table, synthetic prediction rows, map features, output and splits folders, synthetic meta and
    P's reference rows — all validated, nothing written. Synthetic rows are the selected prediction rows of
    each registered source's table (psp.sources: each source's loader; P's parts its plans)."""
    if (req.workspace is None) == (req.scores is None):
        raise WorkspaceError("give exactly one of --workspace WS or --scores FILE", field="--workspace")
    if req.n_ref < 0:
        raise TableError(f"expected --n-ref >= 0, got {req.n_ref}", field="--n-ref")
    if req.scores is not None:
        if req.out is None:
            raise WorkspaceError("--scores needs --out DIR", field="--out")
        if req.effort_features:
            raise WorkspaceError(
                "--effort-features reads WS/synthetic/P.csv: it needs --workspace", field="--effort-features"
            )
        # a table of human rows and any registered source's that is no diagnostic (psp.sources.registry)
        allowed = (HUMAN, *[s for s in tables() if s not in diagnostic()])
        table = load_scores(req.scores, sources=allowed, default_source=HUMAN)
        human, synthetic = table.human, table.frame[table.frame["source"] != HUMAN]
        meta = {s: synthetic_meta(synthetic[synthetic["source"] == s]) for s in sorted(synthetic["source"].unique())}
        return _Inputs(human, synthetic, None, req.out, None, meta, None)
    ws = Workspace.at(req.workspace)
    if not ws.root.is_dir():
        raise WorkspaceError("workspace folder not found", file=ws.root, hint="build one with `psp world`")
    ws.require(ws.human_csv, "human score table", hint="build the world first: psp world --out WS")
    human = load_scores(ws.human_csv).human
    inp = _Inputs(human, None, None, req.out or ws.fit_dir, ws.splits_dir, {}, None)
    if req.split != "maps":  # the held-out-maps protocol reads the agent panel only
        _load_synthetic(req, ws, inp)
    features = None
    if req.map_features:
        cols = [c.strip() for c in req.map_features.split(",") if c.strip()]
        features = load_map_features(ws.require(ws.maps_csv, "map statistics"), cols)
    if req.effort_features:
        effort = map_effort(ws.synthetic_csv("P"))
        features = effort if features is None else features.join(effort, how="left")
    inp.features = features
    return inp


def _load_synthetic(req: FitRequest, ws: Workspace, inp: _Inputs) -> None:
    """The registered sources' rows into ``inp`` (psp.sources.base.Source.load): each table's prediction rows,
    the reference panels' rows (P's paper plan, the experts' K rows). A source's table is read when a named
    configuration needs it, or by default when it exists and is no diagnostic; a panel's loader always runs
    (it reads its rows only where the rows it rides on are there)."""
    named = None if req.synthetic is None else _configs(req.synthetic, set(tables()))
    need = {s for c in (named or []) for s in fit_configs()[c].sources}
    loaded, pairs, refs, extra = {}, [], [], []
    for src in sources():
        if src.load is None:
            continue
        path = src.csv(ws)
        if src.name in need:
            ws.require(path, f"synthetic table {src.name}", hint=src.hint)
        own = src.panel_of is None
        if own and not (path.exists() and (src.name in need or (named is None and not src.diagnostic))):
            continue
        rows = src.load(FitLoad(ws, path, req.n_ref, req.selection, src.name in need, inp.notes, dict(loaded)))
        if rows is None:
            continue
        loaded[src.name] = rows
        pairs += [rows.pairs] if rows.pairs is not None else []
        if rows.references is not None:
            (refs if rows.recommend else extra).append(rows.references)
        if rows.meta is not None:
            inp.meta[src.name] = rows.meta
    inp.synthetic = pd.concat(pairs, ignore_index=True) if pairs else None
    inp.references = pd.concat(refs, ignore_index=True) if refs else None
    inp.expert_k = pd.concat(extra, ignore_index=True) if extra else None


def _agents(req: FitRequest, configs: list[str]) -> tuple[pd.DataFrame | None, list[str]]:
    """The panels' rows the agents-only configurations need, and the configurations (by default a default
    agents configuration joins when its source's own configuration is fitted and its panel has rows). Raises
    TableError when a named one has none."""
    if req.workspace is None:
        return None, configs
    ws = Workspace.at(req.workspace)
    every = fit_configs()
    named = [every[c] for c in configs if every[c].agents]
    wanted = named + [c for c in every.values() if req.synthetic is None and c.agents and c.default and c not in named]
    frames = {}
    for cfg in wanted:
        try:
            rows = cfg.rows(ws, req.n_ref, req.selection)
        except TableError as exc:
            if cfg in named or exc.field != "selection":
                raise
            rows = None  # by default the agents join only where they have the selection asked for
        if rows is not None and len(rows):
            frames.setdefault(cfg.sources[0], rows)
    if req.synthetic is None:
        configs = configs + [
            c.name for c in wanted if c not in named and c.sources[0] in frames and c.sources[0] in configs
        ]
    for cfg in named:
        if cfg.sources[0] not in frames:
            raise TableError(
                f"configuration {cfg.name} needs agent rows, but {ws.synthetic_csv(cfg.sources[0])} has none",
                file=ws.synthetic_csv(cfg.sources[0]),
                field="exemplars",
                hint="psp generate --synthetic SOURCE --agents-per-map A",
            )
    agents = pd.concat([frames[s] for s in tables() if s in frames], ignore_index=True) if frames else None
    return agents, configs


def print_notes(result: FitResult) -> None:
    """The result's notes on stderr (the command's warnings)."""
    for note in result.notes:
        print(note, file=sys.stderr)
