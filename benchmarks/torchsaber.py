"""TorchSaber speed (and the agreement figures quoted beside it).

Prints, for ``king-for-a-day-expertplus`` (ExpertPlus, 1 330 notes, 3:55 at 72 Hz):
  * time to score the replay once (native frames, and resampled to 60 Hz),
  * frames·candidates per second with 32 candidates (the replay plus noisy copies), CPU and CUDA,
  * the reward of 32 candidates × a 64-frame window (median of many calls), alone and batched 8 windows a call,
  * optionally (--long) peak memory for a 10-minute map × 64 candidates (the map tiled 2.6×).
Timings on the shared 2-core CPU container are taken under load from other jobs; rerun to compare.

    .venv/bin/python benchmarks/torchsaber.py [--data ../shared/data] [--long] [--threads N]
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from generator.beatmap import load_beatmap  # noqa: E402
from generator.replay import read_bsor, resample  # noqa: E402
from generator.torchsaber import Lambdas, prepare_scene, run_scene, simulate, window_reward  # noqa: E402
from generator.torchsaber.events import agreement, recorded_outcomes  # noqa: E402

CPU_TIMES: list[float] = []
CPU_ALL: list[list[float]] = []


def timed(fn, reps=1):
    """Wall seconds of each call; the best call's process CPU seconds go to CPU_TIMES (less load-sensitive),
    every call's to CPU_ALL."""
    out, ts, cs = None, [], []
    for _ in range(reps):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    CPU_TIMES.append(cs[int(np.argmin(ts))])
    CPU_ALL.append(cs)
    return out, ts


def candidates(rec, C, seed=0):
    """The replay's poses plus C−1 copies with smooth hand offsets (so candidates differ)."""
    g = np.random.default_rng(seed)
    p = np.repeat(rec.poses[None].astype(np.float32), C, 0)
    F = p.shape[1]
    for c in range(1, C):
        drift = np.cumsum(g.normal(0, 0.002, (F, 2, 3)), 0).astype(np.float32)
        p[c, :, 1:, :3] += np.clip(drift, -0.1, 0.1)
    return torch.from_numpy(p)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT / ".." / "shared" / "data")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    ap.add_argument("--long", action="store_true", help="also the 10-minute × 64-candidate memory check")
    args = ap.parse_args()
    import os

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if args.threads:
        torch.set_num_threads(args.threads)
    data = args.data.resolve()
    bm = load_beatmap(data / "maps" / "king-for-a-day", "ExpertPlus")
    rec = read_bsor(data / "replays" / "king-for-a-day-expertplus.bsor")
    dur = rec.times[-1] - rec.times[0]
    print(
        f"king-for-a-day ExpertPlus: {len(bm.notes)} notes, {len(bm.bombs)} bombs, {rec.n_frames} frames "
        f"({rec.rate:.0f} Hz, {dur:.0f} s); torch {torch.__version__}, {torch.get_num_threads()} CPU threads; "
        "shared, loaded machine"
    )

    _score_one_replay(bm, rec, dur)
    for dev in ["cpu"] + (["cuda"] if torch.cuda.is_available() else []):
        _bench_device(dev, bm, rec)
    if args.long:
        _ten_minute_map(bm, rec, dur)


def _score_one_replay(bm, rec, dur: float) -> None:
    """simulate() on the whole replay at its native rate and resampled to 60 Hz, with its agreement with the
    game's recorded outcomes."""
    simulate(bm, rec, device="cpu")  # warm-up
    res, ts = timed(lambda: simulate(bm, rec, device="cpu"), 3)
    ro, _ = recorded_outcomes(bm, rec.events)
    a = agreement(res.outcome, ro)
    print(
        f"score one replay (native {rec.rate:.0f} Hz, CPU): best {min(ts):.3f} s, median {statistics.median(ts):.3f} s "
        f"= {dur / min(ts):.0f} s of gameplay per s (CPU {CPU_TIMES[-1]:.3f} s)  [agreement {a['good_agreement']:.4f}, "
        f"failures recall {a['recall']:.2f} precision {a['precision']:.2f}]"
    )
    r60 = resample(rec, 60.0)
    res60, ts60 = timed(lambda: simulate(bm, r60, device="cpu"), 3)
    a60 = agreement(res60.outcome, ro)
    print(
        f"score one replay (resampled 60 Hz, CPU): best {min(ts60):.3f} s  [agreement {a60['good_agreement']:.4f}, "
        f"recall {a60['recall']:.2f} precision {a60['precision']:.2f}]"
    )


def _bench_device(dev: str, bm, rec) -> None:
    """On one device: the full map × 32 candidates, one window's reward, and many jobs' windows in one call."""
    C = 32
    scene = prepare_scene(bm, rec.height, rec.metadata.get("jump_distance"), dev)
    poses = candidates(rec, C).unsqueeze(0).to(dev)
    times = torch.as_tensor(rec.times, dtype=torch.float64, device=dev).unsqueeze(0)

    def go():
        out = run_scene(scene, poses, times)
        if dev == "cuda":
            torch.cuda.synchronize()
        return out

    go()
    out, tb = timed(go, 2)
    fc = rec.n_frames * C / min(tb)
    print(
        f"{dev}: full map × {C} candidates: {min(tb):.2f} s (CPU {CPU_TIMES[-1]:.2f} s) "
        f"→ {fc:,.0f} frames·candidates/s "
        f"(mean score {float(out.score.mean()):.3f})"
    )

    T, reps = 64, 30
    f0 = int(np.searchsorted(rec.times, 100.0))
    win = poses[:, :, f0 : f0 + T]
    wt = times[:, f0 : f0 + T]
    window_reward(scene, win, wt, Lambdas())

    def rewarded(p, t):
        def call():
            r = window_reward(scene, p, t, Lambdas())
            if dev == "cuda":
                torch.cuda.synchronize()
            return r

        return call

    _, tw = timed(rewarded(win, wt), reps)
    print(
        f"{dev}: reward of {C} candidates × {T}-frame window: median {1e3 * statistics.median(tw):.1f} ms, "
        f"best {1e3 * min(tw):.1f} ms (CPU of the best call {1e3 * CPU_TIMES[-1]:.1f} ms, "
        f"CPU median {1e3 * statistics.median(CPU_ALL[-1]):.1f} ms)"
    )

    # a rollout scores many jobs' windows per call: J windows (song positions 25 s apart) × C
    J = 8
    starts = [int(np.searchsorted(rec.times, 20.0 + 25.0 * j)) for j in range(J)]
    winj = torch.cat([poses[:, :, s : s + T] for s in starts])
    wtj = torch.cat([times[:, s : s + T] for s in starts])
    window_reward(scene, winj, wtj, Lambdas())

    _, tj = timed(rewarded(winj, wtj), 10)
    print(
        f"{dev}: reward of {J} windows × {C} candidates × {T} frames in one call: median "
        f"{1e3 * statistics.median(tj):.1f} ms = {1e3 * statistics.median(tj) / J:.1f} ms per window"
    )


def _ten_minute_map(bm, rec, dur: float) -> None:
    """Memory check: a 10-minute map (king-for-a-day's notes tiled, the replay's motion tiled to match) × 64
    candidates on CPU."""
    reps_ = int(np.ceil(600.0 / dur))
    notes = bm.notes
    cat = {
        f.name: np.concatenate([getattr(notes, f.name) + (k * dur if f.name == "time" else 0) for k in range(reps_)])
        for f in dataclasses.fields(notes)
    }
    long_bm = dataclasses.replace(bm, notes=type(notes)(**cat))
    F = rec.n_frames
    t_long = np.concatenate([rec.times + k * dur for k in range(reps_)])
    keep = t_long <= rec.times[0] + 600.0
    C = 64
    scene = prepare_scene(long_bm, rec.height, rec.metadata.get("jump_distance"), "cpu")
    base = candidates(rec, C)
    poses = base.repeat(1, reps_, 1, 1)[:, keep].unsqueeze(0)
    times = torch.as_tensor(t_long[keep]).unsqueeze(0)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    _out = run_scene(scene, poses, times)  # held until RSS is read, as a caller would
    el = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"10-minute map ({len(long_bm.notes)} notes, {int(keep.sum())} frames) × {C} candidates on CPU: "
        f"{el:.1f} s, peak RSS {rss1:.0f} MiB (inputs alone {poses.numel() * 4 / 2**20:.0f} MiB; "
        f"{rss0:.0f} MiB before)  F={F}"
    )


if __name__ == "__main__":
    main()
