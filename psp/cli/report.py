"""``psp report``: evaluation report (HTML + PDF) for a workspace, or one player's report."""

from __future__ import annotations

import argparse

from generator.errors import WorkspaceError

EPILOG = """examples:
  psp report --workspace WS                          WS/report/report.html and report.pdf
  psp report --workspace WS --format html --out r.html
  psp report --workspace WS --run WS/fit-sweep       use another fit run's predictions
  psp report --workspace WS --player p00001 --band 0.6,0.8
                                                     WS/report/player-p00001.html/.pdf
"""


def _band(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI (two numbers), got {text!r}") from None
    if not lo <= hi:
        raise argparse.ArgumentTypeError(f"expected LO <= HI, got {text!r}")
    return lo, hi


def register(sub) -> None:
    p = sub.add_parser("report", help="write the evaluation report (HTML, PDF)",
                       description="Turn a workspace's fit results and score tables into a self-contained HTML "
                                   "report and a paginated PDF. Works on partial workspaces: missing pieces are "
                                   "named in the report.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workspace", required=True, metavar="WS", help="workspace folder")
    p.add_argument("--run", metavar="DIR", default=None, help="fit results folder (default WS/fit)")
    p.add_argument("--format", default="html,pdf", metavar="LIST", help="comma list of html,pdf (default both)")
    p.add_argument("--out", metavar="PATH", default=None,
                   help="output file (suffix replaced per format) or folder (default WS/report/)")
    p.add_argument("--player", metavar="ID", default=None, help="write the one-player report instead")
    p.add_argument("--band", type=_band, default=None, metavar="LO,HI",
                   help="score band for recommendations and hit rate (fraction of max)")
    p.add_argument("--bootstrap", type=int, default=500, metavar="B", help="bootstrap replicates (default 500)")
    p.add_argument("--seed", type=int, default=0, help="seed for the bootstrap and jitter (default 0)")
    p.set_defaults(func=run)


def run(args) -> int:
    from reports.build import write_player_report, write_report
    if args.bootstrap < 10:
        raise WorkspaceError(f"expected at least 10 bootstrap replicates, got {args.bootstrap}", field="--bootstrap")
    if args.player:
        paths = write_player_report(args.workspace, args.player, run_dir=args.run, formats=args.format,
                                    out=args.out, band=args.band)
    else:
        paths = write_report(args.workspace, run_dir=args.run, formats=args.format, out=args.out,
                             n_boot=args.bootstrap, seed=args.seed, band=args.band)
    for fmt, path in paths.items():
        print(f"wrote {fmt}: {path}")
    return 0
