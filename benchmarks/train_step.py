"""Player-model train-step speed, this tree against a baseline copy of the ``generator`` package, alternating.

The machine is shared, so absolute times drift by tens of per cent between minutes; this script runs the two
code paths in turns (fresh subprocesses, same cache, same seed, same steps) and reports the ratio per turn,
of wall time and of the process's CPU time (with one thread the steadier of the two under load; with two,
CPU time also counts threads spinning at barriers).
Each run also prints a digest of the weights after its steps, so it shows whether the two paths learn the
same numbers (equal digests: bit-identical training).

    git archive HEAD generator | tar -x -C /tmp/base     # or any revision's generator/ package
    .venv/bin/python benchmarks/train_step.py --baseline /tmp/base [--workspace WS] [--steps 20] [--reps 3]

The worker imports ``generator`` before torch, as the ``psp`` command does, so each code path's package settings
(e.g. OpenMP's wait policy, read when torch loads) apply to its own run.

``--curve N`` compares learning instead of speed, for changes that alter the arithmetic (same maths, other
rounding): the baseline and this tree train N steps from seed 0, the baseline once more from seed 1, and it
prints 20-step window means of the loss terms; the new code's distance from the old at the same seed should be
within the old code's distance between seeds (the noise of a run).

    .venv/bin/python benchmarks/train_step.py --baseline /tmp/base --workspace WS --curve 200 --threads 1

``--ranks N`` times this tree as a data-parallel run on the CPU instead (``torch.distributed.run``, N processes of
one thread each, the same global batch) against the baseline in one process with ``--threads`` threads: how the
cores are best spent. Its weights differ from the baseline's by design (each rank draws its own players' items).

    .venv/bin/python benchmarks/train_step.py --baseline /tmp/base --workspace WS --ranks 2 --threads 2

Without ``--workspace`` it builds the mini world of ``benchmarks/generator.py`` once (cached in a temporary
folder). ``--threads`` sets torch's intra-op threads of both paths (default: torch's own choice).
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
CURVE_KEYS = ("loss", "mse", "jsd", "style")
CURVE_WINDOW = 20


def worker(cache_path: str, name: str, steps: int, warmup: int, threads: int | None, seed: int = 0) -> None:
    """Time ``steps`` train steps after ``warmup`` (run in a subprocess whose sys.path picks the code path);
    print the timings, the weights' digest and every step's losses as one JSON line."""
    # this folder holds benchmarks/generator.py, which would shadow the package
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
    importlib.import_module("generator")  # first, as `psp` imports it: the package's settings precede torch's
    import torch

    from generator.model.cache import load_cache
    from generator.model.config import preset
    from generator.model.train import Trainer

    dist = None
    if "RANK" in os.environ:  # one rank of a --ranks run
        from generator.model.distributed import init_distributed

        dist = init_distributed("cpu")
    if threads:
        torch.set_num_threads(threads)
    cache = load_cache(cache_path)
    mcfg, tcfg = preset(name)
    tr = Trainer(cache, mcfg, tcfg, seed=seed, **({"dist": dist} if dist else {}))
    tr.total_steps = warmup + steps
    losses = [tr.train_step() for _ in range(warmup)]
    times = []
    cpu0 = time.process_time()
    for _ in range(steps):
        t0 = time.perf_counter()
        losses.append(tr.train_step())
        times.append(time.perf_counter() - t0)
    cpu = time.process_time() - cpu0
    h = hashlib.sha256()
    for k, v in sorted(tr.model.state_dict().items()):
        h.update(k.encode() + v.detach().contiguous().numpy().tobytes())
    for k, v in sorted(tr.ema.state_dict().items()):
        h.update(k.encode() + v.detach().contiguous().numpy().tobytes())
    print(
        json.dumps(
            {
                "seconds": sum(times),
                "cpu_seconds": cpu,
                "median_step": statistics.median(times),
                "steps": steps,
                "batch": tcfg.batch,
                "threads": torch.get_num_threads(),
                "rank": dist.rank if dist else 0,
                "digest": h.hexdigest()[:16],
                "code": str(Path(sys.modules["generator"].__file__).parent),
                "losses": {k: [row[k] for row in losses] for k in CURVE_KEYS},
            }
        )
    )


def _build_cache(path: Path) -> None:
    """The mini world of ``benchmarks/generator.py`` and its training cache, written to ``path``."""
    import importlib.util

    sys.path.insert(0, str(ROOT))
    from generator.model.cache import save_cache

    spec = importlib.util.spec_from_file_location("bench_generator", ROOT / "benchmarks" / "generator.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    save_cache(mod._cache(None), path)


def run_one(code_root: Path, cache: Path, args, seed: int = 0, ranks: int = 1) -> dict:
    """One worker subprocess on the code under ``code_root`` (``ranks`` > 1: a data-parallel run of that many
    one-thread processes); its JSON line, with CPU seconds summed over the ranks."""
    env = dict(os.environ, PYTHONPATH=str(code_root))
    launch = [sys.executable]
    if ranks > 1:
        launch += ["-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(ranks)]
    cmd = launch + [__file__, "--worker", str(cache), "--preset", args.preset, "--steps", str(args.steps)]
    cmd += ["--warmup", str(args.warmup), "--seed", str(seed)]
    threads = 1 if ranks > 1 else args.threads
    cmd += ["--threads", str(threads)] if threads else []
    out = subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), capture_output=True, text=True, check=True)
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    first = next(r for r in rows if r["rank"] == 0)
    return {**first, "cpu_seconds": sum(r["cpu_seconds"] for r in rows), "ranks": len(rows)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", help="folder holding the baseline `generator` package")
    ap.add_argument("--workspace", default=None, help="use WS/generator/cache.npz (the real item mix)")
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--ranks", type=int, default=1, help="time this tree as N one-thread data-parallel processes")
    ap.add_argument("--curve", type=int, default=None, metavar="N", help="compare 20-step loss windows over N steps")
    ap.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.worker, args.preset, args.steps, args.warmup, args.threads, args.seed)
        return
    if not args.baseline:
        ap.error("--baseline is required")
    if args.workspace:
        cache = Path(args.workspace) / "generator" / "cache.npz"
    else:
        cache = Path(tempfile.gettempdir()) / "psp-bench-train-step-cache.npz"
        if not cache.exists():
            _build_cache(cache)
    paths = {"baseline": Path(args.baseline).resolve(), "this tree": ROOT}
    if args.curve:
        compare_curves(paths, cache, args)
    else:
        compare_speed(paths, cache, args)


def _windows(values: list[float]) -> list[float]:
    return [statistics.fmean(values[i : i + CURVE_WINDOW]) for i in range(0, len(values), CURVE_WINDOW)]


def compare_curves(paths: dict, cache: Path, args) -> None:
    """Loss windows of the baseline (seeds 0 and 1) and this tree (seed 0) over ``args.curve`` steps."""
    args.steps, args.warmup = args.curve, 0
    runs = {
        "old s0": run_one(paths["baseline"], cache, args, 0),
        "new s0": run_one(paths["this tree"], cache, args, 0),
        "old s1": run_one(paths["baseline"], cache, args, 1),
    }
    for key in CURVE_KEYS:
        w = {name: _windows(r["losses"][key]) for name, r in runs.items()}
        print(f"{key}: window of {CURVE_WINDOW} steps ending at step | " + " | ".join(w))
        for i in range(len(w["old s0"])):
            print(f"  {min((i + 1) * CURVE_WINDOW, args.curve):5d}  " + "  ".join(f"{w[n][i]:9.5f}" for n in w))
        same = max(abs(a - b) for a, b in zip(w["new s0"], w["old s0"]))
        seeds = max(abs(a - b) for a, b in zip(w["old s1"], w["old s0"]))
        print(f"  max |new s0 - old s0| {same:.5f}; max |old s1 - old s0| (seed noise) {seeds:.5f}", flush=True)


def compare_speed(paths: dict, cache: Path, args) -> None:
    """Alternating timed runs of the two code paths; per-rep and median ratios."""
    ratios, cpu_ratios = [], []
    for rep in range(args.reps):
        res = {}
        for label in ("baseline", "this tree") if rep % 2 == 0 else ("this tree", "baseline"):
            r = res[label] = run_one(paths[label], cache, args, ranks=args.ranks if label == "this tree" else 1)
            print(
                f"rep {rep}  {label:<9}  ranks {r['ranks']}  {r['steps'] / r['seconds']:6.3f} steps/s  "
                f"{r['steps'] * r['batch'] / r['seconds']:7.1f} samples/s  median {1e3 * r['median_step']:7.1f} ms  "
                f"cpu {1e3 * r['cpu_seconds'] / r['steps']:7.1f} ms/step (all ranks)  threads {r['threads']}  "
                f"digest {r['digest']}  ({r['code']})",
                flush=True,
            )
        ratios.append(res["baseline"]["seconds"] / res["this tree"]["seconds"])
        cpu_ratios.append(res["baseline"]["cpu_seconds"] / res["this tree"]["cpu_seconds"])
        print(
            f"rep {rep}  speed-up {ratios[-1]:.3f}x (CPU time {cpu_ratios[-1]:.3f}x)  same weights: "
            f"{res['baseline']['digest'] == res['this tree']['digest']}",
            flush=True,
        )
    spread = f"min {min(ratios):.3f}, max {max(ratios):.3f}"
    print(
        f"speed-up (baseline time / this tree's time) over {len(ratios)} reps: "
        f"median {statistics.median(ratios):.3f}x ({spread}); CPU-time ratio median "
        f"{statistics.median(cpu_ratios):.3f}x (min {min(cpu_ratios):.3f}, max {max(cpu_ratios):.3f}); "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )


if __name__ == "__main__":
    main()
