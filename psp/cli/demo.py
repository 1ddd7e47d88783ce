"""``psp demo``: the main job on the embedded default — build a synthetic world, fit, train the player model, report.

It chains the other commands exactly as a user would type them, so the demo exercises the real code paths:
``psp world`` → ``psp fit`` (which writes the paper split) → ``psp train-generator`` (on that split's main
rows) → ``psp report``. Each stage is resumable: re-running skips finished work. Synthetic Robo-Saber tables
(WS/synthetic/K.csv, P.csv) are used when present.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

EPILOG = """examples:
  psp demo                                 tiny world in ./demo-workspace, then fit and report
  psp demo --out /tmp/ws --scale small --seed 3
  psp demo --out WS --seeds 2 --format html
  psp demo --train-minutes 0               skip the player model (about 3 minutes instead of about 14)
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="build a tiny synthetic world, fit FMs and baselines, write a report",
                              description=__doc__, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("demo-workspace"), help="workspace folder (default ./demo-workspace)")
    p.add_argument("--scale", default="tiny", help="world scale (default tiny)")
    p.add_argument("--seed", type=int, default=0, help="world and split seed (default 0)")
    p.add_argument("--seeds", type=int, default=3, help="FM seeds per configuration (default 3)")
    p.add_argument("--format", default="html,pdf", help="report formats (default html,pdf)")
    p.add_argument("--train-minutes", type=float, default=10.0,
                   help="training budget of the player model (default 10; 0 skips `psp train-generator`)")
    p.set_defaults(func=run)


def stages(args) -> list[list[str]]:
    ws = str(args.out)
    return [
        ["world", "--scale", args.scale, "--seed", str(args.seed), "--out", ws],
        ["fit", "--workspace", ws, "--seed", str(args.seed), "--seeds", str(args.seeds)],
        *([["train-generator", "--workspace", ws, "--seed", str(args.seed), "--minutes", str(args.train_minutes)]]
          if args.train_minutes > 0 else []),
        ["report", "--workspace", ws, "--format", args.format],
    ]


def run(args) -> int:
    from psp.cli import build_parser

    parser = build_parser()
    for argv in stages(args):
        print(f"\n== psp {' '.join(argv)}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        stage = parser.parse_args(argv)
        stage.debug = args.debug
        code = int(stage.func(stage) or 0)
        if code:
            return code
        print(f"== done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    print(f"\ndemo finished: open {args.out / 'report' / 'report.html'}", file=sys.stderr)
    return 0
