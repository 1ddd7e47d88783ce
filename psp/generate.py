"""Synthetic scores for a workspace's grid: Robo-Saber (K) rollouts of the trained player model, or the
world's oracle.

K: every pair of the requested grids (N = the paper split's test pairs, R = its train pairs) under every
requested variant is a rollout job. Jobs run in resumable shards under ``WS/synthetic/K.runs/<plan>/``; the
rows of finished runs are merged into ``WS/synthetic/K.csv`` (a row's key is its pair and variant, so rows of
several N_ref values sit side by side and a rerun replaces, never duplicates). The model must have been trained
on this world and this split (the checkpoint's recorded identity is checked), and K.csv is remade from scratch
when the checkpoint changes. Panels of main players may join the grid on every map of it: population agents
(``agents_per_map``, rows flagged ``exemplars = agent``) and the expert reference players of the paper's P plan
(``experts``, flagged ``expert``; psp.agents), each recorded in ``WS/synthetic/K.json``.

oracle (world only): each pair replayed by the world's own motion model with the true player's traits and
fresh draws — what a perfect player model would give; a diagnostic, never a result. Its shards of whole
TorchSaber batches run on the executor like K's, under ``WS/synthetic/oracle.runs/<plan>/``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from generator.errors import ModelError, TableError, WorkspaceError
from generator.executor import Backend, run_jobs
from generator.io import file_digest, remove_leftovers, write_csv_atomic, write_json_atomic, write_npz_atomic
from generator.model.train import load_model
from generator.rollout.grid import (
    JOB_COLUMNS,
    ROW_COLUMNS,
    JobMaker,
    Variant,
    elite_players,
    plan,
    plan_record,
    run_plan,
    shard_path,
)
from generator.rollout.rollout import RolloutConfig
from generator.rollout.selection import PREDICTION_SELECTIONS, prediction_selection
from generator.world import WorldReader, oracle_blocks, oracle_scores
from generator.world.builder import WORLD_VERSION
from generator.world.oracle import BATCH, ORACLE_STREAM
from psp.agents import AGENT, EXPERT, EXPERT_SHARE, agent_pairs, agent_panel, expert_panel, grid_maps, panel_record
from psp.donor import ModelHome, donor_identity, model_home, record_link, workspace_maps
from psp.playermodel import load_or_build_cache, open_source
from psp.splits import read_split, split_fingerprint
from psp.workspace import Workspace

GRIDS = ("N", "R")
ORACLE_COLUMNS = ["player_id", "map_id", "score", "source", "seed"]


@dataclass(frozen=True)
class GenerateRequest:
    source: str = "K"                       # "K" or "oracle"
    grid: tuple[str, ...] = GRIDS
    n_ref: tuple[int, ...] = (5,)
    n_traj: tuple[int, ...] = (32,)
    selection: tuple[str, ...] = ("skill",) # how each chunk's candidate is kept (generator.rollout.selection)
    argmax: bool = False                    # also the argmax variant (per n_ref)
    elite: bool = False                     # also one elite-exemplar job per N map (the paper's Q1)
    seed: int = 0
    device: str = "cpu"
    shard_size: int = 48
    trajectories: bool = True               # keep the chosen keyframes of every job in its shard
    preset: str | None = None               # the checkpoint's preset must be this one, when given
    max_jobs: int | None = None             # stop after this many jobs of the plan (a partial run; resumable)
    agents_per_map: int = 0                 # also a panel of this many population agents on every grid map
    experts: int = 0                        # also this many expert reference players on every grid map (the
                                            # paper's P plan: psp generate --synthetic P --from K tracks them)
    backend: str = "local"                  # generator.executor: local processes or a Ray cluster
    workers: int = 1                        # local processes (1 = this one), or the local Ray instance's CPUs
    address: str | None = None              # a running Ray cluster (host:port, ray://host:port or auto)
    generator: str | None = None            # a donor workspace whose player model and panel play this one's
                                            # maps (psp.donor; default: the manifest's link, else this one)

    def executor(self):
        """The executor Backend (one GPU per Ray task when the rollouts run on CUDA)."""
        backend = Backend(self.backend, workers=self.workers, address=self.address)
        return backend.on_device(self.device.startswith("cuda"))


def grid_split(ws: Workspace):
    """The paper split the grid is made of; it must exist (it is what the model was trained against)."""
    d = ws.splits_dir / "paper"
    if not (d / "split.json").exists():
        raise WorkspaceError("no paper split: the grid's pairs (N, R) are not defined", file=d / "split.json",
                             hint="run `psp fit --workspace WS` (or `psp train-generator`) first")
    try:
        split = read_split(d)
    except (OSError, ValueError, KeyError, TableError) as exc:
        raise WorkspaceError(f"unreadable split ({exc})", file=d / "split.json") from None
    if split.name != "paper" or split.main is None:
        raise WorkspaceError(f"split is {split.name!r} without main rows, not the paper split", file=d / "split.json",
                             field="name")
    return split


def grid_pairs(split, grid: tuple[str, ...]) -> pd.DataFrame:
    parts = {"N": split.test, "R": split.train}
    bad = [g for g in grid if g not in parts]
    if bad or not grid:
        raise TableError(f"unknown grid {','.join(bad) or '(empty)'}; expected N, R or N,R", field="--grid")
    pairs = pd.concat([parts[g][["player_id", "map_id"]].assign(grid=g) for g in grid], ignore_index=True)
    return pairs.drop_duplicates(["player_id", "map_id"]).reset_index(drop=True)


def _load_model(ws: Workspace, split, req: GenerateRequest):
    ck = ws.generator_paths().checkpoint
    if not ck.exists():
        raise ModelError("no trained player model", file=ck, hint="train one: psp train-generator --workspace WS")
    source, reader = open_source(ws)
    identity = {**source.identity(), "split": split_fingerprint(split)}
    model, state = load_model(ck, identity=identity, preset=req.preset, device=req.device)
    cache, _ = load_or_build_cache(ws, source, split, identity, model.cfg.stride, 1, False)
    return model, state, cache, reader


def load_generator(ws: Workspace, req: GenerateRequest = GenerateRequest(), home: ModelHome | None = None):
    """(split, model, cache, reader, checkpoint digest) of the player model that plays ``ws`` — its own, checked
    against its world and paper split, or a donor's (``home``: psp.donor.model_home), checked against the donor's
    own — for rollouts outside the grid (psp.coldstart, psp.playtest)."""
    src = (home or ModelHome(ws)).ws
    split = grid_split(src)
    model, _, cache, reader = _load_model(src, split, req)
    return split, model, cache, reader, file_digest(src.generator_paths().checkpoint)


def job_maker(cache, model, reader):
    """The JobMaker of a workspace's cache and model, with maps and player heights from its reader."""
    heights = dict(zip(reader.players["player_id"].astype(str), reader.players["height"].astype(float)))
    return JobMaker(cache, model, reader.beatmap, heights)


def _variants(req: GenerateRequest):
    if any(n < 0 for n in req.n_ref):
        raise TableError("--n-ref values must be ≥ 0", field="--n-ref")
    if any(n < 1 for n in req.n_traj):
        raise TableError("--n-traj values must be ≥ 1", field="--n-traj")
    bad = [x for x in req.selection if x not in PREDICTION_SELECTIONS]
    if bad or not req.selection:
        raise TableError(f"unknown selection {','.join(bad) or '(empty)'}; expected best, skill or best,skill "
                         "(argmax: --argmax)", field="--selection")
    out = [Variant(r, t, sel) for sel in req.selection for r in req.n_ref for t in req.n_traj]
    if req.argmax:
        out += [Variant(r, 1, "argmax") for r in req.n_ref]
    return out


def _elite_jobs(cache, split, req: GenerateRequest, seed: int) -> pd.DataFrame:
    """One (elite player, N map) pair per N map: an elite player (top 5 % by mean train score) per map."""
    elite = elite_players(cache)
    if not len(elite):
        raise ModelError("no elite players: no player has 6 or more training plays", field="--elite")
    maps = sorted(split.test["map_id"].astype(str).unique())
    rng = np.random.default_rng([int(seed), 17])
    pairs = pd.DataFrame({"player_id": cache.player_ids[rng.choice(elite, len(maps))], "map_id": maps})
    return plan(pairs, [Variant(max(req.n_ref), max(req.n_traj), "best", "elite")], seed)


def plan_jobs(ws: Workspace, req: GenerateRequest, split, cache) -> pd.DataFrame:
    jobs = plan(grid_pairs(split, req.grid), _variants(req), req.seed)
    if req.elite:
        jobs = pd.concat([jobs, _elite_jobs(cache, split, req, req.seed)], ignore_index=True)
    if req.agents_per_map:
        panel = agent_panel(split, req.agents_per_map, req.seed)
        jobs = pd.concat([jobs, _panel_jobs(split, req, panel, AGENT)], ignore_index=True)
    if req.experts:
        panel = expert_panel(split, req.experts, req.seed)
        jobs = pd.concat([jobs, _panel_jobs(split, req, panel, EXPERT)], ignore_index=True)
    return jobs


def _panel_jobs(split, req: GenerateRequest, panel: pd.DataFrame, flag: str) -> pd.DataFrame:
    """A panel's jobs on every grid map, with the largest requested n_ref and n_traj and the predictions'
    selection among the requested ones, flagged ``exemplars = flag`` (psp.agents: population agents or the
    expert reference players)."""
    variant = Variant(max(req.n_ref), max(req.n_traj), prediction_selection(req.selection) or "best", flag)
    return plan(agent_pairs(panel, grid_maps(split, req.grid)), [variant], req.seed)


def _read_k(ws: Workspace, model_digest: str) -> pd.DataFrame | None:
    """K.csv's rows if they were made by the model of ``model_digest`` (else None: they are stale)."""
    import json

    path, meta_path = ws.synthetic_csv("K"), ws.synthetic_meta("K")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    if not path.exists() or meta.get("model") != model_digest:
        return None
    return pd.read_csv(path, dtype={"player_id": str, "map_id": str, "selection": str, "exemplars": str})


def _missing_mask(ws: Workspace, jobs: pd.DataFrame, model_digest: str) -> np.ndarray:
    """Which jobs' rows K.csv (of this model) does not hold yet (True: still to make)."""
    old = _read_k(ws, model_digest)
    if old is None or not len(old):
        return np.ones(len(jobs), bool)
    have = pd.MultiIndex.from_frame(old[JOB_COLUMNS])
    return ~pd.MultiIndex.from_frame(jobs[JOB_COLUMNS]).isin(have)


def check_k_split(ws: Workspace, split, source: str = "K") -> None:
    """Refuse K (or P) rows generated for another paper split than ``split`` (their N and R are other pairs,
    their panels may hold this split's held-out players, and the model behind them may have trained on this
    split's test maps)."""
    import json

    meta_path = ws.synthetic_meta(source)
    if not meta_path.exists():
        return
    made_for = json.loads(meta_path.read_text()).get("split")
    if made_for is not None and made_for != split_fingerprint(split):
        raise TableError(f"{source}.csv was generated for another paper split (fingerprint {made_for}, this split "
                         f"{split_fingerprint(split)})", file=ws.synthetic_csv(source), field="split",
                         hint="fit with the split's original arguments, or retrain and regenerate for this split")


def _merge(ws: Workspace, rows: pd.DataFrame, model_digest: str, run: str, split: str | None,
           extra: dict | None = None) -> tuple[pd.DataFrame, bool]:
    """K.csv's rows after adding ``rows`` (same key → replaced); remade when the model differs. ``extra``: more
    keys of K.json (a donor run's ``generator`` and ``agents``)."""
    import json

    path, meta_path = ws.synthetic_csv("K"), ws.synthetic_meta("K")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    old = _read_k(ws, model_digest)
    remade = path.exists() and old is None
    new = rows[ROW_COLUMNS].copy()
    merged = new if old is None else pd.concat([old[ROW_COLUMNS], new], ignore_index=True)
    merged = merged.drop_duplicates(JOB_COLUMNS, keep="last")
    merged = merged.sort_values(["exemplars", "selection", "n_traj", "n_ref", "map_id", "player_id"],
                                kind="stable").reset_index(drop=True)
    runs = sorted(set(meta.get("runs", []) if old is not None else []) | {run})
    write_csv_atomic(path, merged)
    kept = {k: meta[k] for k in ("agents", "experts", "generator") if old is not None and k in meta}   # kept rows'
    write_json_atomic(meta_path, {"model": model_digest, "split": split, "runs": runs, "rows": int(len(merged)),
                                  **kept, **(extra or {})})
    return merged, remade


def generate_k(ws: Workspace, req: GenerateRequest, progress: bool = True) -> dict:
    """Roll out the requested grid and variants; merge the rows into WS/synthetic/K.csv. Resumable. With a donor
    (``req.generator`` or the manifest's link) only the donor's agent panel plays, on every map of ws."""
    import torch

    if req.device.startswith("cuda") and not torch.cuda.is_available():
        raise ModelError("--device cuda, but no CUDA device is available", field="--device")
    home = model_home(ws, req.generator)
    if home.donor:
        return generate_donor_k(ws, home, req, progress)
    req.executor().preflight()          # a backend that cannot run fails before anything is written
    t0 = time.perf_counter()
    split = grid_split(ws)
    model, _, cache, reader = _load_model(ws, split, req)
    model_digest = file_digest(ws.generator_paths().checkpoint)
    planned = plan_jobs(ws, req, split, cache)
    res = _run_k(ws, planned, model, job_maker(cache, model, reader), model_digest, req, progress,
                 split_fingerprint(split))
    if res["jobs"] or res["already_made"]:
        _record_agents(ws, "K", split, req)     # rows made now, or there already: their panels are this request's
    return {**res, "seconds": round(time.perf_counter() - t0, 1)}


def _run_k(ws: Workspace, planned: pd.DataFrame, model, maker, model_digest: str, req: GenerateRequest,
           progress: bool, split_key: str | None, rename=None, meta: dict | None = None) -> dict:
    """The jobs of ``planned`` K.csv does not hold yet, run in resumable shards, merged into K.csv. ``rename``
    maps a job's player id to its rows' (a donor's panel: psp.donor.ModelHome.row_id); ``meta``: more keys of
    K.json."""
    from tqdm.auto import tqdm

    rename = rename or str
    named = planned.assign(player_id=planned["player_id"].map(rename))
    keep = _missing_mask(ws, named, model_digest)
    jobs = planned[keep].reset_index(drop=True)
    already_made = int(len(planned) - len(jobs))
    if req.max_jobs is not None:
        jobs = jobs.iloc[:max(0, int(req.max_jobs))]
    if not len(jobs):
        held = _read_k(ws, model_digest)
        return {"source": "K", "jobs": 0, "already_made": already_made,
                "rows": 0 if held is None else int(len(held)), "run": None, "remade": False,
                "output": str(ws.synthetic_csv("K")), "summary": []}
    record = plan_record(jobs, _base(), req.shard_size, {"checkpoint": model_digest, "preset": model.cfg.preset})
    run_dir = ws.synthetic_runs("K") / record["digest"]
    run_dir.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "plan.json").exists():
        write_csv_atomic(run_dir / "jobs.csv", jobs)
        write_json_atomic(run_dir / "plan.json", record)
    bar = tqdm(total=len(jobs), desc="rollouts", unit="job", disable=not progress)

    def tick(done, total, seconds):
        bar.update(done - bar.n)

    rows = run_plan(model, jobs, maker, run_dir, base=_base(), shard_size=req.shard_size, device=req.device,
                    keep_trajectories=req.trajectories, progress=tick, backend=req.executor())
    bar.close()
    rows = rows.assign(player_id=rows["player_id"].map(rename))
    merged, remade = _merge(ws, rows, model_digest, record["digest"], split_key, meta)
    return {"source": "K", "jobs": int(len(jobs)), "already_made": already_made, "rows": int(len(merged)),
            "run": str(run_dir), "remade": remade, "output": str(ws.synthetic_csv("K")), "summary": _summary(rows)}


def generate_donor_k(ws: Workspace, home: ModelHome, req: GenerateRequest, progress: bool = True) -> dict:
    """The donor's agent panel (psp.agents.agent_panel of the donor's paper split, ``req.agents_per_map``
    agents) on every map of ws, rolled out by the donor's checkpoint — checked against the donor's own world and
    split, not ws's (ws has no plays it could have been trained on); rows flagged ``exemplars = agent`` with ids
    ``donor:<id>``; K.json and ws's manifest record the donor (psp.donor)."""
    bad = [f for f, on in (("--elite", req.elite), ("--experts", req.experts), ("--argmax", req.argmax)) if on]
    if bad:
        raise TableError(f"{bad[0]} needs the workspace's own players' exemplars; a donor's model plays only its "
                         "agent panel here", field=bad[0], hint="psp generate --generator WS --agents-per-map A")
    if req.agents_per_map < 1:
        raise TableError("a donor's player model plays its agent panel on this workspace's maps: give "
                         "--agents-per-map A (A >= 1)", field="--agents-per-map",
                         hint="the workspace's players have no exemplars in the donor, so no own-player rows exist")
    req.executor().preflight()
    t0 = time.perf_counter()
    donor_split = grid_split(home.ws)
    model, state, cache, reader = _load_model(home.ws, donor_split, req)
    digest = file_digest(home.ws.generator_paths().checkpoint)
    maps, beatmap = workspace_maps(ws)
    if not maps:
        raise WorkspaceError("the workspace holds no maps for the panel to play", file=ws.root)
    panel = agent_panel(donor_split, req.agents_per_map, req.seed)
    variant = Variant(max(req.n_ref), max(req.n_traj), prediction_selection(req.selection) or "best", AGENT)
    _variants(req)                                  # the requested variants are checked as for the grid
    planned = plan(agent_pairs(panel, maps), [variant], req.seed)
    heights = dict(zip(reader.players["player_id"].astype(str), reader.players["height"].astype(float)))
    link = donor_identity(home, state.get("identity", {}))
    record = panel_record(panel.assign(player_id=panel["player_id"].map(home.row_id)), req.seed)
    meta = {"generator": link, "agents": {**record, "donor_players": panel["player_id"].astype(str).tolist()}}
    res = _run_k(ws, planned, model, JobMaker(cache, model, beatmap, heights), digest, req, progress, None,
                 rename=home.row_id, meta=meta)
    if res["jobs"] or res["already_made"]:
        _keep_meta(ws, meta)
    linked = record_link(ws, link)
    return {**res, "seconds": round(time.perf_counter() - t0, 1), "donor": link, "maps": len(maps),
            "agents": int(len(panel)), "linked": linked}


def _keep_meta(ws: Workspace, meta: dict) -> None:
    import json

    path = ws.synthetic_meta("K")
    old = json.loads(path.read_text()) if path.exists() else {}
    if any(old.get(k) != v for k, v in meta.items()):
        write_json_atomic(path, {**old, **meta})


def _base():
    return RolloutConfig()


def _summary(rows: pd.DataFrame) -> list[dict]:
    keys = ["exemplars", "selection", "n_traj", "n_ref"]
    g = rows.groupby(keys)["score"].agg(["count", "mean"]).reset_index()
    return [{k: (v.item() if hasattr(v, "item") else v) for k, v in r.items()} for r in g.to_dict("records")]


def generate_oracle(ws: Workspace, req: GenerateRequest, progress: bool = True) -> dict:
    """The world's own motion model replaying every grid pair with fresh draws → WS/synthetic/oracle.csv.

    The unique pairs are cut into shards of whole TorchSaber batches (``oracle_blocks``) under
    WS/synthetic/oracle.runs/<plan>/; each shard is an executor job that writes its scores atomically, a rerun
    skips the shards that exist, and the rows are the same bits whatever the backend, workers or order."""
    from tqdm.auto import tqdm

    req.executor().preflight()          # a backend that cannot run fails before anything is written
    t0 = time.perf_counter()
    split = grid_split(ws)
    pairs = grid_pairs(split, req.grid)
    if not ws.plays_dir.is_dir():
        raise WorkspaceError("the oracle needs the synthetic world", file=ws.world, hint="psp world --out WS")
    reader = WorldReader.open(ws.world_paths())
    columns = ORACLE_COLUMNS
    if req.agents_per_map:
        agents = agent_pairs(agent_panel(split, req.agents_per_map, req.seed), grid_maps(split, req.grid))
        pairs = pd.concat([pairs.assign(exemplars="own"), agents.assign(exemplars=AGENT)], ignore_index=True)
        columns = ORACLE_COLUMNS + ["exemplars"]
    plan = oracle_blocks(reader, pairs)
    run_dir = _oracle_run_dir(ws, plan, req)
    run_dir.mkdir(parents=True, exist_ok=True)
    shards = oracle_shards(plan["block"].to_numpy(), req.shard_size)
    todo = [(k, plan.iloc[a:b][["player_id", "map_id"]], _shard_file(run_dir, k))
            for k, (a, b) in enumerate(shards) if not _shard_file(run_dir, k).exists()]
    remove_leftovers(run_dir)           # no writer is live yet: temporaries are a killed worker's
    context = OracleContext(ws.world_paths(), req.seed, req.device)
    with tqdm(total=len(plan), initial=len(plan) - sum(len(j[1]) for j in todo), desc="oracle", unit="pair",
              disable=not progress) as bar:
        run_jobs(oracle_shard, context, todo, req.executor(), on_done=lambda _i, n: bar.update(n))
    remove_leftovers(run_dir)
    scores = _read_oracle_shards(run_dir, shards)
    at = pd.MultiIndex.from_frame(plan[["player_id", "map_id"]]).get_indexer(
        pd.MultiIndex.from_arrays([pairs["player_id"].astype(str), pairs["map_id"].astype(str)]))
    rows = pd.DataFrame({"player_id": pairs["player_id"].astype(str).to_numpy(),
                         "map_id": pairs["map_id"].astype(str).to_numpy(),
                         "score": scores[at], "source": "oracle", "seed": int(req.seed)})
    if "exemplars" in pairs.columns:
        rows["exemplars"] = pairs["exemplars"].to_numpy()
    write_csv_atomic(ws.synthetic_csv("oracle"), rows[columns])
    _record_agents(ws, "oracle", split, req)
    return {"source": "oracle", "jobs": int(len(pairs)), "rows": int(len(rows)), "remade": False,
            "shards_run": len(todo), "run": str(run_dir),
            "seconds": round(time.perf_counter() - t0, 1), "output": str(ws.synthetic_csv("oracle")),
            "summary": [{"count": int(len(rows)), "mean": float(rows["score"].mean())}]}


@dataclass(frozen=True)
class OracleContext:
    """What every oracle shard reads: the world (each task opens it, so Ray workers need the shared file
    system), the seed of the fresh draws and TorchSaber's device."""
    world: object                           # generator.world.WorldPaths
    seed: int
    device: str


def oracle_shards(blocks: np.ndarray, shard_size: int) -> list[tuple[int, int]]:
    """Row ranges of the plan: consecutive whole blocks, each shard closed once it holds ``shard_size`` pairs
    or more (so a shard never splits a TorchSaber batch and the scores keep their one-call bits)."""
    starts = np.r_[0, np.nonzero(np.diff(blocks))[0] + 1] if len(blocks) else np.zeros(0, int)
    ends = np.r_[starts[1:], len(blocks)]
    out, a = [], 0
    for end in ends:
        if end - a >= shard_size:
            out.append((a, int(end)))
            a = int(end)
    if a < len(blocks):
        out.append((a, len(blocks)))
    return out


def oracle_shard(ctx: OracleContext, job) -> int:
    """One shard (an executor job): score its pairs, write ``score`` atomically; returns its pair count."""
    _k, part, path = job
    res = oracle_scores(WorldReader.open(ctx.world), part, ctx.seed, device=ctx.device)
    write_npz_atomic(path, {"score": res["score"].to_numpy(np.float64)})
    return len(part)


def _shard_file(run_dir, k: int):
    return shard_path(run_dir, k)


def _oracle_run_dir(ws: Workspace, plan: pd.DataFrame, req: GenerateRequest):
    """The run folder of a plan: named by its pairs, seed, shard size, device, the world's manifest and the
    oracle's stream, so shards of another world or seed are never resumed."""
    import hashlib
    import json

    key = json.dumps({"pairs": plan.to_csv(index=False), "seed": int(req.seed), "shard_size": int(req.shard_size),
                      "device": req.device, "world": file_digest(ws.world_paths().manifest),
                      "world_version": WORLD_VERSION, "stream": ORACLE_STREAM, "batch": BATCH}, sort_keys=True)
    return ws.synthetic_runs("oracle") / hashlib.sha1(key.encode()).hexdigest()[:12]


def _read_oracle_shards(run_dir, shards: list[tuple[int, int]]) -> np.ndarray:
    """The plan's scores from its shards; a shard of the wrong length is a WorkspaceError naming it."""
    out = np.zeros(shards[-1][1] if shards else 0)
    for k, (a, b) in enumerate(shards):
        path = _shard_file(run_dir, k)
        with np.load(path) as z:
            got = z["score"]
        if len(got) != b - a:
            raise WorkspaceError(f"oracle shard holds {len(got)} scores, its plan {b - a}", file=path,
                                 hint="delete the shard and rerun psp generate --synthetic oracle")
        out[a:b] = got
    return out


def _record_agents(ws: Workspace, source: str, split, req: GenerateRequest) -> None:
    """Keep the panel of a run with agents in WS/synthetic/<source>.json under ``agents`` (the latest panel:
    psp fit and psp recommend --maps use its players' rows), and a K run's expert panel under ``experts``
    (what psp generate --synthetic P --from K tracks)."""
    import json

    meta_path = ws.synthetic_meta(source)
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    if req.experts and source == "K":
        meta["experts"] = {**panel_record(expert_panel(split, req.experts, req.seed), req.seed),
                           "share": EXPERT_SHARE}
        write_json_atomic(meta_path, meta)
    if not req.agents_per_map:
        if source == "oracle" and meta.pop("agents", None) is not None:   # oracle.csv was rewritten without
            write_json_atomic(meta_path, meta)
        return
    meta["agents"] = panel_record(agent_panel(split, req.agents_per_map, req.seed), req.seed)
    write_json_atomic(meta_path, meta)


def generate(ws: Workspace, req: GenerateRequest, progress: bool = True) -> dict:
    if not ws.root.is_dir():
        raise WorkspaceError("workspace folder not found", file=ws.root, hint="build one with `psp world --out WS`")
    if req.experts and req.source != "K":
        raise TableError(f"--experts plays the expert reference players' K rollouts, not {req.source} rows",
                         field="--experts", hint="psp generate --synthetic K --experts 3, then --synthetic P --from K")
    if req.generator is not None and req.source != "K":
        raise TableError(f"--generator plays a donor's agent panel (K rows), not {req.source} rows",
                         field="--generator")
    if req.source == "K":
        return generate_k(ws, req, progress)
    if req.source == "oracle":
        return generate_oracle(ws, req, progress)
    raise TableError(f"unknown synthetic source {req.source!r}; expected K or oracle", field="--synthetic",
                     hint="P (physics-tracked) rows: psp.physics_generate.generate_p")
