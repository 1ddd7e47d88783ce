"""The oracle source on a workspace without motion (a leaderboard): the donor world's own motion model plays the
donor's agent panel on every map of the workspace (``psp generate --workspace LB --generator WORLD --synthetic
oracle --agents-per-map A [--top-agents T]``).

On a world, oracle rows replay its own pairs and are a diagnostic bound. On a leaderboard there is no true player
to replay: these rows are the panel's agents (the donor's players, their true traits, fresh draws keyed by the
map's id) moved by the hand-built model the donor's human plays come from, instead of the learned player model
(K-agents). Its strongest players reach real leaderboards' top where the learned model does not (a world built
with ``psp world --skill-tail 2``). The rows are flagged ``exemplars = agent`` with ids ``donor:<id>`` and fit as
``oracle-agents`` (``psp fit --split maps --synthetic oracle-agents``), only when named.

Maps are cut into shards of whole maps under WS/synthetic/oracle.runs/<plan>/, one executor job each, written
atomically; a rerun skips the shards that exist.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import TableError, WorkspaceError
from generator.executor import run_jobs
from generator.io import file_digest, remove_leftovers, write_csv_atomic, write_json_atomic, write_npz_atomic
from generator.rollout.grid import shard_path
from generator.world.builder import WORLD_VERSION
from generator.world.oracle import ORACLE_STREAM
from psp.agents import AGENT, agent_pairs, agent_panel, panel_record
from psp.donor import ModelHome, workspace_maps, world_panel_plays, world_players
from psp.playermodel import grid_split
from psp.sources.base import GRIDS, GenerateRequest, read_score_shards
from psp.workspace import Workspace

ORACLE = "oracle"


@dataclass(frozen=True)
class WorldPanelContext:
    """What every shard reads: the workspace (its maps), the donor world (its players' traits), the panel's
    donor ids, the draws' seed and TorchSaber's device."""

    workspace: Path
    donor: Path
    players: tuple[str, ...]
    seed: int
    device: str


def generate_world_panel(ws: Workspace, home: ModelHome, req: GenerateRequest, progress: bool = True) -> dict:
    """The donor world's motion model playing the donor's panel on every map of ws → WS/synthetic/oracle.csv
    (module docstring); oracle.json records the panel and the donor."""
    from tqdm.auto import tqdm

    _refuse(req)
    world_players(home, "--generator")  # a donor without traits is refused before anything runs
    req.executor().preflight()
    t0 = time.perf_counter()
    panel = agent_panel(grid_split(home.ws), req.agents_per_map, req.seed, top=req.top_agents)
    maps = sorted(workspace_maps(ws)[0])  # agent_pairs' order: map by map
    if not maps:
        raise WorkspaceError("the workspace holds no maps for the panel to play", file=ws.root)
    ids = tuple(panel["player_id"].astype(str))
    run_dir = _run_dir(ws, home, maps, ids, req)
    step = _maps_per_shard(req, len(ids))
    shards = [maps[a : a + step] for a in range(0, len(maps), step)]
    todo = [(k, part, shard_path(run_dir, k)) for k, part in enumerate(shards) if not shard_path(run_dir, k).exists()]
    run_dir.mkdir(parents=True, exist_ok=True)
    remove_leftovers(run_dir)  # no writer is live yet: temporaries are a killed worker's
    context = WorldPanelContext(ws.root, home.ws.root, ids, int(req.seed), req.device)
    done = len(maps) - sum(len(j[1]) for j in todo)
    with tqdm(total=len(maps), initial=done, desc="world panel", unit="map", disable=not progress) as bar:
        run_jobs(world_panel_shard, context, todo, req.executor(), on_done=lambda _i, n: bar.update(n))
    remove_leftovers(run_dir)
    rows = _rows(
        panel, maps, read_score_shards(run_dir, [len(part) * len(ids) for part in shards], ORACLE), home, req.seed
    )
    write_csv_atomic(ws.synthetic_csv(ORACLE), rows)
    record = panel_record(panel.assign(player_id=panel["player_id"].map(home.row_id)), req.seed, req.top_agents)
    link = {"workspace": str(home.ws.root.resolve()), "world": file_digest(home.ws.world_paths().manifest)}
    write_json_atomic(ws.synthetic_meta(ORACLE), {"agents": {**record, "donor_players": list(ids)}, "generator": link})
    return {
        "source": ORACLE,
        "motion": "world",
        "donor": link,
        "maps": len(maps),
        "agents": len(ids),
        "jobs": int(len(rows)),  # plays: every agent on every map
        "rows": int(len(rows)),
        "shards_run": len(todo),
        "run": str(run_dir),
        "seconds": round(time.perf_counter() - t0, 1),
        "output": str(ws.synthetic_csv(ORACLE)),
        "summary": [{"count": int(len(rows)), "mean": float(rows["score"].mean())}],
    }


def world_panel_shard(ctx: WorldPanelContext, job) -> int:
    """One shard (an executor job): the panel on each of its maps, scores written atomically (map by map, the
    panel's order); returns its map count."""
    _k, maps, path = job
    players = world_players(ModelHome(Workspace.at(ctx.donor)))
    _, beatmap = workspace_maps(Workspace.at(ctx.workspace))
    scores = []
    for map_id in maps:
        for _ids, _poses, _times, res in world_panel_plays(
            players, ctx.players, beatmap(map_id), map_id, ctx.seed, ctx.device
        ):
            scores += [float(r.score) for r in res]
    write_npz_atomic(path, {"score": np.asarray(scores, np.float64)})
    return len(maps)


def _refuse(req: GenerateRequest) -> None:
    if req.agents_per_map < 1:
        raise TableError(
            "a donor world's motion model plays its agent panel on this workspace's maps: give --agents-per-map A",
            field="--agents-per-map",
            hint="the workspace's players have no traits in the donor, so there is no pair of their own to replay",
        )
    if tuple(req.grid) != GRIDS:
        raise TableError("--grid names a world's pairs; a donor's panel plays every map", field="--grid")


def _maps_per_shard(req: GenerateRequest, agents: int) -> int:
    """Whole maps a shard: about ``--shard-size`` plays."""
    return max(1, int(req.shard_size) // max(1, agents))


def _run_dir(ws: Workspace, home: ModelHome, maps: list[str], ids: tuple[str, ...], req: GenerateRequest) -> Path:
    """The run folder of a plan, named by its maps (and the map table's bytes), the panel, seed, shard size,
    device, the donor world and the draws' stream, so shards of another plan are never resumed."""
    key = json.dumps(
        {
            "motion": "world",
            "maps": maps,
            "map_table": file_digest(ws.maps_csv) if ws.maps_csv.exists() else None,
            "players": list(ids),
            "seed": int(req.seed),
            "shard_size": int(req.shard_size),
            "device": req.device,
            "world": file_digest(home.ws.world_paths().manifest),
            "world_version": WORLD_VERSION,
            "stream": ORACLE_STREAM,
        },
        sort_keys=True,
    )
    return ws.synthetic_runs(ORACLE) / hashlib.sha1(key.encode()).hexdigest()[:12]


def _rows(panel: pd.DataFrame, maps: list[str], scores: np.ndarray, home: ModelHome, seed: int) -> pd.DataFrame:
    """oracle.csv's rows: every agent on every map (psp.agents.agent_pairs order), ids ``donor:<id>``."""
    pairs = agent_pairs(panel, maps)
    return pd.DataFrame(
        {
            "player_id": pairs["player_id"].map(home.row_id).to_numpy(),
            "map_id": pairs["map_id"].to_numpy(),
            "score": scores,
            "source": ORACLE,
            "seed": int(seed),
            "exemplars": AGENT,
        }
    )
