"""Rollout speed, this tree against a baseline copy of the code, alternating (the machine is shared).

Each turn runs ``rollout_many`` on the same ``--jobs`` pairs of a workspace (its N pairs, then R, then the
split's main pairs, so a small world still gives enough jobs; n_ref 5, ``--n-traj`` candidates) in a fresh
subprocess per code path, and prints wall and CPU seconds, candidates per second, the model / TorchSaber
shares and a digest of the rows (every rollout's poses and score: equal digests, the same rows).

    git worktree add /tmp/old HEAD        # or any revision with the same workspace format
    .venv/bin/python benchmarks/rollout_compare.py --baseline /tmp/old --workspace WS [--jobs 48] [--reps 3]
                                                   [--threads 2] [--n-traj 32]

The workspace needs a trained player model (``psp train-generator``) and its paper split. The worker imports
``generator`` before torch, as the ``psp`` command does, so each code path's package settings apply.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def worker(args) -> None:
    """Time one ``rollout_many`` call over the jobs (run in a subprocess whose sys.path picks the code path)."""
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
    importlib.import_module("generator")  # first, as `psp` imports it: the package's settings precede torch's
    import pandas as pd
    import torch

    from generator.rollout.grid import Variant, plan
    from generator.rollout.rollout import rollout_many
    from psp import generate
    from psp.generate import grid_split, job_maker
    from psp.workspace import Workspace

    torch.set_num_threads(args.threads)
    ws = Workspace.at(args.workspace)
    split = grid_split(ws)
    if hasattr(generate, "load_player_model"):
        model, _, cache, reader = generate.load_player_model(ws, split, device="cpu")
    else:  # the loader of the code the speed issue was measured on (085f041)
        model, _, cache, reader = generate._load_model(ws, split, generate.GenerateRequest(device="cpu"))
    maker = job_maker(cache, model, reader)
    variant = Variant(5, args.n_traj)
    pairs = pd.concat([split.test, split.train, split.main])[["player_id", "map_id"]].drop_duplicates()
    made = [maker.job(r)[0] for r in plan(pairs.iloc[: args.jobs], [variant], seed=0).itertuples()]
    rollout_many(model, made[:1], variant.config())  # warm-up
    t, cpu0, t0 = {}, time.process_time(), time.perf_counter()
    out = rollout_many(model, made, variant.config(), timings=t)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    h = hashlib.sha256()
    for r in out:
        h.update(r.poses.tobytes() + r.keyframes.tobytes() + repr(r.score).encode())
    print(
        json.dumps(
            {
                "seconds": seconds,
                "cpu_seconds": cpu,
                "candidates": t["candidates"],
                "jobs": len(made),
                "model": t["model"],
                "torchsaber": t["torchsaber"],
                "threads": torch.get_num_threads(),
                "digest": h.hexdigest()[:16],
                "code": str(Path(sys.modules["generator"].__file__).parent),
            }
        )
    )


def run_one(code_root: Path, args) -> dict:
    env = dict(os.environ, PYTHONPATH=str(code_root))
    cmd = [
        sys.executable,
        __file__,
        "--worker",
        "--workspace",
        str(Path(args.workspace).resolve()),
        "--jobs",
        str(args.jobs),
        "--n-traj",
        str(args.n_traj),
        "--threads",
        str(args.threads),
    ]
    out = subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"worker failed ({code_root}):\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", help="folder holding the baseline `generator` (and `psp`) packages")
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--jobs", type=int, default=48)
    ap.add_argument("--n-traj", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args)
        return
    if not args.baseline:
        ap.error("--baseline is required")
    paths = {"baseline": Path(args.baseline).resolve(), "this tree": ROOT}
    ratios, cpu_ratios = [], []
    for rep in range(args.reps):
        res = {}
        for label in ("baseline", "this tree") if rep % 2 == 0 else ("this tree", "baseline"):
            r = res[label] = run_one(paths[label], args)
            share = {k: 100 * r[k] / r["seconds"] for k in ("model", "torchsaber")}
            print(
                f"rep {rep}  {label:<9}  {r['candidates'] / r['seconds']:7.0f} chunk-steps×candidates/s  "
                f"{r['jobs'] / r['seconds']:5.2f} rollouts/s  wall {r['seconds']:6.1f} s  "
                f"cpu {r['cpu_seconds']:6.1f} s  model {share['model']:4.1f} %  "
                f"TorchSaber {share['torchsaber']:4.1f} %  threads {r['threads']}  digest {r['digest']}  "
                f"({r['code']})",
                flush=True,
            )
        ratios.append(res["baseline"]["seconds"] / res["this tree"]["seconds"])
        cpu_ratios.append(res["baseline"]["cpu_seconds"] / res["this tree"]["cpu_seconds"])
        print(
            f"rep {rep}  speed-up {ratios[-1]:.3f}x (CPU time {cpu_ratios[-1]:.3f}x)  same rows: "
            f"{res['baseline']['digest'] == res['this tree']['digest']}",
            flush=True,
        )
    print(
        f"speed-up (baseline time / this tree's time) over {len(ratios)} reps: "
        f"median {statistics.median(ratios):.3f}x "
        f"(min {min(ratios):.3f}, max {max(ratios):.3f}); CPU-time ratio median {statistics.median(cpu_ratios):.3f}x "
        f"(min {min(cpu_ratios):.3f}, max {max(cpu_ratios):.3f}); load average {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} CPUs"
    )


if __name__ == "__main__":
    main()
