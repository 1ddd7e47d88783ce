"""The qualitative Q3 figure's data (``psp report --traces``): one held-out map played with an elite and with a
novice player's exemplars — the K rollouts the K runs kept — beside the same players' real (world) plays of it.

The map is the grid map whose rolled-out players (each with their own exemplars, N_ref 5 — the grid pairs',
the agent panel's, the expert panel's; a pair's best-of-N rollout where K has one) span the widest skill, a
player's skill being their mean human score on the maps not held out (the plays their exemplars come from).
Per player and kind (generated; real, where the player has a stored play of the map — an agent or an expert may
not; for the elite also ``tracked``: the physics body following the rollout, as P scores it): the 60 Hz hand
positions (left, right) and the hands' speed, and the whole 60 Hz 3-point poses (``<who>_<kind>_poses``; with the
players' heights, ``height``: what ``psp report --viewer`` replays in reports.viewer). Written to
:func:`psp.report_files.traces_path` (npz), read by the report.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from generator.beatmap.types import Beatmap
from generator.errors import WorkspaceError, WorldError
from generator.io import write_npz_atomic
from generator.physics.track import track_play
from generator.rollout.grid import shard_path
from generator.rollout.rollout import emitted_poses
from generator.world.store import WorldReader
from psp.mapfeatures import workspace_beatmap, workspace_maps
from psp.physics_generate import kept_jobs
from psp.report_files import traces_path
from psp.splits import read_split
from psp.workspace import Workspace

PAIR = ["player_id", "map_id"]
RATE = 60.0
HANDS = (1, 2)  # pose rows: head, left, right
EXEMPLARS = ("own", "agent", "expert")  # a player's own exemplars: the pairs', the agent panel's, the experts'


def _rollouts(ws: Workspace) -> pd.DataFrame:
    meta = ws.synthetic_meta("K")
    if not meta.exists():
        raise WorkspaceError("no K rollouts", file=meta, hint="psp generate --workspace WS --synthetic K")
    runs = json.loads(meta.read_text()).get("runs", [])
    found = [f for f in (kept_jobs(ws.synthetic_runs("K") / r, r) for r in runs) if f is not None and len(f)]
    if not found:
        raise WorkspaceError(
            "no K run kept its trajectories",
            file=ws.synthetic_runs("K"),
            hint="psp generate --synthetic K (without --no-trajectories)",
        )
    jobs = pd.concat(found, ignore_index=True)
    jobs = jobs[jobs["exemplars"].isin(EXEMPLARS) & (jobs["n_ref"] == 5) & (jobs["selection"] != "argmax")]
    jobs = jobs.assign(paper=jobs["selection"] == "best").sort_values("paper", kind="stable")
    return jobs.drop_duplicates(PAIR, keep="last")  # a pair's best-of-N rollout where it has one


def pick_map(jobs: pd.DataFrame, skill: pd.Series) -> tuple[str, str, str]:
    """(map, elite player, novice player): the map whose rolled-out players span the widest skill."""
    j = jobs.assign(skill=jobs["player_id"].map(skill)).dropna(subset=["skill"])
    spread = j.groupby("map_id")["skill"].agg(lambda s: s.max() - s.min() if len(s) >= 2 else -1.0)
    if not len(spread) or spread.max() < 0:
        raise WorkspaceError("no grid map has K rollouts of two players with a known skill", field="traces")
    m = str(spread.idxmax())
    g = j[j["map_id"] == m].sort_values("skill")
    return m, str(g["player_id"].iloc[-1]), str(g["player_id"].iloc[0])


def hand_tracks(poses: np.ndarray) -> dict:
    """Hand positions (F, 2, 3) and speeds (F, 2) in m/s (central differences) of 60 Hz poses (F, 3, 7)."""
    pos = np.asarray(poses, float)[:, list(HANDS), :3]
    speed = np.linalg.norm(np.gradient(pos, 1.0 / RATE, axis=0), axis=-1)
    return {"pos": pos, "speed": speed}


def exemplar_traces(ws: Workspace) -> dict:
    """The traces (see the module docstring) as arrays keyed ``<who>_<kind>_{pos,speed}`` plus the map and players."""
    split = read_split(ws.splits_dir / "paper")
    human = pd.read_csv(ws.human_csv, dtype={"player_id": str, "map_id": str})
    skill = human[~human["map_id"].isin(set(split.holdout_maps))].groupby("player_id")["score"].mean()
    jobs = _rollouts(ws)
    map_id, elite, novice = pick_map(jobs, skill)
    reader = WorldReader.open(ws.world_paths())
    cfg = json.loads(ws.generator_paths().config.read_text())["model"]
    heights = dict(zip(reader.players["player_id"].astype(str), reader.players["height"].astype(float)))
    bm = reader.beatmap(map_id)
    out = {
        "map_id": np.array(map_id),
        "elite": np.array(elite),
        "novice": np.array(novice),
        "skill": np.array([skill[elite], skill[novice]]),
        "height": np.array([heights[elite], heights[novice]]),
    }
    for who, pid in (("elite", elite), ("novice", novice)):
        r = jobs[(jobs["map_id"] == map_id) & (jobs["player_id"] == pid)].iloc[0]
        d = ws.synthetic_runs("K") / r["k_run"]
        size = int(json.loads((d / "plan.json").read_text())["shard_size"])
        with np.load(shard_path(d, int(r["k_job"]) // size)) as z:
            i = int(np.nonzero(z["job"] == int(r["k_job"]))[0][0])
            kf, start = z["keyframes"][z["kf_off"][i] : z["kf_off"][i + 1]], z["start"][i]
        gen = emitted_poses(start, kf, int(cfg["chunk"]), int(cfg["stride"]), heights[pid])
        out[f"{who}_selection"] = np.array(str(r["selection"]))
        try:
            real = [("real", reader.map_trajectories(map_id, [pid], bm)[0][0])]
        except WorldError:  # an agent or expert may never have played the map
            real = []
        # the physics body tracking the elite's rollout (what P scores): the same hands, simulated
        tracked = [("tracked", track_play(gen, np.arange(len(gen)) / RATE, heights[pid])[0])] if who == "elite" else []
        for kind, poses in [("generated", gen), *real, *tracked]:
            for key, arr in hand_tracks(poses).items():
                out[f"{who}_{kind}_{key}"] = arr.astype(np.float32)
            out[f"{who}_{kind}_poses"] = np.asarray(poses, np.float32)  # the whole 3 points, for the viewer
    return out


def traces_beatmap(ws: Workspace, traces: dict) -> Beatmap:
    """The map of ``traces`` (:func:`exemplar_traces`'s arrays) from the workspace's maps.csv and map folders."""
    map_id = str(traces["map_id"])
    rows = workspace_maps(ws)
    rows = rows[rows["map_id"] == map_id]
    if not len(rows):
        raise WorkspaceError(f"the traces' map {map_id!r} is not in the map table", file=ws.maps_csv, field="map_id")
    return workspace_beatmap(rows.iloc[0])


def write_traces(ws: Workspace):
    data = exemplar_traces(ws)
    write_npz_atomic(traces_path(ws), data)
    return traces_path(ws), data
