"""Physics tracking on world plays (``--from human``): tracking error, the TorchSaber score of the original vs
the tracked motion, saturation — per difficulty — and the tracker's speed.

Plays are drawn per difficulty level (seeded) from a built world (``--workspace``), tracked one process per
worker (``--jobs``), each worker single-threaded. Speed: simulated seconds per CPU second of the tracking
alone (the one-core rate, robust to a shared CPU), and per wall-clock second. The N ∪ R grid estimate: the paper
mode's jobs (3 reference players × every grid map) and the per-pair jobs, times the mean play duration, over the
measured throughput on 2 cores.

    .venv/bin/python benchmarks/physics.py --workspace WS [--plays 200] [--jobs 2] [--seed 0] [--real DIR]
                                          [--k-to-p] [--split N] [--geometry N] [--limits N] [--causal]

"good cuts kept %": of the notes the original motion cuts well (TorchSaber), the share the tracked motion cuts
well too: the body's own losses. "other notes cut %": of the original's misses and bad cuts, the share the
tracked motion cuts well. In world plays most of those are planned whiffs, which pass the note 0.6 m aside
and which the body's lag can bring back onto it.

``--real DIR`` (the shared data folder) also tracks the real BSOR replays that come with their maps (resampled
to 60 Hz): real motion is humanly possible by construction, so its tracking error is the body's and the
controller's own.

``--split N`` splits the hand error of N world plays per level (and of the real replays with ``--real``) into
its parts: the dynamic tracker's error; the error of the kinematic IK alone (servos bypassed, the same 5
iterations a frame, warm-started); the IK run to convergence (80 iterations, every 15th frame) with the
orientation tracked and with position only; the share of wrist joints at a range limit there; frames whose
target is beyond the arm from the simulated shoulder (share, and their error); the error after shifting the
simulated motion by 1–3 frames (a constant lag would lower it).

``--geometry N`` (no tracking) compares the targets' arm geometry in N world plays per level with the real
replays': the distance from the shoulder to the controller over the player's height, and the angle between
the blade and the shoulder → controller direction. The shoulder is placed from the headset target by the
body's proportions (``generator.physics.body``: 0.118 H below the eyes, 0.1295 H to the side, 0.09 m behind
the headset; head rotation ignored); the body's straight arm reaches 0.386 H.

``--limits N`` asks which of the arm's joints the targets of N world plays per level (and the real replays'
first 60 s, with ``--real``) drive to a range limit: the tracker's own kinematic IK (as "IK only" above) on
every frame; per joint (wrist pronation, flexion, deviation; shoulder rotation, abduction; elbow) the share of
hand-frames at either end of its range and the mean hand error in them; and the IK-only error with the
controller's roll about its blade ignored (``TrackConfig.roll_weight = 0``), which TorchSaber does not read:
how much any choice of the targets' roll could gain.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
LEVELS = ("Easy", "Normal", "Hard", "Expert", "ExpertPlus")


def _worker(args):
    ws_root, chunk, causal = args
    import torch

    torch.set_num_threads(1)
    from generator.physics.play import track_and_score
    from generator.physics.track import TrackConfig, Tracker
    from generator.torchsaber.types import OUTCOME_GOOD
    from generator.world.scoring import score_plays
    from generator.world.store import WorldReader
    from psp.workspace import Workspace

    reader = WorldReader.open(Workspace.at(ws_root).world_paths())
    rows = []
    bodies = {}
    if causal:  # track_play takes the body of a height from this cache: fill it with causal controllers
        heights = reader.players.set_index("player_id").loc[chunk["player_id"], "height"]
        bodies = {h: Tracker(TrackConfig(zero_phase=False), h) for h in {round(float(v), 2) for v in heights}}
    for map_id, plays in chunk.groupby("map_id", sort=False):
        bm = reader.beatmap(map_id)
        pids = plays["player_id"].tolist()
        poses, times, heights = reader.map_trajectories(map_id, pids, bm)
        got = track_and_score(bm, poses, times, heights, pids, map_id, bodies)
        t0 = time.perf_counter()
        before = score_plays(bm, np.asarray(poses), times, np.asarray(heights, np.float64), pids, map_id)
        rescore_s = (time.perf_counter() - t0) / len(pids)
        for pid, orig, g, b in zip(pids, plays["score"], got, before):
            was, now = np.asarray(b.outcome) == OUTCOME_GOOD, g.pop("outcome") == OUTCOME_GOOD
            rows.append(
                {
                    "player_id": pid,
                    "map_id": map_id,
                    "orig": float(orig),
                    "sim_s": len(times) / 60.0,
                    "kept": int((was & now).sum()),
                    "was_good": int(was.sum()),
                    "gained": int((~was & now).sum()),
                    "was_not": int((~was).sum()),
                    "rescore_s": rescore_s,
                    **g,
                }
            )
    return rows


def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    if a.limits:
        _limits(a.workspace, a.limits, a.seed, a.real)
    if a.geometry:
        _geometry(a.workspace, a.geometry, a.seed, a.real)
    if a.split:
        _split_world(a.workspace, a.split, a.seed)
        if a.real is not None:
            _split_real(a.real)
    if a.real is not None:
        _real(a.real)
    if a.k_to_p:
        _k_to_p(a.workspace)
    if a.plays == 0:
        return 0
    ws, reader, df, wall = _track_world(a)
    _print_world(df, a.jobs, wall)
    _grid_estimate(ws, reader, df.sim_s.mean(), len(df) / wall)
    return 0


def _parser() -> argparse.ArgumentParser:
    """The benchmark's options: which studies run, on how many plays."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--plays", type=int, default=200, help="plays per difficulty level")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--real", type=Path, default=None, help="shared data folder: also track its BSOR replays")
    ap.add_argument(
        "--k-to-p",
        action="store_true",
        help="also the K → P score drop per level from WS's P.csv (psp generate --from K) and K.csv",
    )
    ap.add_argument(
        "--causal",
        action="store_true",
        help="the baseline: the feed-forward's target rates filtered causally (TrackConfig.zero_phase)",
    )
    ap.add_argument(
        "--split",
        type=int,
        default=0,
        metavar="N",
        help="split the hand error of N world plays per level into IK, reach, dynamics and lag",
    )
    ap.add_argument(
        "--geometry",
        type=int,
        default=0,
        metavar="N",
        help="the targets' reach and blade-to-arm angle in N world plays per level vs the real replays",
    )
    ap.add_argument(
        "--limits",
        type=int,
        default=0,
        metavar="N",
        help="which arm joints the targets of N world plays per level drive to a range limit",
    )
    return ap


def _track_world(a):
    """Track ``a.plays`` world plays per difficulty level on ``a.jobs`` workers: (workspace, reader, one row per
    play, wall seconds without the originals' rescoring)."""
    from generator.world.store import WorldReader
    from psp.workspace import Workspace

    ws = Workspace.at(a.workspace)
    reader = WorldReader.open(ws.world_paths())
    plays = reader.play_table().merge(reader.maps[["map_id", "difficulty"]], on="map_id")
    rng = np.random.default_rng(a.seed)
    picked = pd.concat(
        [
            g.iloc[np.sort(rng.choice(len(g), min(a.plays, len(g)), replace=False))]
            for _, g in plays.groupby("difficulty")
        ]
    )
    chunks = np.array_split(np.arange(len(picked)), max(1, a.jobs * 8))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = [
            r
            for part in pool.map(_worker, [(a.workspace, picked.iloc[c], a.causal) for c in chunks if len(c)])
            for r in part
        ]
    df = pd.DataFrame(rows).merge(picked[["player_id", "map_id", "difficulty"]], on=["player_id", "map_id"])
    wall = time.perf_counter() - t0 - df["rescore_s"].sum() / a.jobs  # the originals' rescoring left out
    return ws, reader, df, wall


def _print_world(df: pd.DataFrame, jobs: int, wall: float) -> None:
    """The per-level table of the tracked world plays and the tracking speed."""
    print(f"# {len(df)} world plays tracked in {wall:.0f} s on {jobs} workers ({os.cpu_count()} cores)")
    print(
        "| level | plays | hand cm | hand cm, in reach | frames out of reach % | head cm | blade deg | "
        "saturated % | score orig | score P | drop | good cuts kept % | other notes cut % |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for lv in [x for x in LEVELS if x in set(df["difficulty"])]:
        g = df[df["difficulty"] == lv]
        print(
            f"| {lv} | {len(g)} | {g.hand_cm.mean():.1f} | {g.hand_cm_in_reach.mean():.1f} | "
            f"{100 * g.out_of_reach.mean():.1f} | {g.head_cm.mean():.1f} | {g.blade_deg.mean():.1f} | "
            f"{100 * g.saturated.mean():.1f} | {g.orig.mean():.3f} | {g.score.mean():.3f} | "
            f"{(g.orig - g.score).mean():.3f} | {100 * g.kept.sum() / max(g.was_good.sum(), 1):.1f} | "
            f"{100 * g.gained.sum() / max(g.was_not.sum(), 1):.1f} |"
        )
    print(
        f"speed: {df.sim_s.sum() / df.cpu_s.sum():.1f}× real time on one core (simulated s / tracking CPU s); "
        f"{df.sim_s.sum() / df.wall_s.sum():.1f}× per worker by wall clock (lower when the CPU is shared)"
    )


def _k_to_p(ws_root: str) -> None:
    """Per level: K's score of the rollouts P tracked (the grid pairs' own, or the expert panel's: the paper's
    plan) and P's score of the same rollouts tracked."""
    from psp.tables import select_synthetic
    from psp.workspace import Workspace

    ws = Workspace.at(ws_root)
    p = pd.read_csv(ws.synthetic_csv("P"), dtype={"player_id": str, "map_id": str, "exemplars": str})
    p = p[p["origin"] == "K"]
    flag = str(p["exemplars"].iloc[0]) if "exemplars" in p.columns and len(p) else "own"
    k = select_synthetic(pd.read_csv(ws.synthetic_csv("K"), dtype={"player_id": str, "map_id": str}), exemplars=flag)
    m = p.merge(k[["player_id", "map_id", "score"]], on=["player_id", "map_id"], suffixes=("_P", "_K"))
    m["level"] = m["map_id"].str.rsplit("-", n=1).str[1]
    what = "expert reference rollouts (the paper's plan)" if flag == "expert" else "grid pairs"
    print(f"# K → P on {len(m)} {what} (r(K, P) = {m['score_K'].corr(m['score_P']):.3f})")
    print("| level | pairs | K | P | drop | hand cm | blade deg | saturated % |")
    print("|---|---|---|---|---|---|---|---|")
    for lv in [x for x in LEVELS if x in set(m["level"])]:
        g = m[m["level"] == lv]
        print(
            f"| {lv} | {len(g)} | {g.score_K.mean():.3f} | {g.score_P.mean():.3f} | "
            f"{(g.score_K - g.score_P).mean():.3f} | {g.hand_cm.mean():.1f} | {g.blade_deg.mean():.1f} | "
            f"{100 * g.saturated.mean():.1f} |"
        )


def _real(data: Path) -> None:
    """Track the shared BSOR replays on their maps; TorchSaber scores of the 60 Hz original and the tracked."""
    from world_motion import REAL

    from generator.beatmap import load_beatmap
    from generator.physics.track import track_recording
    from generator.replay import resample
    from generator.replay.bsor_reader import read_bsor
    from generator.torchsaber.simulate import simulate
    from generator.torchsaber.types import OUTCOME_GOOD

    print(
        "| real replay | s | hand cm | hand cm, in reach | frames out of reach % | head cm | blade deg | "
        "saturated % | score orig | score P | good cuts kept % | other notes cut % |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, (folder, diff) in REAL.items():
        if not (data / "replays" / name).exists():
            continue
        rec = resample(read_bsor(data / "replays" / name), 60.0)
        bm = load_beatmap(data / "maps" / folder, diff)
        tracked, tr = track_recording(rec)
        s = tr.summary()
        before, after = simulate(bm, rec, device="cpu"), simulate(bm, tracked, device="cpu")
        was, now = before.outcome == OUTCOME_GOOD, after.outcome == OUTCOME_GOOD
        print(
            f"| {name} | {rec.n_frames / 60:.0f} | {s['hand_cm']:.1f} | {s['hand_cm_in_reach']:.1f} | "
            f"{100 * s['out_of_reach']:.1f} | {s['head_cm']:.1f} | {s['blade_deg']:.1f} | {100 * s['saturated']:.1f} | "
            f"{before.score:.3f} | {after.score:.3f} | {100 * (was & now).sum() / max(was.sum(), 1):.1f} | "
            f"{100 * (~was & now).sum() / max((~was).sum(), 1):.1f} |",
            flush=True,
        )


SPLIT_HEADER = (
    "| plays | hand cm | IK only cm | IK converged cm | blade deg, IK converged | IK converged, "
    "position only cm | wrist at a limit % | frames out of reach % | hand cm there | "
    "hand cm, shifted 1 / 2 / 3 frames |"
)


def _split_world(ws_root: str, n: int, seed: int) -> None:
    """Print SPLIT_HEADER's columns per level for n world plays each (one process: a diagnostic)."""
    from generator.physics.track import normalise_poses

    print("| level " + SPLIT_HEADER)
    print("|---" * 11 + "|")
    bodies: dict = {}
    for lv, plays in _world_plays_by_level(ws_root, n, seed):
        rows = [
            _split_one(normalise_poses(poses, round(h, 2), round(h, 2))[0], times, round(h, 2), bodies)
            for poses, times, h in plays
        ]
        print(f"| {lv} | " + _split_cells(rows), flush=True)


def _world_plays_by_level(ws_root: str, n: int, seed: int):
    """Per difficulty level: (level, [(poses, times, height)] of up to n world plays drawn with ``seed``)."""
    from generator.world.store import WorldReader
    from psp.workspace import Workspace

    reader = WorldReader.open(Workspace.at(ws_root).world_paths())
    plays = reader.play_table().merge(reader.maps[["map_id", "difficulty"]], on="map_id")
    rng = np.random.default_rng(seed)
    for lv in [x for x in LEVELS if x in set(plays["difficulty"])]:
        g = plays[plays["difficulty"] == lv]
        pick = g.iloc[np.sort(rng.choice(len(g), min(n, len(g)), replace=False))]
        out = []
        for map_id, pl in pick.groupby("map_id", sort=False):
            poses, times, heights = reader.map_trajectories(map_id, pl["player_id"].tolist(), reader.beatmap(map_id))
            out += [(poses[i], times, float(heights[i])) for i in range(len(pl))]
        yield lv, out


def _split_real(data: Path) -> None:
    """SPLIT_HEADER's columns for each shared BSOR replay (its first 60 s at 60 Hz)."""
    from world_motion import REAL

    from generator.physics.track import normalise_poses
    from generator.replay import resample
    from generator.replay.bsor_reader import read_bsor

    print("| real replay " + SPLIT_HEADER)
    print("|---" * 11 + "|")
    for name in REAL:
        if (data / "replays" / name).exists():
            rec = resample(read_bsor(data / "replays" / name), 60.0)
            h = round(float(rec.height), 2)
            f = min(rec.n_frames, 3600)
            row = _split_one(normalise_poses(rec.poses[:f], h, h)[0], rec.times[:f], h, {})
            print(f"| {name} | " + _split_cells([row]), flush=True)


def _split_cells(rows: list[dict]) -> str:
    d = pd.DataFrame(rows).mean()
    return (
        f"{len(rows)} | {d.dyn:.1f} | {d.ik:.1f} | {d.conv:.1f} | {d.conv_blade:.1f} | {d.conv_pos:.1f} | "
        f"{100 * d.wrist_limit:.0f} | {100 * d.out:.1f} | {d.out_err:.1f} | "
        f"{d.lag1:.1f} / {d.lag2:.1f} / {d.lag3:.1f} |"
    )


def _geometry(ws_root: str, n: int, seed: int, data: Path | None) -> None:
    """Print the targets' reach and blade-to-arm angle quantiles per level (and per real replay)."""
    from generator.physics.track import normalise_poses

    print(
        "| source | reach / H p50 / p90 / p99 | frames with reach > 0.386 H % | "
        "blade-to-arm angle p10 / p50 / p90 deg |"
    )
    print("|---|---|---|---|")
    if data is not None:
        from world_motion import REAL

        from generator.replay import resample
        from generator.replay.bsor_reader import read_bsor

        for name in REAL:
            if (data / "replays" / name).exists():
                rec = resample(read_bsor(data / "replays" / name), 60.0)
                h = float(rec.height)
                print(f"| {name} | " + _geometry_cells([_arm_geometry(normalise_poses(rec.poses, h, h)[0], h)]))
    for lv, plays in _world_plays_by_level(ws_root, n, seed):
        parts = [_arm_geometry(normalise_poses(poses, h, h)[0], h) for poses, _, h in plays]
        print(f"| world {lv} ({len(plays)} plays) | " + _geometry_cells(parts), flush=True)


def _arm_geometry(centred: np.ndarray, height: float) -> np.ndarray:
    """Per frame and hand: shoulder → controller distance / height and the blade-to-arm angle (deg), (2F, 2)."""
    from generator.physics.body import EYE, HEADSET_FORWARD, SHOULDER, SHOULDER_WIDTH
    from generator.physics.track import quat_to_matrix

    mat = quat_to_matrix(centred[:, :, 3:])
    out = []
    for j, side in ((1, -1.0), (2, 1.0)):
        shoulder = centred[:, 0, :3] + np.array(
            [side * SHOULDER_WIDTH / 2 * height, -(EYE - SHOULDER) * height, -HEADSET_FORWARD]
        )
        arm = centred[:, j, :3] - shoulder
        dist = np.linalg.norm(arm, axis=-1)
        cos = np.sum(mat[:, j, :, 2] * arm, -1) / np.maximum(dist, 1e-9)
        out.append(np.stack([dist / height, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))], -1))
    return np.concatenate(out)


def _geometry_cells(parts: list[np.ndarray]) -> str:
    from generator.physics.body import arm_length

    x = np.concatenate(parts)
    r, a = np.percentile(x[:, 0], [50, 90, 99]), np.percentile(x[:, 1], [10, 50, 90])
    return (
        f"{r[0]:.3f} / {r[1]:.3f} / {r[2]:.3f} | {100 * np.mean(x[:, 0] > arm_length(1.0)):.1f} | "
        f"{a[0]:.0f} / {a[1]:.0f} / {a[2]:.0f} |"
    )


def _split_one(centred: np.ndarray, times: np.ndarray, height: float, bodies: dict) -> dict:
    """One play's error parts (centred poses of a player of ``height``; see the module docstring)."""
    import dataclasses

    from generator.physics.track import Tracker, quat_to_matrix

    if height not in bodies:
        base = Tracker(height=height)
        bodies[height] = (base, Tracker(dataclasses.replace(base.config, rot_weight=0.0), height))
    tr, pos_only = bodies[height]
    res = tr.track(centred, times)
    pos, mat = centred[:, :, :3], quat_to_matrix(centred[:, :, 3:])
    sim = res.poses[:, 1:, :3]
    out = res.reach > 1.0
    row = {
        "dyn": res.pos_error[:, 1:].mean(),
        "out": out.mean(),
        "out_err": res.pos_error[:, 1:][out].mean() if out.any() else np.nan,
        "ik": _ik_errors(tr, pos, mat, range(len(pos)), tr.config.ik_iterations)[0],
    }
    row.update({f"lag{k}": 100 * np.linalg.norm(sim[k:] - pos[:-k, 1:], axis=-1).mean() for k in (1, 2, 3)})
    frames = range(0, len(pos), 15)
    row["conv"], row["conv_blade"], row["wrist_limit"] = _ik_errors(tr, pos, mat, frames, 80)
    row["conv_pos"] = _ik_errors(pos_only, pos, mat, frames, 80)[0]
    return row


def _ik_errors(tr, pos: np.ndarray, mat: np.ndarray, frames, iterations: int) -> tuple[float, float, float]:
    """The kinematic IK alone (no dynamics), warm-started frame to frame: mean hand error cm, blade error deg,
    and the share of wrist joints at a range limit."""
    import mujoco

    m, d = tr.model, mujoco.MjData(tr.model)
    wrist = np.array(["wrist" in m.joint(j).name for j in range(m.njnt)])
    q = tr._ik_solve(tr.ready.copy(), pos[0], mat[0], tr.config.init_iterations)  # noqa: SLF001 — a diagnostic
    err, blade, limit = [], [], []
    for k in frames:
        q = tr._ik_solve(q, pos[k], mat[k], iterations) if k else q  # noqa: SLF001
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        xmat = d.site_xmat[tr.sites].reshape(3, 3, 3)
        err.append(100 * np.linalg.norm(d.site_xpos[tr.sites[1:]] - pos[k, 1:], axis=-1))
        blade.append(np.degrees(np.arccos(np.clip(np.sum(xmat[1:, :, 2] * mat[k, 1:, :, 2], -1), -1, 1))))
        limit.append(((q <= tr.q_lo + 1e-6) | (q >= tr.q_hi - 1e-6))[wrist])
    return float(np.mean(err)), float(np.mean(blade)), float(np.mean(limit))


LIMIT_JOINTS = ("wrist_pro", "wrist_flex", "wrist_dev", "shoulder_rot", "shoulder_abd", "elbow")


def _limits(ws_root: str, n: int, seed: int, data: Path | None) -> None:
    """Print, per level (and per real replay), the IK-only hand error, the same with the roll ignored, and per
    arm joint the share of hand-frames at a range limit with their mean hand error (``share % / cm``)."""
    from generator.physics.track import normalise_poses

    print(
        "| source | plays | IK only cm | IK only, roll ignored cm | no wrist joint at a limit % / cm | "
        + " | ".join(LIMIT_JOINTS)
        + " |"
    )
    print("|---" * (5 + len(LIMIT_JOINTS)) + "|")
    bodies: dict = {}
    if data is not None:
        from world_motion import REAL

        from generator.replay import resample
        from generator.replay.bsor_reader import read_bsor

        for name in REAL:
            if (data / "replays" / name).exists():
                rec = resample(read_bsor(data / "replays" / name), 60.0)
                h, f = round(float(rec.height), 2), min(rec.n_frames, 3600)
                row = _limits_one(normalise_poses(rec.poses[:f], h, h)[0], h, bodies)
                print(f"| real {name} | 1 | " + _limits_cells([row]), flush=True)
    for lv, plays in _world_plays_by_level(ws_root, n, seed):
        rows = [
            _limits_one(normalise_poses(poses, round(h, 2), round(h, 2))[0], round(h, 2), bodies)
            for poses, _, h in plays
        ]
        print(f"| world {lv} | {len(rows)} | " + _limits_cells(rows), flush=True)


def _limits_one(centred: np.ndarray, height: float, bodies: dict) -> dict:
    """One play's per hand-frame IK-only errors (cm; default and roll ignored) and joints at a limit (2F, J)."""
    import dataclasses

    from generator.physics.track import Tracker, quat_to_matrix

    if height not in bodies:
        base = Tracker(height=height)
        bodies[height] = (base, Tracker(dataclasses.replace(base.config, roll_weight=0.0), height))
    tr, free_roll = bodies[height]
    pos, mat = centred[:, :, :3], quat_to_matrix(centred[:, :, 3:])
    err, q = _ik_frames(tr, pos, mat)
    names = [tr.model.joint(j).name for j in range(tr.model.njnt)]
    at = (q <= tr.q_lo + 1e-3) | (q >= tr.q_hi - 1e-3)  # (F, njnt)
    lim = np.concatenate(
        [np.stack([at[:, names.index(f"{side}_{j}")] for j in LIMIT_JOINTS], -1) for side in ("left", "right")]
    )  # (2F, J): left frames, then right
    return {
        "err": np.concatenate([err[:, 0], err[:, 1]]),
        "free": _ik_frames(free_roll, pos, mat)[0].mean(),
        "limit": lim,
    }


def _ik_frames(tr, pos: np.ndarray, mat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tracker's kinematic IK alone, warm-started, every frame: hand errors (F, 2) cm and joint angles."""
    import mujoco

    m, d = tr.model, mujoco.MjData(tr.model)
    q = tr._ik_solve(tr.ready.copy(), pos[0], mat[0], tr.config.init_iterations)  # noqa: SLF001 — a diagnostic
    err, qs = [], []
    for k in range(len(pos)):
        q = tr._ik_solve(q, pos[k], mat[k], tr.config.ik_iterations) if k else q  # noqa: SLF001
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        err.append(100 * np.linalg.norm(d.site_xpos[tr.sites[1:]] - pos[k, 1:], axis=-1))
        qs.append(q.copy())
    return np.array(err), np.array(qs)


def _limits_cells(rows: list[dict]) -> str:
    err = np.concatenate([r["err"] for r in rows])
    lim = np.concatenate([r["limit"] for r in rows])
    free = lim[:, :3].sum(1) == 0
    cells = [
        f"{100 * lim[:, j].mean():.0f} / {err[lim[:, j]].mean() if lim[:, j].any() else float('nan'):.1f}"
        for j in range(len(LIMIT_JOINTS))
    ]
    return (
        f"{err.mean():.2f} | {np.mean([r['free'] for r in rows]):.2f} | "
        f"{100 * free.mean():.0f} / {err[free].mean():.1f} | " + " | ".join(cells) + " |"
    )


def _grid_estimate(ws, reader, mean_play_s: float, plays_per_s: float) -> None:
    """Time to track the paper split's N ∪ R grid on this run's throughput (2 workers)."""
    from psp.generate import GRIDS, grid_pairs, grid_split

    try:
        pairs = grid_pairs(grid_split(ws), GRIDS)
    except Exception as exc:  # noqa: BLE001 — a workspace without a split just has no estimate
        print(f"grid estimate: none ({exc})")
        return
    maps = pairs["map_id"].nunique()
    for name, n in (("paper mode (3 reference players × grid maps)", 3 * maps), ("per pair", len(pairs))):
        print(
            f"grid {name}: {n} plays ≈ {n / plays_per_s / 60:.1f} min at the measured {plays_per_s:.2f} plays/s "
            f"(mean play {mean_play_s:.1f} s)"
        )


if __name__ == "__main__":
    raise SystemExit(main())
