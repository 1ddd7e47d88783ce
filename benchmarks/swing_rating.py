"""Swing-rating agreement with the game on the shared replays, game-score checks, and rating speed.

    .venv/bin/python benchmarks/swing_rating.py [--data DIR] [--no-resample]

Per replay: the good cuts' swing score 0.7·pre + 0.3·post (points of 100) from our ratings on the
replay's native frames against the game's recorded (clamped) ratings — MAE, Pearson r, max error, share
within 1 point; the same on the recording resampled to 60 Hz (what rating on a fixed grid costs); the game
score from the recorded outcomes/ratings/distances (checks the combo rules) and from our ratings. Then
time per 1 000 cuts for batched synthetic trajectories (CPU; CUDA when present).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from generator.beatmap.types import KIND_ARC_HEAD, KIND_CHAIN_HEAD, KIND_CHAIN_LINK, KIND_NORMAL  # noqa: E402
from generator.replay import read_bsor, resample  # noqa: E402
from generator.torchsaber.rating import note_plane_crossing, recorded_cut_ratings, swing_agreement, swing_ratings  # noqa: E402
from generator.torchsaber.saber import saber_segment  # noqa: E402
from generator.torchsaber.scoring import game_score  # noqa: E402

SCORING_KIND = {3: KIND_NORMAL, 4: KIND_ARC_HEAD, 6: KIND_CHAIN_HEAD, 7: KIND_CHAIN_LINK}


def replay_scores(rec, res) -> tuple[int, int]:
    ev = rec.events
    note = ev.event_type != 3
    kinds = np.array([SCORING_KIND.get(int(s), KIND_NORMAL) for s in ev.extra["scoring_type"][note]])
    walls = rec.metadata.get("walls", {}).get("time", ())
    args = (ev.event_type[note], ev.pre[note], ev.post[note], ev.cut_distance[note], kinds, ev.event_time[note])
    recorded_inputs = game_score(*args, bomb_hit_time=ev.event_time[~note], wall_hit_time=walls)
    pre, post = ev.pre.copy(), ev.post.copy()
    pre[res["index"]], post[res["index"]] = res["pre"], res["post"]
    ours = game_score(
        ev.event_type[note],
        pre[note],
        post[note],
        ev.cut_distance[note],
        kinds,
        ev.event_time[note],
        bomb_hit_time=ev.event_time[~note],
        wall_hit_time=walls,
    )
    return recorded_inputs, ours


def synthetic(B: int, F: int, K: int, hz: float, device: str, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(F, dtype=torch.float64) / hz
    w = torch.cumsum(torch.randn(B, F, 3, generator=g) * 0.12, 1)
    ang = torch.linalg.vector_norm(w, dim=-1, keepdim=True).clamp_min(1e-9)
    q = torch.cat([w / ang * torch.sin(ang / 2), torch.cos(ang / 2)], -1)
    pos = torch.cumsum(torch.randn(B, F, 3, generator=g) * 0.01, 1)
    hilt, tip = saber_segment(torch.cat([pos, q], -1))
    c = torch.randint(2, F - 60, (B, K), generator=g)
    center = torch.gather(hilt + 0.6 * (tip - hilt), 1, c.unsqueeze(-1).expand(-1, -1, 3))
    fwd = torch.zeros(B, K, 3)
    fwd[..., 2] = 1.0
    return [x.to(device) for x in (hilt, tip, t, c, center, fwd)]


def time_it(fn, reps: int = 3) -> float:
    fn()
    best = float("inf")
    for _ in range(reps):
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=os.environ.get("PSP_REAL_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    )
    ap.add_argument("--no-resample", action="store_true", help="skip the 60 Hz comparison")
    args = ap.parse_args()
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; timings taken on a shared 2-core "
        f"container under load from other jobs"
    )
    paths = sorted(Path(args.data, "replays").glob("*.bsor"))
    if not paths:
        print(f"no replays under {args.data}/replays: agreement section skipped")
    print(
        f"\n{'replay':34s} {'cuts':>5s} {'MAE':>6s} {'r':>7s} {'max':>6s} {'<1pt':>6s} {'ms':>6s} | "
        f"{'60Hz MAE':>8s} {'r':>6s} | {'score(rec in)':>13s} {'recorded':>9s} {'score(ours)':>11s}"
    )
    for p in paths:
        rec = read_bsor(p)
        t0 = time.perf_counter()
        res = recorded_cut_ratings(rec)
        ms = 1e3 * (time.perf_counter() - t0)
        a = swing_agreement(res)
        ours = 70 * res["pre"] + 30 * res["post"]
        recd = 70 * res["rec_pre"] + 30 * res["rec_post"]
        within = float((np.abs(ours - recd) < 1.0).mean())
        if args.no_resample:
            r60 = {"mae": float("nan"), "r": float("nan")}
        else:
            r60 = swing_agreement(recorded_cut_ratings(resample(rec, 60.0)))
        s_rec, s_ours = replay_scores(rec, res)
        print(
            f"{p.stem:34s} {a['n']:5d} {a['mae']:6.3f} {a['r']:7.4f} {a['max_abs']:6.1f} {within:6.3f} {ms:6.0f} | "
            f"{r60['mae']:8.3f} {r60['r']:6.3f} | {s_rec:13d} {rec.recorded_score:9d} {s_ours:11d}"
        )
    print("(r is nan where every recorded swing score is 100: nothing to correlate)")

    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print("\nspeed: note_plane_crossing + swing_ratings on synthetic 90 Hz trajectories (float32)")
    for dev in devices:
        for B, F, K in ((1, 20000, 1000), (32, 5400, 1000)):
            hilt, tip, t, c, center, fwd = synthetic(B, F, K, 90.0, dev)

            def run():
                k, ch, ct, cr = note_plane_crossing(hilt, tip, t, c, center, fwd)
                return swing_ratings(hilt, tip, t, k, ch, ct, normal_frame=c, crossed=cr)

            def rate_only(k=c):
                return swing_ratings(hilt, tip, t, k, center, center + 1.0, normal_frame=c)

            s_all, s_rate = time_it(run), time_it(rate_only)
            n = B * K
            print(
                f"  {dev:4s} B={B:3d} F={F:6d} K={K}: {1e3 * s_all / n * 1000:8.2f} ms per 1000 cuts "
                f"(crossing + rating), {1e3 * s_rate / n * 1000:8.2f} ms rating only, total {s_all:.3f} s"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
