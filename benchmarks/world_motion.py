"""Is the world's motion human-like? The same measurements on real replays and on world plays.

For every good cut (TorchSaber's verdict and cut time, on both kinds of recordings) this measures:

* swing speed: the saber tip's speed (m/s) over the frame into the cut;
* back-swing angle: degrees the blade turned before the cut, walking back while it keeps turning the
  same way (≤ 0.5 s) — uncapped, unlike the game's 100° rating;
* follow-through angle: the same walk forward after the cut;
* hand path: metres the controller travelled between consecutive cuts of the same hand;
* head acceleration: per frame, the headset's horizontal and vertical acceleration (m/s², second differences
  of its position after a 5-frame box filter), at p50/p90/p99/p99.9 — what the tracker's virtual legs and
  spine must produce.

Real: the shared BSOR replays that come with their maps, resampled to 60 Hz. World: plays of a built
world (``--workspace``), or a fresh micro world. Percentiles are printed side by side.

    .venv/bin/python benchmarks/world_motion.py --workspace WS [--plays 300]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
REAL = {
    "as-it-was-normal.bsor": ("as-it-was", "Normal"),
    "bang-normal.bsor": ("bang", "Normal"),
    "naughty-little-demon-easy.bsor": ("naughty-little-demon", "Easy"),
    "king-for-a-day-expertplus.bsor": ("king-for-a-day", "ExpertPlus"),
}
PCT = (10, 25, 50, 75, 90)
HEAD_PCT = (50, 90, 99, 99.9)


def _blade(poses: np.ndarray):
    """Hilt and unit blade direction (F, 2, 3) of the left/right controllers."""
    import torch

    from generator.torchsaber.saber import saber_segment

    hilt, tip = saber_segment(torch.as_tensor(np.asarray(poses[:, 1:3], dtype=np.float64)))
    hilt, tip = hilt.numpy(), tip.numpy()
    u = tip - hilt
    return hilt, tip, u / np.linalg.norm(u, axis=-1, keepdims=True)


def swing_measures(recording, beatmap, sim) -> dict[str, np.ndarray]:
    """Per good cut: tip speed, back-swing and follow-through angles; per same-hand pair: hand path."""
    times = recording.times
    hilt, tip, u = _blade(recording.poses)
    F = len(times)
    good = np.nonzero(sim.outcome == 0)[0]
    colour = np.asarray(beatmap.notes.color)[good]
    fc = np.clip(np.searchsorted(times, sim.cut_time[good]), 1, F - 2)  # first frame at/after the cut
    out = {"tip_speed": [], "backswing": [], "followthrough": [], "hand_path": []}
    step = np.cross(u[:-1], u[1:])  # (F-1, 2, 3) rotation of each frame
    ang = np.degrees(np.arcsin(np.clip(np.linalg.norm(step, axis=-1), 0, 1)))
    dt = np.diff(times)
    W = int(round(0.5 / max(np.median(dt), 1e-3)))
    path = np.concatenate([np.zeros((1, 2)), np.cumsum(np.linalg.norm(np.diff(hilt, axis=0), axis=-1), axis=0)])
    for h in (0, 1):
        f = fc[colour == h]
        if not len(f):
            continue
        v = np.linalg.norm(tip[f, h] - tip[f - 1, h], axis=-1) / np.maximum(times[f] - times[f - 1], 1e-6)
        axis_c = step[f - 1, h]  # rotation into the cut
        # back: frames f-1, f-2, ... while rotating the same way; forward: f, f+1, ...
        back = np.clip(f[:, None] - 1 - np.arange(W)[None, :], 0, F - 2)
        fwd = np.clip(f[:, None] + np.arange(W)[None, :], 0, F - 2)
        same_b = (step[back, h] * axis_c[:, None, :]).sum(-1) > 0
        same_f = (step[fwd, h] * axis_c[:, None, :]).sum(-1) > 0
        run_b = np.cumprod(same_b, axis=1).astype(bool)
        run_f = np.cumprod(same_f, axis=1).astype(bool)
        out["tip_speed"].append(v)
        out["backswing"].append((ang[back, h] * run_b).sum(1))
        out["followthrough"].append((ang[fwd, h] * run_f).sum(1))
        out["hand_path"].append(np.diff(path[np.sort(f), h]))
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()}


def head_acceleration(recording) -> dict[str, np.ndarray]:
    """Per frame: the headset's horizontal and vertical |acceleration| (m/s²), 5-frame box-filtered first."""
    pos = np.asarray(recording.poses)[:, 0, :3]
    dt = float(np.median(np.diff(recording.times)))
    box = np.ones(5) / 5
    smooth = np.stack([np.convolve(pos[:, i], box, mode="valid") for i in range(3)], 1)
    a = np.diff(smooth, 2, axis=0) / dt**2
    return {"head_acc_h": np.linalg.norm(a[:, [0, 2]], axis=1), "head_acc_v": np.abs(a[:, 1])}


def real_measures(data: Path) -> dict[str, np.ndarray]:
    from generator.beatmap import load_beatmap
    from generator.replay import resample
    from generator.replay.bsor_reader import read_bsor
    from generator.torchsaber.simulate import simulate

    acc: dict[str, list] = {}
    for name, (folder, diff) in REAL.items():
        f = data / "replays" / name
        if not f.exists():
            continue
        rec = resample(read_bsor(f), 60.0)
        bm = load_beatmap(data / "maps" / folder, diff)
        m = swing_measures(rec, bm, simulate(bm, rec, device="cpu")) | head_acceleration(rec)
        for k, v in m.items():
            acc.setdefault(k, []).append(v)
        print(f"  real {name}: {len(m['tip_speed'])} good cuts")
    return {k: np.concatenate(v) for k, v in acc.items()}


def world_measures(ws: Path, n_plays: int, seed: int = 0) -> dict[str, np.ndarray]:
    import pandas as pd

    from generator.torchsaber.simulate import simulate
    from generator.world import WorldPaths, WorldReader

    paths = WorldPaths(
        ws / "world" / "maps",
        ws / "world" / "plays",
        ws / "world" / "players.csv",
        ws / "world" / "maps.csv",
        ws / "scores" / "human.csv",
        ws / "manifest.json",
    )
    reader = WorldReader.open(paths)
    human = pd.read_csv(paths.human_csv)
    pick = human.sample(n=min(n_plays, len(human)), random_state=seed)
    acc: dict[str, list] = {}
    for row in pick.itertuples():
        rec = reader.recording(row.player_id, row.map_id)
        bm = reader.beatmap(row.map_id)
        m = swing_measures(rec, bm, simulate(bm, rec, device="cpu")) | head_acceleration(rec)
        for k, v in m.items():
            acc.setdefault(k, []).append(v)
    print(f"  world: {len(pick)} plays")
    return {k: np.concatenate(v) for k, v in acc.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", type=Path, required=True)
    ap.add_argument("--plays", type=int, default=300)
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    args = ap.parse_args(argv)
    print("measuring (2-core machine shared with other jobs):")
    real = real_measures(args.data)
    world = world_measures(args.workspace, args.plays)
    units = {"tip_speed": "m/s", "backswing": "deg", "followthrough": "deg", "hand_path": "m"}
    print(f"\n{'measure':22s} {'source':6s} {'n':>6s} " + " ".join(f"p{p:<5d}" for p in PCT))
    for k, unit in units.items():
        for src, m in (("real", real), ("world", world)):
            x = m.get(k, np.zeros(0))
            x = x[np.isfinite(x)]
            q = np.percentile(x, PCT) if len(x) else [np.nan] * len(PCT)
            print(f"{k + ' (' + unit + ')':22s} {src:6s} {len(x):6d} " + " ".join(f"{v:6.2f}" for v in q))
    print(f"\n{'head (m/s²)':22s} {'source':6s} {'frames':>7s} " + " ".join(f"p{p:<5g}" for p in HEAD_PCT))
    for k in ("head_acc_h", "head_acc_v"):
        for src, m in (("real", real), ("world", world)):
            x = m.get(k, np.zeros(0))
            q = np.percentile(x, HEAD_PCT) if len(x) else [np.nan] * len(HEAD_PCT)
            print(f"{k:22s} {src:6s} {len(x):7d} " + " ".join(f"{v:6.2f}" for v in q))
    return 0


if __name__ == "__main__":
    sys.exit(main())
