"""``psp generate --synthetic P``'s library half: physics-tracked plays → WS/synthetic/P.csv.

Two plans over the paper split's grid (N ∪ R by default):

* ``paper`` (the paper's P rows): 3 expert reference players (``psp.agents.expert_panel``: drawn for a seed
  from the top 5 % of main players by mean score, with at least 6 such plays), each playing every grid map;
* ``pairs``: every grid pair is tracked as played by its own player.

Whose motion is tracked (``origin``; :func:`resolve_origin` gives the default, K when the workspace has K rows):

* ``K`` — the K rollouts' trajectories that the K runs kept: with ``paper`` the expert panel's rollouts
  (``psp generate --synthetic K --experts 3``, rows flagged ``exemplars = expert``; the panel is the one
  WS/synthetic/K.json records), with ``pairs`` each grid pair's own rollout. These are the P rows psp fit uses
  (:func:`load_p_rows`).
* ``human`` — the world's plays: a pair's stored play (pairs, R only: an N pair's stored play is the held-out
  answer's own motion), or a fresh play of a reference player by the world's own motion model (paper: they
  have not played most maps). The paper plan's rows then carry the world's true traits of the players on N's
  maps, the oracle's information: a physics diagnostic that psp fit leaves out.

Each play is tracked by the MuJoCo body (``generator.physics``) and rescored by TorchSaber. Jobs run in shards
of ``shard_size`` under ``WS/synthetic/P.runs/<plan>/`` (one process per shard, ``workers`` at a time; a
finished shard is kept, so a rerun resumes), then all rows are written to P.csv at once: P.csv holds the rows
of the latest plan, and WS/synthetic/P.json says which; each kind of plan (origin × mode) also keeps its latest rows
in ``P.runs/rows-<origin>-<mode>.csv`` (``psp.report_files.plan_rows_path``: the report's Q5 control). Beside the
tracked score and the tracking diagnostics every row carries the original (untracked) motion rescored by
TorchSaber (``orig_score``), its good cuts (``good_orig``) and how many of them the tracked motion keeps
(``good_kept``).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import TableError, WorkspaceError
from generator.executor import Backend, run_jobs
from generator.io import remove_leftovers, write_csv_atomic, write_json_atomic, write_npz_atomic
from generator.physics.body import body_xml
from generator.physics.play import track_and_score, world_plays
from generator.physics.track import TrackConfig
from generator.rollout.grid import shard_path
from generator.rollout.rollout import emitted_poses
from generator.torchsaber.types import OUTCOME_GOOD
from generator.world.scoring import score_plays
from generator.world.store import WorldReader
from psp.agents import EXPERT, REFERENCE_PLAYERS, agent_pairs, expert_panel, grid_maps
from psp.playermodel import grid_split
from psp.report_files import plan_rows_path
from psp.sources.base import check_k_split, grid_pairs
from psp.splits import split_fingerprint
from psp.tables import ScoreTable, read_table, select_synthetic, synthetic_meta
from psp.workspace import Workspace

MODES = ("paper", "pairs")
ORIGINS = ("human", "K")
K_VARIANT = ["n_ref", "n_traj", "selection", "exemplars"]
P_COLUMNS = [
    "player_id",
    "map_id",
    "score",
    "source",
    "seed",
    "origin",
    "mode",
    "hand_cm",
    "head_cm",
    "blade_deg",
    "saturated",
    "effort",
    "energy",
    "orig_score",
    "good_orig",
    "good_kept",
]
SUMMARY = ("hand_cm", "head_cm", "blade_deg", "saturated", "effort", "energy")
# The original (untracked) motion rescored by TorchSaber beside the tracked one: its score, its good cuts and how
# many of them the tracked motion cuts well too (the report's "share of good cuts kept", Q5). Shards written
# before these were recorded read as NaN.
ORIGINAL = ("orig_score", "good_orig", "good_kept")


@dataclass(frozen=True)
class PhysicsRequest:
    origin: str | None = None  # whose motion is tracked: K (the rollouts' trajectories) or human (the world's
    #                                plays); None: K when the workspace has K rows (resolve_origin)
    mode: str = "paper"
    grid: tuple[str, ...] = ("N", "R")
    seed: int = 0
    shard_size: int = 48
    workers: int = 2
    max_jobs: int | None = None
    n_ref: int = 5  # --from K: the K rows psp fit would use (select_synthetic's rule)
    backend: str = "local"  # generator.executor: local processes or a Ray cluster (shards as tasks)
    address: str | None = None  # a running Ray cluster; without it --backend ray starts a local instance

    def executor(self):
        return Backend(self.backend, workers=max(1, int(self.workers)), address=self.address)


def resolve_origin(ws: Workspace, origin: str | None) -> str:
    """``--from``'s default: K, the player model's rollouts (the paper tracks Robo-Saber's motion), when
    WS/synthetic/K.json records K runs — :func:`plan_physics` then says what the plan still lacks — else an
    error naming both ways on."""
    if origin is not None:
        return origin
    meta = ws.synthetic_meta("K")
    if meta.exists():
        return "K"
    raise WorkspaceError(
        "P tracks the K rollouts by default (the paper's P rows) and this workspace has no K rows",
        file=meta,
        field="--from",
        hint="psp generate --workspace WS --synthetic K --experts 3, then --synthetic P; or "
        "--synthetic P --from human to track the world's own plays (a diagnostic)",
    )


def plan_physics(ws: Workspace, split, req: PhysicsRequest) -> pd.DataFrame:
    """The job table: player_id, map_id, fresh (a fresh world play rather than the stored one) and, --from K,
    the K run, its job index and the K variant."""
    req = replace(req, origin=resolve_origin(ws, req.origin))
    if req.mode not in MODES:
        raise TableError(f"unknown physics plan {req.mode!r}; expected one of {', '.join(MODES)}", field="--physics")
    if req.origin not in ORIGINS:
        raise TableError(f"unknown --from {req.origin!r}; expected human or K", field="--from")
    pairs = grid_pairs(split, req.grid)
    if req.origin == "K":
        jobs = _k_jobs(ws, split, pairs, req)
    elif req.mode == "pairs":
        if "N" in req.grid:
            raise TableError(
                "--from human --physics pairs would track the N pairs' own plays, whose scores are "
                "the held-out answers: the P rows would leak them",
                field="--from",
                hint="use --from K --physics pairs, --physics paper, or --grid R",
            )
        jobs = pairs[["player_id", "map_id"]].assign(fresh=False)
    else:
        panel = expert_panel(split, REFERENCE_PLAYERS, req.seed)
        jobs = agent_pairs(panel, grid_maps(split, req.grid)).assign(fresh=True)
    jobs = jobs.sort_values(["map_id", "player_id"], kind="stable").reset_index(drop=True)
    return jobs if req.max_jobs is None else jobs.iloc[: int(req.max_jobs)]


def _k_jobs(ws: Workspace, split, pairs: pd.DataFrame, req: PhysicsRequest) -> pd.DataFrame:
    """The K rollouts to track, found in the K runs that kept their trajectories (the runs WS/synthetic/K.json
    lists, finished shards only; later runs win): with the pairs plan the grid pairs' own rollouts that psp fit
    would use; with the paper plan the rollouts of K.json's expert panel on every grid map — all of them, or a
    WorkspaceError naming what is missing."""
    meta = ws.synthetic_meta("K")
    if not meta.exists():
        raise WorkspaceError("no K rows to track", file=meta, hint="psp generate --workspace WS --synthetic K")
    check_k_split(ws, split)
    record = json.loads(meta.read_text())
    want, exemplars, seed = pairs[["player_id", "map_id"]], "own", None
    if req.mode == "paper":
        panel = record.get("experts")
        if not panel:
            raise WorkspaceError(
                "K has no expert reference players' rollouts to track (the paper's P plan)",
                file=meta,
                field="experts",
                hint="psp generate --workspace WS --synthetic K --experts 3",
            )
        players = pd.DataFrame({"player_id": [str(p) for p in panel["players"]]})
        want, exemplars, seed = agent_pairs(players, grid_maps(split, req.grid)), EXPERT, int(panel["seed"])
    found = [kept_jobs(ws.synthetic_runs("K") / run, run) for run in record.get("runs", [])]
    found = [f for f in found if f is not None and len(f)]
    if not found:
        raise WorkspaceError(
            "no K run kept its trajectories",
            file=ws.synthetic_runs("K"),
            hint="rerun psp generate --synthetic K without --no-trajectories",
        )
    rows = select_synthetic(
        pd.concat(found, ignore_index=True).assign(score=0.0, source="K"),
        n_ref=req.n_ref,
        file=meta,
        exemplars=exemplars,
    )
    if seed is not None:
        rows = rows[rows["seed"] == seed]
    rows = rows.drop_duplicates(["player_id", "map_id"], keep="last")
    rows = rows.merge(want, on=["player_id", "map_id"])
    if req.mode == "paper" and len(rows) < len(want):
        have = pd.MultiIndex.from_frame(rows[["player_id", "map_id"]])
        gap = want[~pd.MultiIndex.from_frame(want).isin(have)].iloc[0]
        raise WorkspaceError(
            f"{len(want) - len(rows)} of the {len(want)} expert rollouts (K.json's panel × the "
            f"grid's maps, n_ref {req.n_ref}) have no kept trajectory, e.g. player "
            f"{gap.player_id} on {gap.map_id}",
            file=meta,
            field="experts",
            hint=f"psp generate --workspace WS --synthetic K --experts {len(players)} --seed {seed} "
            f"--grid {','.join(req.grid)} (with trajectories)",
        )
    return rows[["player_id", "map_id", "fresh", "k_run", "k_job", "seed"] + K_VARIANT].reset_index(drop=True)


def kept_jobs(run_dir: Path, run: str) -> pd.DataFrame | None:
    """A K run's jobs whose finished shards kept their trajectories (k_run, k_job: where to find them), or
    None when the run kept none."""
    if not (run_dir / "jobs.csv").exists() or not (run_dir / "plan.json").exists() or not _keeps_trajectories(run_dir):
        return None
    jobs = pd.read_csv(
        run_dir / "jobs.csv", dtype={"player_id": str, "map_id": str, "selection": str, "exemplars": str}
    )
    size = int(json.loads((run_dir / "plan.json").read_text())["shard_size"])
    done = np.array([shard_path(run_dir, k).exists() for k in range((len(jobs) + size - 1) // size)], bool)
    jobs = jobs.assign(k_run=run, k_job=np.arange(len(jobs)), fresh=False)
    return jobs[done[jobs["k_job"].to_numpy() // size]] if len(jobs) else jobs


def _keeps_trajectories(run_dir: Path) -> bool:
    first = sorted(run_dir.glob("shard-*.npz"))[:1]
    if not first:
        return False
    with np.load(first[0]) as z:
        return "keyframes" in z.files


def _plan_dir(ws: Workspace, jobs: pd.DataFrame, req: PhysicsRequest, world: dict) -> Path:
    """The run folder of a plan: named by the jobs, seed, shard size, world, and the body and controller
    (their MJCF and settings), so shards of another body are never resumed."""
    key = json.dumps(
        {
            "jobs": jobs.to_csv(index=False),
            "seed": req.seed,
            "origin": req.origin,
            "shard_size": req.shard_size,
            "world": world,
            "body": body_xml(),
            "controller": repr(TrackConfig()),
        },
        sort_keys=True,
    )
    return ws.synthetic_runs("P") / hashlib.sha1(key.encode()).hexdigest()[:12]


def _run_shard(_context, args) -> None:
    """One shard (an executor job: single-threaded torch), written atomically. Each job opens the workspace
    itself, so the context is empty and Ray workers need only the shared file system."""
    ws_root, part, seed, path = args
    import torch

    torch.set_num_threads(1)
    ws = Workspace.at(ws_root)
    reader = WorldReader.open(ws.world_paths())
    out = {k: np.zeros(len(part)) for k in ("score",) + SUMMARY + ORIGINAL}
    bodies: dict = {}
    plays = _k_plays(ws, reader) if "k_run" in part.columns else _world_plays(reader, seed)
    for (map_id, fresh), idx in part.groupby(["map_id", "fresh"], sort=False).groups.items():
        rows = part.loc[idx]
        for pos, (poses, times, heights, bm) in zip(part.index.get_indexer(idx), plays(map_id, rows)):
            pids = rows["player_id"].astype(str).tolist()
            got = track_and_score(bm, poses, times, heights, pids, map_id, bodies)
            for g, original in zip(got, _originals(bm, poses, times, heights, pids, map_id, got)):
                g.update(original)
            for k in out:
                out[k][pos : pos + len(got)] = [g[k] for g in got]
    write_npz_atomic(path, {"job": part["job"].to_numpy(np.int64), **out})


def _originals(bm, poses, times, heights, pids, map_id: str, tracked: list[dict]) -> list[dict]:
    """Per play, the untracked motion rescored by TorchSaber: its score, its good cuts, and how many of those the
    tracked motion (``tracked``: track_and_score's rows, with per-note ``outcome``) cuts well too."""
    before = score_plays(bm, np.asarray(poses), times, np.asarray(heights, np.float64), list(pids), map_id)
    out = []
    for b, g in zip(before, tracked):
        was, now = np.asarray(b.outcome) == OUTCOME_GOOD, np.asarray(g["outcome"]) == OUTCOME_GOOD
        out.append({"orig_score": float(b.score), "good_orig": float(was.sum()), "good_kept": float((was & now).sum())})
    return out


def _world_plays(reader, seed: int):
    """rows of one map → one batch of the rows' world plays (stored, or fresh for ``fresh`` rows)."""

    def plays(map_id: str, rows: pd.DataFrame):
        fresh = bool(rows["fresh"].iloc[0])
        yield world_plays(reader, map_id, rows["player_id"].astype(str).tolist(), seed if fresh else None)

    return plays


def _k_plays(ws: Workspace, reader):
    """rows of one map → each row's K trajectory alone, remade from the keyframes its K shard kept."""
    cfg = json.loads(ws.generator_paths().config.read_text())["model"]
    chunk, stride = int(cfg["chunk"]), int(cfg["stride"])
    heights = dict(zip(reader.players["player_id"].astype(str), reader.players["height"].astype(float)))

    def plays(map_id: str, rows: pd.DataFrame):
        bm = reader.beatmap(map_id)
        for r in rows.itertuples():
            d = ws.synthetic_runs("K") / r.k_run
            size = int(json.loads((d / "plan.json").read_text())["shard_size"])
            with np.load(shard_path(d, int(r.k_job) // size)) as z:
                i = int(np.nonzero(z["job"] == int(r.k_job))[0][0])
                kf, start = z["keyframes"][z["kf_off"][i] : z["kf_off"][i + 1]], z["start"][i]
            h = heights[str(r.player_id)]
            poses = emitted_poses(start, kf, chunk, stride, h)
            yield poses[None], np.arange(len(poses)) / 60.0, np.array([h]), bm

    return plays


def generate_p(ws: Workspace, req: PhysicsRequest, progress: bool = True) -> dict:
    """Track the plan's plays (resuming finished shards) and write WS/synthetic/P.csv."""
    t0 = time.perf_counter()
    req = replace(req, origin=resolve_origin(ws, req.origin))
    req.executor().preflight()  # a backend that cannot run fails before anything is written
    if not ws.plays_dir.is_dir():
        raise WorkspaceError(
            "P needs the synthetic world (its maps, players and plays)", file=ws.world, hint="psp world --out WS"
        )
    split = grid_split(ws)
    reader = WorldReader.open(ws.world_paths())
    jobs = plan_physics(ws, split, req).assign(job=lambda d: np.arange(len(d)))
    out_dir = _plan_dir(ws, jobs, req, {"seed": int(reader.seed), "maps": len(reader.maps)})
    out_dir.mkdir(parents=True, exist_ok=True)
    n_shards = (len(jobs) + req.shard_size - 1) // req.shard_size
    todo = [
        (str(ws.root), jobs.iloc[k * req.shard_size : (k + 1) * req.shard_size], req.seed, shard_path(out_dir, k))
        for k in range(n_shards)
        if not shard_path(out_dir, k).exists()
    ]
    finished = iter(range(1, len(todo) + 1))

    def report(_i, _result) -> None:
        if progress:
            print(f"P: shard {next(finished)}/{len(todo)} ({time.perf_counter() - t0:.0f} s)", flush=True)

    run_jobs(_run_shard, None, todo, req.executor(), on_done=report)
    remove_leftovers(out_dir)  # no writer is live now: temporaries are a killed worker's
    rows = _read_rows(out_dir, jobs, n_shards, req)
    table = rows[P_COLUMNS + (K_VARIANT if req.origin == "K" else [])]
    write_csv_atomic(ws.synthetic_csv("P"), table)
    # kept when another plan's rows replace P.csv: the report's control of K → P (Q5) reads the --from human rows
    write_csv_atomic(plan_rows_path(ws, req.origin, req.mode), table)
    write_json_atomic(
        ws.synthetic_meta("P"),
        {
            "run": out_dir.name,
            "mode": req.mode,
            "origin": req.origin,
            "seed": req.seed,
            "rows": int(len(rows)),
            "players": sorted(rows["player_id"].unique().tolist()) if req.mode == "paper" else None,
            "used_by_fit": _used(req),
            "split": split_fingerprint(split),
        },
    )
    return {
        "source": "P",
        "jobs": int(len(jobs)),
        "rows": int(len(rows)),
        "shards_run": len(todo),
        "seconds": round(time.perf_counter() - t0, 1),
        "output": str(ws.synthetic_csv("P")),
        "summary": [
            {
                "count": int(len(rows)),
                "mean": float(rows["score"].mean()) if len(rows) else None,
                "hand_cm": float(rows["hand_cm"].mean()) if len(rows) else None,
            }
        ],
    }


def _used(req: PhysicsRequest) -> str:
    """How psp fit uses a plan's rows (:func:`load_p_rows`), in words for P.json."""
    if req.mode == "pairs":
        return "as the grid pairs' own P rows (like K's)"
    if req.origin == "K":
        return "as reference rows: the expert panel on every map of N ∪ R (never a test pair itself)"
    return "not at all: fresh world plays of the reference players carry the world's true traits (a diagnostic)"


def _read_rows(out_dir: Path, jobs: pd.DataFrame, n_shards: int, req: PhysicsRequest) -> pd.DataFrame:
    parts = []
    for k in range(n_shards):
        with np.load(shard_path(out_dir, k)) as z:
            parts.append(
                pd.DataFrame(
                    {
                        key: z[key] if key in z.files else np.full(len(z["job"]), np.nan)
                        for key in ("job", "score") + SUMMARY + ORIGINAL
                    }
                )
            )
    res = pd.concat(parts, ignore_index=True)
    keep = ["player_id", "map_id"] + (["seed"] + K_VARIANT if req.origin == "K" else [])
    rows = jobs.set_index("job").loc[res["job"], keep].reset_index(drop=True)
    for key in ("score",) + SUMMARY + ORIGINAL:
        rows[key] = res[key].to_numpy()
    rows = rows.assign(source="P", origin=req.origin, mode=req.mode)
    return rows if req.origin == "K" else rows.assign(seed=int(req.seed))


@dataclass(frozen=True)
class PRows:
    """P.csv's rows as psp fit uses them (the selected variant, validated, one row per player and map):

    * ``pairs`` — rows of grid pairs by their own players (the pairs plan, or a table without a ``mode``
      column); they join a configuration like K's rows, on the pairs of N ∪ R;
    * ``references`` — the paper plan tracked from K: the expert reference players on every grid map; they
      join through :func:`psp.agents.agent_training_rows` (the maps of N ∪ R, never a test pair itself);
    * ``left_out`` — how many rows of the paper plan tracked fresh world plays (``--from human``) were left
      out: the world's own motion model with the players' true traits, the oracle's information.
    """

    pairs: pd.DataFrame | None
    references: pd.DataFrame | None
    left_out: int

    def info(self) -> dict:
        """What metrics.json records about the P rows a fit used."""
        used = [f for f in (self.pairs, self.references) if f is not None]
        out = synthetic_meta(pd.concat(used, ignore_index=True)) if used else {"rows": 0}
        out["plan"] = "paper" if self.references is not None else "pairs" if self.pairs is not None else None
        if self.references is not None:
            out["players"] = sorted(self.references["player_id"].astype(str).unique().tolist())
        if self.left_out:
            out["left_out"] = int(self.left_out)
        return out


def load_p_rows(path: str | Path, n_ref: int) -> PRows:
    """Read WS/synthetic/P.csv into the rows psp fit uses (:class:`PRows`); each plan's rows are selected
    (psp.tables.select_synthetic: exemplars own for pairs, expert for the paper plan) and validated apart."""
    path = Path(path)
    frame = read_table(path)
    mode = frame["mode"].astype(str).str.strip() if "mode" in frame.columns else pd.Series("pairs", frame.index)
    origin = frame["origin"].astype(str).str.strip() if "origin" in frame.columns else pd.Series("K", frame.index)
    bad = ~mode.isin(MODES)
    if bad.any():
        raise TableError(
            f"row {int(np.flatnonzero(bad.to_numpy())[0]) + 1}: unknown plan {mode[bad].iloc[0]!r}; "
            f"expected one of {', '.join(MODES)}",
            file=path,
            field="mode",
        )
    paper = (mode == "paper").to_numpy()
    from_k = (origin == "K").to_numpy()

    def rows(mask, exemplars: str):
        if not mask.any():
            return None
        picked = select_synthetic(frame[mask], n_ref=n_ref, file=path, exemplars=exemplars)
        return ScoreTable.from_frame(picked, file=path, sources=("P",)).frame

    return PRows(
        pairs=rows(~paper, "own"), references=rows(paper & from_k, EXPERT), left_out=int((paper & ~from_k).sum())
    )


EFFORT_FEATURES = {"p_effort": "effort", "p_energy": "energy"}  # FM feature name → P.csv column


def map_effort(path: str | Path) -> pd.DataFrame:
    """Per map, the mean effort (mean squared actuator force) and energy of its P rows, indexed by map_id: FM
    side features (``psp fit --effort-features``; the paper suggests effort and fatigue as the next signal)."""
    path = Path(path)
    if not path.exists():
        raise WorkspaceError(
            "no P rows to take effort from", file=path, hint="psp generate --workspace WS --synthetic P"
        )
    rows = pd.read_csv(path, dtype={"map_id": str})
    missing = [c for c in EFFORT_FEATURES.values() if c not in rows.columns]
    if missing:
        raise TableError(
            f"missing column {missing[0]} (made before effort was recorded)",
            file=path,
            field=missing[0],
            hint="regenerate P",
        )
    means = rows.groupby("map_id")[list(EFFORT_FEATURES.values())].mean()
    return means.rename(columns={v: k for k, v in EFFORT_FEATURES.items()}).astype(float)
