"""K: Robo-Saber (kinematic) rollouts of the trained player model on the grid → WS/synthetic/K.csv.

Every pair of the requested grids (N = the paper split's test pairs, R = its train pairs) under every requested
variant is a rollout job. Jobs run in resumable shards under ``WS/synthetic/K.runs/<plan>/``; the rows of
finished runs are merged into ``WS/synthetic/K.csv`` (a row's key is its pair and variant, so rows of several
N_ref values sit side by side and a rerun replaces, never duplicates). The model must have been trained on this
world and this split (the checkpoint's recorded identity is checked), and K.csv is remade from scratch when the
checkpoint changes. The panels of main players registered as panels of K (psp.sources.agents: population
agents, ``exemplars = agent``; psp.sources.experts: the expert reference players of the paper's P plan,
``expert``) join the plan on every grid map and are recorded in ``WS/synthetic/K.json``. With a donor workspace
(psp.donor) only the donor's agent panel plays, on every map of this one.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pandas as pd

from generator.errors import ModelError, TableError, WorkspaceError
from generator.io import file_digest, write_csv_atomic, write_json_atomic
from generator.rollout.grid import (
    JOB_COLUMNS,
    ROW_COLUMNS,
    SIMILAR,
    JobMaker,
    Variant,
    elite_players,
    plan,
    plan_record,
    run_plan,
)
from generator.rollout.rollout import RolloutConfig
from generator.rollout.selection import PREDICTION_SELECTIONS, prediction_selection
from psp.agents import AGENT, agent_pairs, agent_panel, panel_record
from psp.donor import ModelHome, donor_identity, model_home, record_link, workspace_maps
from psp.elite import EliteProtocol, FixedExemplarMaker, describe, q1_protocol
from psp.playermodel import grid_split, job_maker, load_player_model
from psp.sources.base import FitConfig, GenerateRequest, Source, grid_pairs, own_rows
from psp.splits import split_fingerprint
from psp.tables import load_scores
from psp.workspace import Workspace


def _variants(req: GenerateRequest):
    if any(n < 0 for n in req.n_ref):
        raise TableError("--n-ref values must be ≥ 0", field="--n-ref")
    if any(n < 1 for n in req.n_traj):
        raise TableError("--n-traj values must be ≥ 1", field="--n-traj")
    bad = [x for x in req.selection if x not in PREDICTION_SELECTIONS]
    if bad or not req.selection:
        raise TableError(
            f"unknown selection {','.join(bad) or '(empty)'}; expected best, skill or best,skill (argmax: --argmax)",
            field="--selection",
        )
    own = SIMILAR if req.exemplar_choice == "similar" else "own"  # similar rows are keyed apart from own rows
    out = [Variant(r, t, sel, own) for sel in req.selection for r in req.n_ref for t in req.n_traj]
    if req.argmax:
        out += [Variant(r, 1, "argmax", own) for r in req.n_ref]
    return out


def _elite_jobs(cache, split, req: GenerateRequest, seed: int) -> pd.DataFrame:
    """psp's extra (``--elite``): one (elite player, N map) pair per N map, an elite player (top 5 % of the
    *training* players by mean train score) drawn per map, exemplars drawn per job. The paper's protocol is
    :func:`paper_protocol` (``--elite paper``)."""
    elite = elite_players(cache)
    if not len(elite):
        raise ModelError("no elite players: no player has 6 or more training plays", field="--elite")
    maps = sorted(split.test["map_id"].astype(str).unique())
    rng = np.random.default_rng([int(seed), 17])
    pairs = pd.DataFrame({"player_id": cache.player_ids[rng.choice(elite, len(maps))], "map_id": maps})
    return plan(pairs, [Variant(max(req.n_ref), max(req.n_traj), "best", "elite")], seed)


def paper_protocol(ws: Workspace, split, req: GenerateRequest) -> EliteProtocol:
    """The paper's Q1 plan (psp.elite) of ws's human scores, map table and paper split for ``req.seed``."""
    human = load_scores(
        ws.require(ws.human_csv, "human score table", hint="build the world first: psp world --out WS")
    ).human.frame
    maps = pd.read_csv(ws.maps_csv, dtype={"map_id": str, "difficulty": str}) if ws.maps_csv.exists() else None
    return q1_protocol(human, maps, split, req.seed)


def plan_jobs(ws: Workspace, req: GenerateRequest, split, cache=None, panels=()) -> pd.DataFrame:
    """K's job table: every grid pair under every requested variant, the elite jobs (``req.elite``: psp's extra;
    ``req.elite_paper``: the paper's Q1 protocol, psp.elite), then the jobs of each panel in ``panels`` (the
    sources registered as panels of K) that the request asks for."""
    jobs = plan(grid_pairs(split, req.grid), _variants(req), req.seed)
    if req.elite:
        jobs = pd.concat([jobs, _elite_jobs(cache, split, req, req.seed)], ignore_index=True)
    if req.elite_paper:
        more = paper_protocol(ws, split, req).jobs(max(req.n_traj))
        jobs = pd.concat([jobs, more], ignore_index=True).drop_duplicates(JOB_COLUMNS, ignore_index=True)
    for panel in panels:
        more = panel.plan(ws, req, split, cache)
        if more is not None:
            jobs = pd.concat([jobs, more], ignore_index=True)
    return jobs


def _read_k(ws: Workspace, model_digest: str) -> pd.DataFrame | None:
    """K.csv's rows if they were made by the model of ``model_digest`` (else None: they are stale)."""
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


def _merge(
    ws: Workspace, rows: pd.DataFrame, model_digest: str, run: str, split: str | None, extra: dict | None = None
) -> tuple[pd.DataFrame, bool]:
    """K.csv's rows after adding ``rows`` (same key → replaced); remade when the model differs. ``extra``: more
    keys of K.json (a donor run's ``generator`` and ``agents``)."""
    path, meta_path = ws.synthetic_csv("K"), ws.synthetic_meta("K")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    old = _read_k(ws, model_digest)
    remade = path.exists() and old is None
    new = rows[ROW_COLUMNS].copy()
    merged = new if old is None else pd.concat([old[ROW_COLUMNS], new], ignore_index=True)
    merged = merged.drop_duplicates(JOB_COLUMNS, keep="last")
    merged = merged.sort_values(
        ["exemplars", "selection", "n_traj", "n_ref", "map_id", "player_id"], kind="stable"
    ).reset_index(drop=True)
    runs = sorted(set(meta.get("runs", []) if old is not None else []) | {run})
    write_csv_atomic(path, merged)
    kept_keys = ("agents", "experts", "generator", "q1_paper")  # records of the kept rows' panels and plans
    kept = {k: meta[k] for k in kept_keys if old is not None and k in meta}
    write_json_atomic(
        meta_path,
        {"model": model_digest, "split": split, "runs": runs, "rows": int(len(merged)), **kept, **(extra or {})},
    )
    return merged, remade


def generate_k(ws: Workspace, req: GenerateRequest, progress: bool = True, panels=()) -> dict:
    """Roll out the requested grid, variants and ``panels``; merge the rows into WS/synthetic/K.csv. Resumable.
    With a donor (``req.generator`` or the manifest's link) only the donor's agent panel plays, on every map of
    ws."""
    import torch

    if req.device.startswith("cuda") and not torch.cuda.is_available():
        raise ModelError("--device cuda, but no CUDA device is available", field="--device")
    home = model_home(ws, req.generator)
    if home.donor:
        return generate_donor_k(ws, home, req, progress)
    req.executor().preflight()  # a backend that cannot run fails before anything is written
    t0 = time.perf_counter()
    split = grid_split(ws)
    model, _, cache, reader = load_player_model(ws, split, req.preset, req.device)
    model_digest = file_digest(ws.generator_paths().checkpoint)
    planned = plan_jobs(ws, req, split, cache, panels)
    maker = job_maker(cache, model, reader)
    protocol = paper_protocol(ws, split, req) if req.elite_paper else None
    if protocol is not None:  # the paper's elite players keep one exemplar set on every map
        maker = FixedExemplarMaker.of(maker, protocol)
    res = _run_k(ws, planned, model, maker, model_digest, req, progress, split_fingerprint(split))
    if res["jobs"] or res["already_made"]:  # rows made now, or there already: their panels are this request's
        for panel in reversed(panels):  # the expert panel's record first, then the agents' (as K.json had them)
            if panel.record is not None:
                panel.record(ws, "K", split, req)
        if protocol is not None:
            _keep_meta(ws, {"q1_paper": protocol.record(max(req.n_traj))})
    extra = {"q1_paper": describe(protocol)} if protocol is not None else {}
    return {**res, "seconds": round(time.perf_counter() - t0, 1), **extra}


def _run_k(
    ws: Workspace,
    planned: pd.DataFrame,
    model,
    maker,
    model_digest: str,
    req: GenerateRequest,
    progress: bool,
    split_key: str | None,
    rename=None,
    meta: dict | None = None,
) -> dict:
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
        jobs = jobs.iloc[: max(0, int(req.max_jobs))]
    if not len(jobs):
        held = _read_k(ws, model_digest)
        return {
            "source": "K",
            "jobs": 0,
            "already_made": already_made,
            "rows": 0 if held is None else int(len(held)),
            "run": None,
            "remade": False,
            "output": str(ws.synthetic_csv("K")),
            "summary": [],
        }
    record = plan_record(jobs, _base(), req.shard_size, {"checkpoint": model_digest, "preset": model.cfg.preset})
    run_dir = ws.synthetic_runs("K") / record["digest"]
    run_dir.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "plan.json").exists():
        write_csv_atomic(run_dir / "jobs.csv", jobs)
        write_json_atomic(run_dir / "plan.json", record)
    bar = tqdm(total=len(jobs), desc="rollouts", unit="job", disable=not progress)

    def tick(done, total, seconds):
        bar.update(done - bar.n)

    rows = run_plan(
        model,
        jobs,
        maker,
        run_dir,
        base=_base(),
        shard_size=req.shard_size,
        device=req.device,
        keep_trajectories=req.trajectories,
        progress=tick,
        backend=req.executor(),
    )
    bar.close()
    rows = rows.assign(player_id=rows["player_id"].map(rename))
    merged, remade = _merge(ws, rows, model_digest, record["digest"], split_key, meta)
    return {
        "source": "K",
        "jobs": int(len(jobs)),
        "already_made": already_made,
        "rows": int(len(merged)),
        "run": str(run_dir),
        "remade": remade,
        "output": str(ws.synthetic_csv("K")),
        "summary": _summary(rows),
    }


def generate_donor_k(ws: Workspace, home: ModelHome, req: GenerateRequest, progress: bool = True) -> dict:
    """The donor's agent panel (psp.agents.agent_panel of the donor's paper split, ``req.agents_per_map``
    agents) on every map of ws, rolled out by the donor's checkpoint — checked against the donor's own world and
    split, not ws's (ws has no plays it could have been trained on); rows flagged ``exemplars = agent`` with ids
    ``donor:<id>``; K.json and ws's manifest record the donor (psp.donor)."""
    flags = (("--elite", req.elite or req.elite_paper), ("--experts", req.experts), ("--argmax", req.argmax))
    bad = [f for f, on in flags if on]
    if bad:
        raise TableError(
            f"{bad[0]} needs the workspace's own players' exemplars; a donor's model plays only its agent panel here",
            field=bad[0],
            hint="psp generate --generator WS --agents-per-map A",
        )
    if req.agents_per_map < 1:
        raise TableError(
            "a donor's player model plays its agent panel on this workspace's maps: give --agents-per-map A (A >= 1)",
            field="--agents-per-map",
            hint="the workspace's players have no exemplars in the donor, so no own-player rows exist",
        )
    req.executor().preflight()
    t0 = time.perf_counter()
    donor_split = grid_split(home.ws)
    model, state, cache, reader = load_player_model(home.ws, donor_split, req.preset, req.device)
    digest = file_digest(home.ws.generator_paths().checkpoint)
    maps, beatmap = workspace_maps(ws)
    if not maps:
        raise WorkspaceError("the workspace holds no maps for the panel to play", file=ws.root)
    panel = agent_panel(donor_split, req.agents_per_map, req.seed, top=req.top_agents)
    variant = Variant(max(req.n_ref), max(req.n_traj), prediction_selection(req.selection) or "best", AGENT)
    _variants(req)  # the requested variants are checked as for the grid
    planned = plan(agent_pairs(panel, maps), [variant], req.seed)
    heights = dict(zip(reader.players["player_id"].astype(str), reader.players["height"].astype(float)))
    link = donor_identity(home, state.get("identity", {}))
    record = panel_record(panel.assign(player_id=panel["player_id"].map(home.row_id)), req.seed, req.top_agents)
    meta = {"generator": link, "agents": {**record, "donor_players": panel["player_id"].astype(str).tolist()}}
    res = _run_k(
        ws,
        planned,
        model,
        JobMaker(cache, model, beatmap, heights),
        digest,
        req,
        progress,
        None,
        rename=home.row_id,
        meta=meta,
    )
    if res["jobs"] or res["already_made"]:
        _keep_meta(ws, meta)
    linked = record_link(ws, link)
    return {
        **res,
        "seconds": round(time.perf_counter() - t0, 1),
        "donor": link,
        "maps": len(maps),
        "agents": int(len(panel)),
        "linked": linked,
    }


def _keep_meta(ws: Workspace, meta: dict) -> None:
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


SOURCE = Source(
    name="K",
    plan=plan_jobs,
    generate=generate_k,
    load=lambda load: own_rows(load, "K"),
    configs=(FitConfig("K", ("K",), default=True),),
)
