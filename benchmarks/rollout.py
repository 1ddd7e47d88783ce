"""First look at whole-map rollouts: speed of one job at a time, and how K scores track human scores.

Rolls out ``--pairs`` random held-out pairs (held-out player × held-out map) of a workspace trained with
``psp train-generator``. Each pair is rolled out twice, with 5 of the player's own exemplars (from maps that
are neither held out nor dropped) and with none. The human score is the stored play's. Prints rollouts/s,
the mean scores and the pooled Pearson r. The full grid, the within-map r and the paper's questions belong to
the rollout issue; this is its first measurement.

    .venv/bin/python benchmarks/rollout.py --workspace WS [--pairs 60] [--n-traj 32] [--threads 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from generator.model.cache import load_cache  # noqa: E402
from generator.model.sampler import ItemSampler, Items  # noqa: E402
from generator.model.train import load_model  # noqa: E402
from generator.rollout.rollout import Exemplars, RolloutConfig, rollout  # noqa: E402
from generator.world import WorldReader  # noqa: E402
from psp.workspace import Workspace  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--pairs", type=int, default=60)
    ap.add_argument("--n-traj", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    ws = Workspace.at(args.workspace)
    model, _ = load_model(ws.generator_paths().checkpoint)
    cache = load_cache(ws.generator_paths().cache)
    sampler = ItemSampler(cache, model.cfg, "val", "ref")
    reader = WorldReader.open(ws.world_paths())
    heights = reader.players.set_index("player_id")["height"]
    rng = np.random.default_rng(args.seed)
    plays = rng.choice(sampler.targets, min(args.pairs, len(sampler.targets)), replace=False)
    cfg = RolloutConfig(n_traj=args.n_traj)
    human, scores, seconds = [], {5: [], 0: []}, 0.0
    for p in plays:
        it = Items(np.array([p]), np.array([0]))
        bm = reader.beatmap(cache.map_ids[cache.map[p]])
        h = float(heights[cache.player_ids[cache.player[p]]])
        for n_ref in (5, 0):
            ex, ex_item, got = sampler.draw_exemplars(rng, it, n_ref=n_ref)
            b = sampler.batch(it, ex, ex_item, got)
            t0 = time.perf_counter()
            r = rollout(model, bm, h, Exemplars(b.ex_history, b.ex_chunk, b.ex_game), cfg, seed=int(p))
            seconds += time.perf_counter() - t0
            scores[n_ref].append(r.score)
        human.append(cache.score[p])
    human = np.array(human)
    print(f"{len(human)} held-out pairs × 2, n_traj {args.n_traj}, {args.threads} threads: "
          f"{2 * len(human) / seconds:.1f} rollouts/s ({seconds / (2 * len(human)):.3f} s each)")
    print(f"mean score: human {human.mean():.3f}", end="")
    for n_ref, s in scores.items():
        s = np.array(s)
        print(f", K (N_ref {n_ref}) {s.mean():.3f}", end="")
    print()
    for n_ref, s in scores.items():
        print(f"pooled Pearson r(K N_ref {n_ref}, human) = {np.corrcoef(np.array(s), human)[0, 1]:.3f}")


if __name__ == "__main__":
    main()
