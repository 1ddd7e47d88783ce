"""Physics tracking on world plays (``--from human``): tracking error, the TorchSaber score of the original vs
the tracked motion, saturation — per difficulty — and the tracker's speed.

Plays are drawn per difficulty level (seeded) from a built world (``--workspace``), tracked one process per
worker (``--jobs``), each worker single-threaded. Speed: simulated seconds per CPU second of the tracking
alone (the one-core rate, robust to a shared CPU), and per wall-clock second. The N ∪ R grid estimate: the paper mode's jobs (3 reference players ×
every grid map) and the per-pair jobs, times the mean play duration, over the measured throughput on 2 cores.

    .venv/bin/python benchmarks/physics.py --workspace WS [--plays 200] [--jobs 2] [--seed 0] [--real DIR]
                                          [--k-to-p]

``--real DIR`` (the shared data folder) also tracks the real BSOR replays that come with their maps (resampled
to 60 Hz): real motion is humanly possible by construction, so its tracking error is the body's and the
controller's own.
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
    ws_root, chunk = args
    import torch
    torch.set_num_threads(1)
    from generator.physics.play import track_and_score
    from generator.world.store import WorldReader
    from psp.workspace import Workspace
    reader = WorldReader.open(Workspace.at(ws_root).world_paths())
    bodies, rows = {}, []
    for map_id, plays in chunk.groupby("map_id", sort=False):
        bm = reader.beatmap(map_id)
        pids = plays["player_id"].tolist()
        poses, times, heights = reader.map_trajectories(map_id, pids, bm)
        got = track_and_score(bm, poses, times, heights, pids, map_id, bodies)
        for pid, orig, g in zip(pids, plays["score"], got):
            rows.append({"player_id": pid, "map_id": map_id, "orig": float(orig), "sim_s": len(times) / 60.0, **g})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--plays", type=int, default=200, help="plays per difficulty level")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--real", type=Path, default=None, help="shared data folder: also track its BSOR replays")
    ap.add_argument("--k-to-p", action="store_true",
                    help="also the K → P score drop per level from WS's P.csv (psp generate --from K) and K.csv")
    a = ap.parse_args(argv)
    if a.real is not None:
        _real(a.real)
    if a.k_to_p:
        _k_to_p(a.workspace)
    if a.plays == 0:
        return 0
    from generator.world.store import WorldReader
    from psp.workspace import Workspace
    ws = Workspace.at(a.workspace)
    reader = WorldReader.open(ws.world_paths())
    plays = reader.play_table().merge(reader.maps[["map_id", "difficulty"]], on="map_id")
    rng = np.random.default_rng(a.seed)
    picked = pd.concat([g.iloc[np.sort(rng.choice(len(g), min(a.plays, len(g)), replace=False))]
                        for _, g in plays.groupby("difficulty")])
    chunks = np.array_split(np.arange(len(picked)), max(1, a.jobs * 8))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = [r for part in pool.map(_worker, [(a.workspace, picked.iloc[c]) for c in chunks if len(c)])
                for r in part]
    wall = time.perf_counter() - t0
    df = pd.DataFrame(rows).merge(picked[["player_id", "map_id", "difficulty"]], on=["player_id", "map_id"])
    print(f"# {len(df)} world plays tracked in {wall:.0f} s on {a.jobs} workers ({os.cpu_count()} cores)")
    print("| level | plays | hand cm | hand cm, in reach | frames out of reach % | head cm | blade deg | "
          "saturated % | score orig | score P | drop |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for lv in [x for x in LEVELS if x in set(df["difficulty"])]:
        g = df[df["difficulty"] == lv]
        print(f"| {lv} | {len(g)} | {g.hand_cm.mean():.1f} | {g.hand_cm_in_reach.mean():.1f} | "
              f"{100 * g.out_of_reach.mean():.1f} | {g.head_cm.mean():.1f} | {g.blade_deg.mean():.1f} | "
              f"{100 * g.saturated.mean():.1f} | {g.orig.mean():.3f} | {g.score.mean():.3f} | "
              f"{(g.orig - g.score).mean():.3f} |")
    print(f"speed: {df.sim_s.sum() / df.cpu_s.sum():.1f}× real time on one core (simulated s / tracking CPU s); "
          f"{df.sim_s.sum() / df.wall_s.sum():.1f}× per worker by wall clock (lower when the CPU is shared)")
    _grid_estimate(ws, reader, df.sim_s.mean(), len(df) / wall)
    return 0


def _k_to_p(ws_root: str) -> None:
    """Per level: K's score of the grid pairs' rollouts and P's score of the same rollouts tracked."""
    from psp.tables import select_synthetic
    from psp.workspace import Workspace
    ws = Workspace.at(ws_root)
    p = pd.read_csv(ws.synthetic_csv("P"), dtype={"player_id": str, "map_id": str})
    k = select_synthetic(pd.read_csv(ws.synthetic_csv("K"), dtype={"player_id": str, "map_id": str}))
    m = p[p["origin"] == "K"].merge(k[["player_id", "map_id", "score"]], on=["player_id", "map_id"],
                                    suffixes=("_P", "_K"))
    m["level"] = m["map_id"].str.rsplit("-", n=1).str[1]
    print(f"# K → P on {len(m)} grid pairs (r(K, P) = {m['score_K'].corr(m['score_P']):.3f})")
    print("| level | pairs | K | P | drop | hand cm | blade deg | saturated % |")
    print("|---|---|---|---|---|---|---|---|")
    for lv in [x for x in LEVELS if x in set(m["level"])]:
        g = m[m["level"] == lv]
        print(f"| {lv} | {len(g)} | {g.score_K.mean():.3f} | {g.score_P.mean():.3f} | "
              f"{(g.score_K - g.score_P).mean():.3f} | {g.hand_cm.mean():.1f} | {g.blade_deg.mean():.1f} | "
              f"{100 * g.saturated.mean():.1f} |")


def _real(data: Path) -> None:
    """Track the shared BSOR replays on their maps; TorchSaber scores of the 60 Hz original and the tracked."""
    from world_motion import REAL

    from generator.beatmap import load_beatmap
    from generator.physics.track import track_recording
    from generator.replay import resample
    from generator.replay.bsor_reader import read_bsor
    from generator.torchsaber.simulate import simulate
    print("| real replay | s | hand cm | hand cm, in reach | frames out of reach % | head cm | blade deg | "
          "saturated % | score orig | score P |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, (folder, diff) in REAL.items():
        if not (data / "replays" / name).exists():
            continue
        rec = resample(read_bsor(data / "replays" / name), 60.0)
        bm = load_beatmap(data / "maps" / folder, diff)
        tracked, tr = track_recording(rec)
        s = tr.summary()
        print(f"| {name} | {rec.n_frames / 60:.0f} | {s['hand_cm']:.1f} | {s['hand_cm_in_reach']:.1f} | "
              f"{100 * s['out_of_reach']:.1f} | {s['head_cm']:.1f} | {s['blade_deg']:.1f} | {100 * s['saturated']:.1f} | "
              f"{simulate(bm, rec, device='cpu').score:.3f} | {simulate(bm, tracked, device='cpu').score:.3f} |",
              flush=True)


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
        print(f"grid {name}: {n} plays ≈ {n / plays_per_s / 60:.1f} min at the measured {plays_per_s:.2f} plays/s "
              f"(mean play {mean_play_s:.1f} s)")


if __name__ == "__main__":
    raise SystemExit(main())
