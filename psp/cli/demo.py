"""``psp demo``: the main job on the embedded default, from an empty folder to a report and a recommendation.

It chains the other commands exactly as a user would type them, so the demo exercises the real code paths:
``psp world`` → ``psp fit`` (which writes the paper split) → ``psp train-generator`` (the cpu preset, on that
split's main rows) → ``psp generate`` (Robo-Saber K rows for N ∪ R with 0, 1 and 5 exemplars, then a second
seed's rollout of the 5-exemplar rows, which psp fit averages with the first; the paper's best-of-32 rule, the
selection study and elite exemplars on N; the world's oracle) → ``psp fit --synthetic K,oracle`` → ``psp report
--skill-ranks --style --traces`` (Q1–Q4, Q3 by rule, style recognition and the qualitative traces) → ``psp
recommend`` for one held-out player. ``--physics`` adds the paper's Q5 and Q6 and Q4 at the paper's rule.
Each stage is resumable: re-running skips finished work.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from psp.cli import build_parser
from psp.generate import grid_split
from psp.workspace import Workspace

# The demo's training budget in steps of the cpu preset (128 items a step): 1 939 steps, 248 k samples, is what the
# player model of the measured demo saw (benchmarks/RESULTS.md, area demo). Answers depend on the samples seen
# (124 k gave K no personal signal; a run at 219 k, on a machine shared with another job, gave Q1 34 against 74),
# so the demo fixes the steps, not the minutes, to give the same answers on any machine.
DEMO_STEPS = 1939

EPILOG = """examples:
  psp demo                                 tiny world in ./demo-workspace: world, player model, K rows, fit, report
  psp demo --out /tmp/ws --scale small --seed 3
  psp demo --out WS --seeds 2 --format html
  psp demo --train-steps 0                 no player model and no K rows (world, fit and report only)
  psp demo --physics                       also Q5, Q6, Q4 at the paper's rule and the shortcut baseline
  psp demo --train-minutes 13              train by wall clock instead (answers then vary with the machine)
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the main job: world, player model, Robo-Saber rows, fits, report, recommendation",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--out", type=Path, default=Path("demo-workspace"), help="workspace folder (default ./demo-workspace)"
    )
    p.add_argument("--scale", default="tiny", help="world scale (default tiny)")
    p.add_argument("--seed", type=int, default=0, help="world and split seed (default 0)")
    p.add_argument("--seeds", type=int, default=3, help="FM seeds per configuration (default 3)")
    p.add_argument("--format", default="html,pdf", help="report formats (default html,pdf)")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument(
        "--train-steps",
        type=int,
        default=DEMO_STEPS,
        help=f"training steps of the player model (default {DEMO_STEPS}: {DEMO_STEPS * 128 // 1000} k samples, the "
        "same answers on any machine; about 13 minutes on 2 idle cores; 0 skips the player model)",
    )
    budget.add_argument(
        "--train-minutes",
        type=float,
        default=None,
        help="a wall-clock budget instead of --train-steps (its answers then depend on the machine and its load)",
    )
    p.add_argument(
        "--physics",
        action="store_true",
        help="also the paper's Q5 and Q6 (expert rollouts tracked by the MuJoCo body, the FM sweep over K, P, KP), "
        "Q4 at the paper's selection rule (WS/fit-best) and the agent panel for Q3's shortcut baseline",
    )
    p.set_defaults(func=run)


def _k_stages(ws: str, seed: int) -> list[list[str]]:
    """The Robo-Saber K rows the report's Q1–Q4 read: N ∪ R at N_ref 0, 1, 5 under the paper's best-of-32 rule and
    psp's skill-matched one (the FM's rows; Q3 by rule within maps, which needs R: N pairs each map with one
    player; trajectories kept for Q3's style recognition and traces), a second seed's skill-matched N_ref 5 rows
    (psp fit averages the two), the selection study with argmax, the paper's Q1 protocol (held-out elite players
    with fixed exemplars on the most-played maps of each level, N_ref 0, 1, 5) and psp's extra elite exemplars on
    N (Q1, Q2)."""
    k_gen = ["generate", "--workspace", ws, "--synthetic", "K", "--workers", "2"]  # 2 processes: 2.8x one
    quiet = "--no-trajectories"
    study = ["--n-traj", "1,4,16,32", "--argmax"]  # the paper's Q2 candidates and the network's most likely chunk
    return [
        [*k_gen, "--seed", str(seed), "--n-ref", "0,1,5", "--selection", "best,skill"],
        [*k_gen, "--seed", str(seed + 1), quiet],
        [*k_gen, "--seed", str(seed), "--grid", "N", *study, "--elite", "n,paper", "--selection", "best", quiet],
    ]


def _physics_stages(ws: str, seed: int) -> list[list[str]]:
    """``--physics``: Q5's plan (3 expert reference players' K rollouts on every grid map, tracked by the MuJoCo
    body), the agent panel on R's maps for Q3's shortcut baseline (within-map r needs R: N pairs each map with one
    player), and the fit of the best-of-32 rows in WS/fit-best (Q4 by rule). Q6's sweep is the main fit's
    ``--sweep`` over K, P, KP."""
    gen = ["generate", "--workspace", ws, "--seed", str(seed)]
    return [
        [*gen, "--synthetic", "K", "--workers", "2", "--experts", "3"],
        [*gen, "--synthetic", "P", "--from", "K"],
        [*gen, "--synthetic", "K", "--workers", "2", "--grid", "R", "--agents-per-map", "8", "--no-trajectories"],
    ]


def stages(args) -> list[list[str]]:
    ws = str(args.out)
    seed = ["--seed", str(args.seed)]
    fit = ["fit", "--workspace", ws, *seed, "--seeds", str(args.seeds)]
    flag, amount = ("--steps", args.train_steps) if args.train_minutes is None else ("--minutes", args.train_minutes)
    world = ["world", "--scale", args.scale, *seed, "--out", ws]
    report = ["report", "--workspace", ws, "--format", args.format]
    if amount <= 0:
        return [world, fit, report]
    physics = getattr(args, "physics", False)
    extra = _physics_stages(ws, args.seed) if physics else []
    fits = [[*fit, "--synthetic", "K,P,KP,oracle", "--sweep"]] if physics else [[*fit, "--synthetic", "K,oracle"]]
    if physics:
        fits.append([*fit, "--synthetic", "K", "--selection", "best", "--out", str(Path(ws) / "fit-best")])
    return [
        world,
        fit,
        ["train-generator", "--workspace", ws, *seed, flag, str(amount)],
        *_k_stages(ws, args.seed),
        ["generate", "--workspace", ws, *seed, "--synthetic", "oracle"],
        *extra,
        *fits,
        [*report, "--skill-ranks", "--style", "--traces"],
        ["recommend", "--workspace", ws, "--player", "{held-out player}", "--top", "5", "--band", "0.6,0.8"],
    ]


def _resolve(argv: list[str], ws: Path) -> list[str]:
    """Fill a placeholder known only once earlier stages ran: the first N player of the paper split."""
    if "{held-out player}" not in argv:
        return argv
    player = str(grid_split(Workspace.at(ws)).test["player_id"].iloc[0])
    return [player if a == "{held-out player}" else a for a in argv]


def _label(argv: list[str]) -> str:
    """A stage's command line without the workspace folder (the same in every stage)."""
    out, skip = [], False
    for a in argv:
        if not skip and a not in ("--workspace", "--out"):
            out.append(a)
        skip = a in ("--workspace", "--out")
    return "psp " + " ".join(out)


def summary(times: list[tuple[str, float]]) -> str:
    """The stages' wall times and their total, one line each (``times``: (label, seconds))."""
    total = sum(sec for _, sec in times)
    return "\n".join(
        [
            "stage times:",
            *(f"  {sec:7.1f} s  {name}" for name, sec in times),
            f"  {total:7.1f} s  in all ({total / 60:.1f} min)",
        ]
    )


def run(args) -> int:
    parser = build_parser()
    times = []
    for argv in stages(args):
        argv = _resolve(argv, args.out)
        print(f"\n== psp {' '.join(argv)}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        stage = parser.parse_args(argv)
        stage.debug = args.debug
        code = int(stage.func(stage) or 0)
        if code:
            return code
        times.append((_label(argv), time.perf_counter() - t0))
        print(f"== done in {times[-1][1]:.1f} s", file=sys.stderr, flush=True)
    print("\n" + summary(times), file=sys.stderr)
    print(f"\ndemo finished: open {args.out / 'report' / 'report.html'}", file=sys.stderr)
    return 0
