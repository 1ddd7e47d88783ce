"""oracle (world only): each grid pair replayed by the world's own motion model with the true player's traits
and fresh draws — what a perfect player model would give; a diagnostic, never a result (fitted alone and only
when named, never in the recommender). Its shards of whole TorchSaber batches run on the executor like K's,
under ``WS/synthetic/oracle.runs/<plan>/``, into ``WS/synthetic/oracle.csv``; with ``--agents-per-map`` the
agent panel replays every grid map too (rows flagged ``exemplars = agent``). On a workspace without motion (a
leaderboard) with a donor world, the donor's panel plays every map instead (psp.sources.world_panel)."""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from generator.errors import TableError, WorkspaceError
from generator.executor import run_jobs
from generator.io import file_digest, remove_leftovers, write_csv_atomic, write_npz_atomic
from generator.rollout.grid import shard_path
from generator.world import WorldReader, oracle_blocks, oracle_scores
from generator.world.builder import WORLD_VERSION
from generator.world.oracle import BATCH, ORACLE_STREAM
from psp.agents import AGENT, agent_pairs, agent_panel, grid_maps
from psp.donor import model_home
from psp.playermodel import grid_split
from psp.sources.agents import record_agents
from psp.sources.base import FitConfig, GenerateRequest, Source, grid_pairs, own_rows, read_score_shards
from psp.sources.world_panel import generate_world_panel
from psp.workspace import Workspace

ORACLE = "oracle"  # the source's name: its rows' source, its table and its fit configuration
ORACLE_COLUMNS = ["player_id", "map_id", "score", "source", "seed"]


def plan_oracle(ws: Workspace, req: GenerateRequest, split, cache=None, panels=()) -> pd.DataFrame:
    """The pairs the oracle replays: every grid pair (exemplars ``own`` when agents join) and, with
    ``req.agents_per_map``, the agent panel on every grid map."""
    pairs = grid_pairs(split, req.grid)
    if req.agents_per_map:
        agents = agent_pairs(
            agent_panel(split, req.agents_per_map, req.seed, top=req.top_agents), grid_maps(split, req.grid)
        )
        pairs = pd.concat([pairs.assign(exemplars="own"), agents.assign(exemplars=AGENT)], ignore_index=True)
    return pairs


def generate_oracle(ws: Workspace, req: GenerateRequest, progress: bool = True, panels=()) -> dict:
    """The world's own motion model replaying every grid pair with fresh draws → WS/synthetic/oracle.csv.

    The unique pairs are cut into shards of whole TorchSaber batches (``oracle_blocks``) under
    WS/synthetic/oracle.runs/<plan>/; each shard is an executor job that writes its scores atomically, a rerun
    skips the shards that exist, and the rows are the same bits whatever the backend, workers or order."""
    from tqdm.auto import tqdm

    home = model_home(ws, req.generator)
    if home.donor:
        return generate_world_panel(ws, home, req, progress)
    req.executor().preflight()  # a backend that cannot run fails before anything is written
    t0 = time.perf_counter()
    split = grid_split(ws)
    pairs = plan_oracle(ws, req, split)
    if not ws.plays_dir.is_dir():
        raise WorkspaceError("the oracle needs the synthetic world", file=ws.world, hint="psp world --out WS")
    reader = WorldReader.open(ws.world_paths())
    columns = ORACLE_COLUMNS + (["exemplars"] if "exemplars" in pairs.columns else [])
    plan = oracle_blocks(reader, pairs)
    run_dir = _oracle_run_dir(ws, plan, req)
    run_dir.mkdir(parents=True, exist_ok=True)
    shards = oracle_shards(plan["block"].to_numpy(), req.shard_size)
    todo = [
        (k, plan.iloc[a:b][["player_id", "map_id"]], _shard_file(run_dir, k))
        for k, (a, b) in enumerate(shards)
        if not _shard_file(run_dir, k).exists()
    ]
    remove_leftovers(run_dir)  # no writer is live yet: temporaries are a killed worker's
    context = OracleContext(ws.world_paths(), req.seed, req.device)
    with tqdm(
        total=len(plan),
        initial=len(plan) - sum(len(j[1]) for j in todo),
        desc="oracle",
        unit="pair",
        disable=not progress,
    ) as bar:
        run_jobs(oracle_shard, context, todo, req.executor(), on_done=lambda _i, n: bar.update(n))
    remove_leftovers(run_dir)
    rows = _oracle_rows(pairs, plan, read_score_shards(run_dir, [b - a for a, b in shards], ORACLE), req.seed)
    write_csv_atomic(ws.synthetic_csv("oracle"), rows[columns])
    record_agents(ws, ORACLE, split, req, rewritten=True)  # oracle.csv is rewritten whole by each run
    return {
        "source": "oracle",
        "jobs": int(len(pairs)),
        "rows": int(len(rows)),
        "remade": False,
        "shards_run": len(todo),
        "run": str(run_dir),
        "seconds": round(time.perf_counter() - t0, 1),
        "output": str(ws.synthetic_csv("oracle")),
        "summary": [{"count": int(len(rows)), "mean": float(rows["score"].mean())}],
    }


def _oracle_rows(pairs: pd.DataFrame, plan: pd.DataFrame, scores: np.ndarray, seed: int) -> pd.DataFrame:
    """The rows of ``pairs`` (in their order) from the plan's scores."""
    at = pd.MultiIndex.from_frame(plan[["player_id", "map_id"]]).get_indexer(
        pd.MultiIndex.from_arrays([pairs["player_id"].astype(str), pairs["map_id"].astype(str)])
    )
    rows = pd.DataFrame(
        {
            "player_id": pairs["player_id"].astype(str).to_numpy(),
            "map_id": pairs["map_id"].astype(str).to_numpy(),
            "score": scores[at],
            "source": "oracle",
            "seed": int(seed),
        }
    )
    if "exemplars" in pairs.columns:
        rows["exemplars"] = pairs["exemplars"].to_numpy()
    return rows


@dataclass(frozen=True)
class OracleContext:
    """What every oracle shard reads: the world (each task opens it, so Ray workers need the shared file
    system), the seed of the fresh draws and TorchSaber's device."""

    world: object  # generator.world.WorldPaths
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
    key = json.dumps(
        {
            "pairs": plan.to_csv(index=False),
            "seed": int(req.seed),
            "shard_size": int(req.shard_size),
            "device": req.device,
            "world": file_digest(ws.world_paths().manifest),
            "world_version": WORLD_VERSION,
            "stream": ORACLE_STREAM,
            "batch": BATCH,
        },
        sort_keys=True,
    )
    return ws.synthetic_runs("oracle") / hashlib.sha1(key.encode()).hexdigest()[:12]


def refuse_oracle(req: GenerateRequest) -> None:
    """The flag of K runs that the oracle has no use for: the expert panel."""
    if req.experts:
        raise TableError(
            f"--experts plays the expert reference players' K rollouts, not {ORACLE} rows",
            field="--experts",
            hint="psp generate --synthetic K --experts 3, then --synthetic P --from K",
        )


SOURCE = Source(
    name=ORACLE,
    plan=plan_oracle,
    generate=generate_oracle,
    refuse=refuse_oracle,
    load=lambda load: own_rows(load, ORACLE),
    configs=(FitConfig(ORACLE, (ORACLE,)),),
    diagnostic=True,
    hint="write the oracle diagnostic first (the generator's oracle replay)",
)
