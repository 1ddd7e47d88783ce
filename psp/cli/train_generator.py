"""``psp train-generator``: train the Robo-Saber player model on a workspace's plays and validate it."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from pathlib import Path

from generator.errors import ModelError
from generator.model.config import PAPER_PRESET_DIFFERENCES
from psp.playermodel import TrainRequest, summary_lines, train_local_ranks, train_player_model
from psp.workspace import Workspace

EPILOG = """examples:
  psp train-generator --workspace WS                     cpu preset, 20 minutes of training (about 22 min in all
                                                         on 2 cores: keyframe cache, training, validation)
  psp train-generator --workspace WS --minutes 3 --seed 1
  psp train-generator --workspace WS --steps 500         a fixed number of steps (deterministic for the seed on CPU)
  psp train-generator --workspace WS --processes 2      2 data-parallel processes (2 CPU cores: 1.18-1.33x samples/s)
  psp train-generator --workspace WS --preset paper --device cuda --minutes 600
  torchrun --nproc-per-node 4 $(which psp) train-generator --workspace WS --preset paper --device cuda --distributed
                                                         data-parallel on 4 GPUs (NCCL; Gloo on CPU): docs/SCALE.md

Trains only on the main rows of the paper split in WS/splits/paper (made with `psp fit`'s defaults when
absent): no held-out pair and no N or R map is ever seen. Rerunning continues a killed run from
WS/generator/checkpoint.pt (same preset and seed); a finished run rerun changes nothing (the checkpoint keeps its
bytes, so K rows made with it stay valid, and its validation is reused); --restart starts over.
outputs (WS/generator/):
  checkpoint.pt     model, EMA weights, optimiser, curve (torch.save of plain dicts; loads with weights_only=True)
  config.json       model and training configs, seed, what it was trained on
  curve.csv         step,samples,seconds,lr,loss,mse,jsd,style,skill,samples_per_s
  validation.json   reconstruction, sampled chunks vs baselines for N_ref 0/1/5 and shuffled exemplars,
                    paired Wilcoxon tests, style-token probe R² per latent trait
  cache.npz         keyframes of every play it reads (derived; deleted safely, rebuilt when stale)
"""
EPILOG += "\n" + textwrap.fill(PAPER_PRESET_DIFFERENCES, width=116) + " (docs/ARCHITECTURE.md)\n"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train-generator",
        help="train the Robo-Saber player model (CCM) and validate it",
        description="Train the reference-conditioned player model on the workspace's plays "
        "and validate it on held-out players x held-out maps.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--workspace", type=Path, required=True, help="workspace with a built world")
    p.add_argument(
        "--preset",
        choices=("micro", "cpu", "paper"),
        default="cpu",
        help="model and training sizes (cpu: 2 CPU cores; paper: the released sizes, for a GPU; micro: tests)",
    )
    length = p.add_mutually_exclusive_group()
    length.add_argument(
        "--minutes",
        type=float,
        default=None,
        help="wall-clock budget for the training steps (default: 20 for cpu, 600 for paper)",
    )
    length.add_argument("--steps", type=int, default=None, help="train exactly this many steps instead")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    p.add_argument("--workers", type=int, default=2, help="processes for the one-off keyframe cache (default 2)")
    p.add_argument("--batch", type=int, default=None, help="items per step (default: the preset's)")
    p.add_argument(
        "--checkpoint-every",
        type=float,
        default=None,
        dest="checkpoint_seconds",
        help="seconds between checkpoints (default: the preset's, 60 for cpu)",
    )
    p.add_argument(
        "--skill-weight",
        type=float,
        default=None,
        metavar="W",
        help="weight of a skill target on the style tokens: a linear head regresses each exemplar's player's mean "
        "within-map score percentile from the exemplar's token (training only; default 0: off)",
    )
    p.add_argument("--restart", action="store_true", help="discard an existing checkpoint and train from scratch")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="one rank of a data-parallel run launched by torchrun (--batch is the global batch)",
    )
    p.add_argument(
        "--processes",
        type=int,
        default=1,
        metavar="N",
        help="train as N data-parallel processes on this machine (--batch is split over them; on 2 CPU cores, 2 "
        "processes train 1.18-1.33x the samples/s of 1; other weights than one process)",
    )
    p.add_argument("--json", action="store_true", help="print the full result as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.workers < 1:
        raise ModelError(f"expected --workers >= 1, got {args.workers}", field="--workers")
    if args.processes < 1:
        raise ModelError(f"expected --processes >= 1, got {args.processes}", field="--processes")
    req = TrainRequest(
        preset=args.preset,
        minutes=args.minutes,
        steps=args.steps,
        seed=args.seed,
        device=args.device,
        workers=args.workers,
        restart=args.restart,
        checkpoint_seconds=args.checkpoint_seconds,
        batch=args.batch,
        distributed=args.distributed,
        skill_weight=args.skill_weight,
    )
    ws = Workspace.at(args.workspace)
    if args.processes != 1:
        res = train_local_ranks(ws, req, args.processes, progress=not args.quiet)
    else:
        res = train_player_model(ws, req, progress=not args.quiet)
    if res["validation"].get("skipped", "").startswith("rank "):
        return 0  # rank 0 prints the run's summary
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print("\n".join(summary_lines(res)))
    print(f"wrote {Path(res['outputs']['checkpoint']).parent}", file=sys.stderr)
    return 0
