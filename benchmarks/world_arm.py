"""The measurements behind the world's arm (``generator/world/motion.py``, ``generator/physics/arm.py``): real BSOR
replays against world plays.

    .venv/bin/python benchmarks/world_arm.py --workspace WS [--data ../shared/data] [--maps 12] [--seed 0]

1. **The hand at the cut** (``motion.CUT_HAND``): per hand, a least-squares fit of the controller's place at each
   good cut, relative to the body's shoulder placed under the headset and over the player's height, on the note's
   x and y (m, placement's lanes and layers) and the cut direction; R² and the residual sd. The world's plays get
   the same fit (at their note times).
2. **The cut's lead** (``players`` trait ``anticipation``): the game's cut time minus the note's time, ms.
3. **The arm's share of the turn** (``motion.ARM_SHARE``): over frames whose blade turns faster than 600 °/s, the
   shoulder → controller direction's turn over the blade's; and the median reach over H.
4. **Joint speeds** (``motion.SWING_PULL``): p50 / p99 °/s of the right arm's joints by the tracker's kinematic
   IK, on each replay's first 60 s and on 2 world plays a map.
5. **The elbow's swivel** (``arm.SWIVEL``): the least-squares weights of the directions the elbow leans to, fitted
   to the tracker's IK postures on the real replays, and the angle by which the rule misses their elbows.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from generator.replay.features import quat_to_matrix  # noqa: E402
from generator.torchsaber.placement import LANE_WIDTH, LAYER_END_Y  # noqa: E402
from generator.world.motion import _DIR, shoulder_offset  # noqa: E402

HANDS = ((0, 1, -1.0), (1, 2, 1.0))  # (colour, device index, σ)
FIT_TERMS = ("const", "note x", "note y", "cut x", "cut y")


def _shoulder(head: np.ndarray, height: float, sigma: float) -> np.ndarray:
    return head + shoulder_offset(np.array([float(height)]), sigma)[0]


def _real_replays(data: Path):
    from world_motion import REAL

    from generator.replay import resample
    from generator.replay.bsor_reader import read_bsor

    for name in REAL:
        if (data / "replays" / name).exists():
            yield name, resample(read_bsor(data / "replays" / name), 60.0)


def _cut_rows(poses, times, height, t_cut, lane, layer, direction, device, sigma):
    """Regressors and the controller's place over H (relative to the shoulder) at the cut times."""
    fr = np.clip(np.searchsorted(times, t_cut), 0, len(times) - 1)
    rel = (poses[fr, device, :3] - _shoulder(poses[fr, 0, :3], height, sigma)) / height
    cut = _DIR[np.clip(direction, 0, 8)]
    x = np.stack(
        [np.ones(len(fr)), (lane - 1.5) * LANE_WIDTH, np.asarray(LAYER_END_Y)[layer], cut[:, 0], cut[:, 1]], -1
    )
    return x, rel


def _fit(label: str, parts) -> None:
    x = np.concatenate([p[0] for p in parts])
    y = np.concatenate([p[1] for p in parts])
    w, *_ = np.linalg.lstsq(x, y, rcond=None)
    r2 = 1 - ((y - x @ w) ** 2).sum(0) / ((y - y.mean(0)) ** 2).sum(0)
    terms = ", ".join(f"{t} ({w[i, 0]:+.3f} {w[i, 1]:+.3f} {w[i, 2]:+.3f})" for i, t in enumerate(FIT_TERMS))
    print(
        f"  {label}: n {len(x)}; x y z over H: {terms}; R² {r2[0]:.2f} {r2[1]:.2f} {r2[2]:.2f}; "
        f"resid sd {' '.join(f'{v:.3f}' for v in (y - x @ w).std(0))}"
    )


def _arm_share(poses: np.ndarray, height: float) -> list[tuple[float, float]]:
    out = []
    for _, device, sigma in HANDS:
        d = poses[:, device, :3] - _shoulder(poses[:, 0, :3], height, sigma)
        reach = np.median(np.linalg.norm(d, axis=-1)) / height
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        b = quat_to_matrix(poses[:, device, 3:])[:, :, 2]
        turn_d = np.arccos(np.clip((d[1:] * d[:-1]).sum(-1), -1, 1))
        turn_b = np.arccos(np.clip((b[1:] * b[:-1]).sum(-1), -1, 1))
        fast = np.degrees(turn_b) * 60 > 600
        out.append((float(turn_d[fast].sum() / max(turn_b[fast].sum(), 1e-9)), float(reach)))
    return out


def _speeds(q: np.ndarray) -> str:
    from generator.physics.arm import JOINTS

    v = np.degrees(np.abs(np.diff(q, axis=0))) * 60
    return " ".join(
        f"{n} {np.percentile(v[:, j], 50):.0f}/{np.percentile(v[:, j], 99):.0f}" for j, n in enumerate(JOINTS)
    )


def _ik_arm(rec):
    """The tracker's kinematic IK on a replay's first 60 s (see :func:`_ik_arm_poses`)."""
    from generator.physics.track import normalise_poses

    h, f = round(float(rec.height), 2), min(rec.n_frames, 3600)
    return _ik_arm_poses(normalise_poses(rec.poses[:f], h, h)[0], h)


def _ik_arm_poses(centred: np.ndarray, height: float):
    """The tracker (a body of ``height``), its kinematic IK's joint angles (F, nv) on centred poses, and those of
    the right arm (F, 7)."""
    from physics import _ik_frames

    from generator.physics.track import Tracker

    tracker = Tracker(height=height)
    _, qs = _ik_frames(tracker, centred[:, :, :3], quat_to_matrix(centred[:, :, 3:]))
    names = [tracker.model.joint(j).name for j in range(tracker.model.njnt)]
    right = [
        names.index(f"right_{k}")
        for k in ("shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow", "wrist_pro", "wrist_flex", "wrist_dev")
    ]
    return tracker, qs, qs[:, right]


def _swivel_rows(tracker, qs) -> tuple[list, list]:
    """Per hand-frame (every 2nd): the elbow's unit direction off the shoulder → wrist line, and SWIVEL's
    candidate directions taken ⟂ to that line."""
    import mujoco

    m, d = tracker.model, mujoco.MjData(tracker.model)
    elbows, feats = [], []
    for k in range(0, len(qs), 2):
        d.qpos[:] = qs[k]
        mujoco.mj_kinematics(m, d)
        for side, sigma in (("left", -1.0), ("right", 1.0)):
            s, e, w = (d.xpos[m.body(f"{side}_{b}").id] for b in ("upper_arm", "forearm", "hand"))
            n = (w - s) / np.linalg.norm(w - s)
            perp = lambda v: v - (v @ n) * n  # noqa: E731 — the one projection, named
            el = perp(e - s)
            if np.linalg.norm(el) < 1e-3:
                continue
            blade = d.site_xmat[m.site(f"{side}_controller").id].reshape(3, 3)[:, 2]
            cands = [
                np.array([0, -1.0, 0]),
                np.array([sigma, 0, 0]),
                blade,
                np.array([0, 0, 1.0]),
                sigma * np.cross([0, 1.0, 0], n),
            ]
            elbows.append(el / np.linalg.norm(el))
            feats.append(np.stack([perp(v) for v in cands], -1))
    return elbows, feats


def _swivel_fit(elbows, feats) -> None:
    from generator.physics.arm import SWIVEL

    e, f = np.array(elbows), np.array(feats)
    w, *_ = np.linalg.lstsq(f.reshape(-1, f.shape[-1]), e.reshape(-1), rcond=None)

    def miss(weights):
        v = (f * weights).sum(-1)
        v /= np.linalg.norm(v, axis=-1, keepdims=True)
        a = np.degrees(np.arccos(np.clip((v * e).sum(-1), -1, 1)))
        return f"p50 {np.median(a):.0f}° p90 {np.percentile(a, 90):.0f}°"

    names = list(SWIVEL)
    print(
        f"  fit on {len(e)} hand-frames: "
        + ", ".join(f"{k} {v:+.2f}" for k, v in zip(names, w))
        + f"; misses the elbows by {miss(w)}"
    )
    print(
        f"  arm.SWIVEL as set: {miss(np.array([SWIVEL[k] for k in names]))}; elbow straight down: "
        f"{miss(np.array([1.0, 0, 0, 0, 0]))}"
    )


def _world(ws: Path, n_maps: int, seed: int):
    """World plays of n maps per level (Easy, Normal; 4 plays a map): cut rows at the planned lead, the players'
    leads, arm shares, and the right arm's joint speeds by the same tracker IK as the real replays (2 plays a map)."""
    from generator.physics.track import normalise_poses
    from generator.world import motion
    from generator.world.store import WorldReader
    from psp.workspace import Workspace

    reader = WorldReader.open(Workspace.at(ws).world_paths())
    plays = reader.play_table().merge(reader.maps[["map_id", "difficulty"]], on="map_id")
    lead_of = reader.players.set_index("player_id")["anticipation"]
    rng = np.random.default_rng(seed)
    out = {}
    for level in ("Easy", "Normal"):
        rows, leads, shares, qs = ([], []), [], [], []
        for map_id in rng.choice(plays.loc[plays["difficulty"] == level, "map_id"].unique(), n_maps, replace=False):
            pids = plays.loc[plays["map_id"] == map_id, "player_id"].tolist()[:4]
            bm = reader.beatmap(map_id)
            poses, times, heights = reader.map_trajectories(map_id, pids, bm)
            geom, n = motion.map_geometry(bm), bm.notes
            for c, (pid, h) in enumerate(zip(pids, heights)):
                lead = float(lead_of[pid])
                leads.append(1000 * lead)
                for colour, device, sigma in HANDS:
                    idx = geom.hands[colour].index
                    rows[colour].append(
                        _cut_rows(
                            poses[c],
                            times,
                            h,
                            geom.hands[colour].time + lead,
                            np.asarray(n.pos_x)[idx],
                            np.clip(np.asarray(n.pos_y)[idx], 0, 2).astype(int),
                            np.asarray(n.direction)[idx],
                            device,
                            sigma,
                        )
                    )
                shares.append(_arm_share(poses[c], h))
                if c < 2:
                    hh = round(float(h), 2)
                    qs.append(_ik_arm_poses(normalise_poses(poses[c], hh, hh)[0], hh)[2])
        out[level] = rows, np.array(leads), np.array(shares), np.concatenate(qs)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", type=Path, required=True)
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    ap.add_argument("--maps", type=int, default=12, help="world maps per level (Easy, Normal), 4 plays each")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    real = list(_real_replays(args.data))
    world = _world(args.workspace, args.maps, args.seed)
    print("1. the hand at the cut, relative to the shoulder")
    for colour, device, sigma in HANDS:
        parts = []
        for _, rec in real:
            ev = rec.events
            nid, good = ev.note_id, np.isfinite(ev.pre)
            k = good & ((nid // 10) % 10 == colour) & (nid % 10 < 8)
            parts.append(
                _cut_rows(
                    rec.poses,
                    rec.times,
                    rec.height,
                    ev.event_time[k],
                    (nid[k] // 1000) % 10,
                    (nid[k] // 100) % 10,
                    nid[k] % 10,
                    device,
                    sigma,
                )
            )
        _fit(f"real, {'left right'.split()[colour]} hand", parts)
    for level, (rows, *_) in world.items():
        for colour in (0, 1):
            _fit(
                f"world {level}, {'left right'.split()[colour]} hand (at the note's time + the player's lead)",
                rows[colour],
            )
    print("2. the cut's lead: cut time − note time, ms, p10 / p50 / p90")
    for name, rec in real:
        lead = 1000 * (rec.events.event_time - rec.events.spawn_time)[np.isfinite(rec.events.pre)]
        print(f"  real {name}: " + " / ".join(f"{v:.0f}" for v in np.percentile(lead, [10, 50, 90])))
    for level, (_, leads, _, _) in world.items():
        print(
            f"  world {level} (the players' anticipation trait): "
            + " / ".join(f"{v:.0f}" for v in np.percentile(leads, [10, 50, 90]))
        )
    print("3. the arm's share of the blade's turn (left, right) and median reach / H (left, right)")
    for name, rec in real:
        s = _arm_share(rec.poses, rec.height)
        print(f"  real {name}: share {s[0][0]:.2f} {s[1][0]:.2f}; reach {s[0][1]:.3f} {s[1][1]:.3f}")
    for level, (_, _, shares, _) in world.items():
        m = shares.mean(0)
        print(
            f"  world {level} ({len(shares)} plays): share {m[0, 0]:.2f} {m[1, 0]:.2f}; "
            f"reach {m[0, 1]:.3f} {m[1, 1]:.3f}"
        )
    print("4. right-arm joint speeds, p50/p99 °/s  |  5. the elbow's swivel")
    elbows, feats = [], []
    for name, rec in real:
        tracker, qs, right = _ik_arm(rec)
        print(f"  real {name} (tracker IK): {_speeds(right)}")
        e, f = _swivel_rows(tracker, qs)
        elbows += e
        feats += f
    for level, (*_, qs) in world.items():
        print(f"  world {level} (tracker IK): {_speeds(qs)}")
    _swivel_fit(elbows, feats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
