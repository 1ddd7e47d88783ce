"""The ``psp`` command: one small module per sub-command, one ``main`` that maps errors to exit codes.

Exit codes: 0 ok, 1 user error (bad input; message on stderr), 2 usage error, 3 internal crash.
``--debug`` (or PSP_DEBUG=1) shows tracebacks.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

from generator.errors import STORAGE_ERRNOS, PspError, output_error
from psp import __version__
from psp.locks import WRITERS, command_line, workspace_lock, workspace_to_lock

# Sub-command modules, each exposing ``register(subparsers)`` which adds its parser and sets ``func``.
COMMANDS = (
    "simulate",
    "world",
    "ingest",
    "train_generator",
    "generate",
    "fit",
    "recommend",
    "playtest",
    "report",
    "view",
    "demo",
)

EPILOG = """examples:
  psp demo --out demo-workspace          the main job: world, player model, K rows, fit, report
  psp simulate --map MAPDIR --replay R.bsor --json
  psp world --scale tiny --seed 0 --out WS
  psp ingest --replays REPLAYS/ --maps CustomLevels/ --out WS   a workspace from your own replays
  psp train-generator --workspace WS          the Robo-Saber player model (about 22 min on 2 cores)
  psp generate --workspace WS --synthetic K  Robo-Saber scores for the grid (N ∪ R)
  psp fit --workspace WS --synthetic K
  psp recommend --workspace WS --player p00001 --band 0.6,0.8
  psp report --workspace WS --format html,pdf
  psp playtest --workspace WS --map MAPDIR --difficulty Expert   a designer's report for a brand-new map
  psp view --map MAPDIR --replay R.bsor --out R.html     watch a replay in 3D with TorchSaber's verdicts
  psp ingest --scores scores.csv --maps maps/ --out LB     a workspace from your leaderboard (no motion needed)
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="psp",
        description="Predict Beat Saber player scores on unplayed maps.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--debug", action="store_true", default=os.environ.get("PSP_DEBUG") == "1", help="show tracebacks on errors"
    )
    parser.add_argument(
        "--wait",
        type=float,
        default=os.environ.get("PSP_WAIT", "0"),
        metavar="SECONDS",
        help="when another psp command holds the workspace's lock, wait this long for it "
        "(default 0: refuse at once, naming the running command; env PSP_WAIT)",
    )
    parser.add_argument("--version", action="version", version=f"psp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"psp.cli.{name}")
        except ModuleNotFoundError as exc:  # a command whose module has not landed yet
            if exc.name == f"psp.cli.{name}":
                continue
            raise
        module.register(sub)
    return parser


def format_error(exc: PspError) -> str:
    text = f"error: {exc.message()}"
    if exc.hint:
        text += f"\nhint: {exc.hint}"
    return text


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        root = workspace_to_lock(args)
        if root is None:
            return int(args.func(args) or 0)
        with workspace_lock(root, command_line(argv), wait=args.wait, create=WRITERS[args.command][1]):
            return int(args.func(args) or 0)
    except PspError as exc:
        if args.debug:
            traceback.print_exc()
        print(format_error(exc), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        if exc.errno not in STORAGE_ERRNOS:
            return _internal(exc, args.debug)
        if args.debug:
            traceback.print_exc()
        print(format_error(output_error(exc)), file=sys.stderr)  # a storage failure outside the atomic helpers
        return 1
    except Exception as exc:  # a bug in psp, not the user's input
        return _internal(exc, args.debug)


def _internal(exc: Exception, debug: bool) -> int:
    """Report a bug in psp (called inside the ``except`` block, so the traceback is the one being handled)."""
    if debug:
        traceback.print_exc()
    else:
        print(f"internal error: {type(exc).__name__}: {exc}\n(run with --debug for the traceback)", file=sys.stderr)
    return 3


if __name__ == "__main__":
    sys.exit(main())
