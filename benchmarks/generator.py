"""Player-model speed: training samples/s and sampled candidates/s (game encoder + decoder), CPU and CUDA.

Reads the training cache of a workspace trained with ``psp train-generator`` (``--workspace WS``; the real
item mix of that world: notes, bombs, walls, 0-5 exemplars) or builds a mini world in a temporary folder.
Prints, for each preset asked and each thread count (1, 2) and CUDA when present:
  * train step: samples/s at the preset's batch (forward, backward, clipping, AdamW, EMA), median of steps;
  * data: samples/s of the item sampler alone (gathers from the cache), the CPU-side share of a step;
  * sampling: candidates/s of ``PlayerModel.sample`` for 16 items × 32 candidates (style + game encoder once
    per item, one decode over all candidates), N_ref = 5.

    .venv/bin/python benchmarks/generator.py [--workspace WS] [--preset cpu] [--steps 15]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from generator.model.cache import load_cache  # noqa: E402
from generator.model.config import preset  # noqa: E402
from generator.model.sampler import ItemSampler  # noqa: E402
from generator.model.train import Trainer  # noqa: E402


def _cache(workspace: str | None):
    if workspace:
        return load_cache(Path(workspace) / "generator" / "cache.npz")
    from generator.world import build_world
    from generator.world import preset as world_preset
    from psp.playermodel import load_or_build_cache, open_source, workspace_split
    from psp.splits import split_fingerprint
    from psp.workspace import Workspace

    ws = Workspace.at(Path(tempfile.mkdtemp()) / "ws")
    cfg = world_preset("micro", n_songs=40, n_players=80, plays_per_player_median=10.0, max_plays_per_player=20)
    build_world(cfg, 0, ws.world_paths(), workers=2, progress=False)
    source, _ = open_source(ws)
    split, _ = workspace_split(ws)
    cache, _ = load_or_build_cache(
        ws, source, split, {**source.identity(), "split": split_fingerprint(split)}, 4, 2, False
    )
    return cache


def bench(cache, name: str, device: str, steps: int) -> None:
    mcfg, tcfg = preset(name)
    tr = Trainer(cache, mcfg, tcfg, seed=0, device=device)
    tr.total_steps = 10_000
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    times = []
    for _ in range(steps + 3):
        t0 = time.perf_counter()
        tr.train_step()
        sync()
        times.append(time.perf_counter() - t0)
    step = statistics.median(times[3:])
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(5):
        tr.sampler.sample(rng, tcfg.batch)
    data = (time.perf_counter() - t0) / 5
    s = ItemSampler(cache, mcfg, "train", "train")
    items = s.draw_items(rng, 16)
    ex, ex_item, got = s.draw_exemplars(rng, items, n_ref=5)
    batch = s.batch(items, ex, ex_item, got).to(device)
    g = torch.Generator(device=device)
    g.manual_seed(0)
    tr.ema.sample(batch, 32, generator=g)
    sync()
    st = []
    for _ in range(5):
        t0 = time.perf_counter()
        tr.ema.sample(batch, 32, generator=g)
        sync()
        st.append(time.perf_counter() - t0)
    samp = statistics.median(st)
    label = f"{device}" + (f" {torch.get_num_threads()} thr" if device == "cpu" else "")
    print(
        f"{name:<6} {label:<10} train {tcfg.batch / step:8.0f} samples/s ({1e3 * step:7.1f} ms/step of {tcfg.batch})"
        f"   data {tcfg.batch / data:8.0f} samples/s   sampling {16 * 32 / samp:8.0f} candidates/s "
        f"({1e3 * samp:6.1f} ms for 16 × 32)",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", default=None)
    ap.add_argument("--preset", default="cpu", help="comma-separated presets (cpu, paper, micro)")
    ap.add_argument("--steps", type=int, default=15)
    args = ap.parse_args()
    cache = _cache(args.workspace)
    print(f"cache: {cache.n_plays} plays, {len(cache.keyframes)} keyframes; torch {torch.__version__}")
    for name in args.preset.split(","):
        for threads in (1, 2):
            torch.set_num_threads(threads)
            bench(cache, name, "cpu", args.steps)
        if torch.cuda.is_available():
            bench(cache, name, "cuda", args.steps)


if __name__ == "__main__":
    main()
