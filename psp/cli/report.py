"""``psp report``: evaluation report (HTML + PDF) for a workspace, or one player's report."""

from __future__ import annotations

import argparse

from generator.errors import WorkspaceError
from psp.report_files import style_path
from psp.shortcut import write_skill_ranks
from psp.style import style_recognition
from psp.traces import write_traces
from psp.workspace import Workspace

EPILOG = """examples:
  psp report --workspace WS                          WS/report/report.html and report.pdf
  psp report --workspace WS --format html --out r.html
  psp report --workspace WS --run WS/fit-sweep       use another fit run's predictions
  psp report --workspace WS --player p00001 --band 0.6,0.8
                                                     WS/report/player-p00001.html/.pdf
  psp report --workspace WS --skill-ranks --style --traces
                                                     first remake each pair's skill quantile (the shortcut
                                                     baseline of Q3 by rule), run the oracle player classifier
                                                     (Q3 style) and take an elite and a novice player's traces
                                                     (Q3's qualitative figure); they need the trained player model
                                                     (--traces also writes WS/report/viewer-qualitative.html)
  psp report --workspace WS --viewer                 remake that viewer page from the traces already taken

questions (report.html and questions.json): Q1-Q4, Q3 by selection rule (the paper's best of N_traj first,
psp's skill-matched rows as an extra, and the skill-quantile shortcut baseline), Q3 style recognition, Q5
physics tracking (psp generate --synthetic K --experts 3, then --synthetic P) and Q6 the FM sweep with P
(psp fit --synthetic K,P,KP --sweep --seeds 3); a question whose inputs are missing says "not run: <command>".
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
    p = sub.add_parser(
        "report",
        help="write the evaluation report (HTML, PDF)",
        description="Turn a workspace's fit results and score tables into a self-contained HTML "
        "report and a paginated PDF. Works on partial workspaces: missing pieces are "
        "named in the report.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--workspace", required=True, metavar="WS", help="workspace folder")
    p.add_argument("--run", metavar="DIR", default=None, help="fit results folder (default WS/fit)")
    p.add_argument("--format", default="html,pdf", metavar="LIST", help="comma list of html,pdf (default both)")
    p.add_argument(
        "--out",
        metavar="PATH",
        default=None,
        help="output file (suffix replaced per format) or folder (default WS/report/)",
    )
    p.add_argument("--player", metavar="ID", default=None, help="write the one-player report instead")
    p.add_argument(
        "--band",
        type=_band,
        default=None,
        metavar="LO,HI",
        help="score band for recommendations and hit rate (fraction of max)",
    )
    p.add_argument("--bootstrap", type=int, default=500, metavar="B", help="bootstrap replicates (default 500)")
    p.add_argument("--seed", type=int, default=0, help="seed for the bootstrap and jitter (default 0)")
    p.add_argument(
        "--skill-ranks",
        action="store_true",
        help="first remake each K pair's skill quantile as its jobs had it (WS/synthetic/K.runs/"
        "skill-ranks.csv): the shortcut baseline of Q3 by rule",
    )
    p.add_argument(
        "--style",
        action="store_true",
        help="first train the oracle player classifier on the held-out players' real segments and "
        "score real and generated ones (WS/synthetic/K.runs/style.json): Q3 style recognition",
    )
    p.add_argument(
        "--traces",
        action="store_true",
        help="first take an elite and a novice player's kept K rollouts on one held-out map and their real "
        "plays of it (WS/synthetic/K.runs/traces.npz): Q3's qualitative figure; implies --viewer",
    )
    p.add_argument(
        "--viewer",
        action="store_true",
        help="also write viewer-qualitative.html beside the report: the traces (this run's --traces or "
        "an earlier one's) in the offline 3D viewer, the elite's and the novice's rollouts side by "
        "side and the elite's overlaid with the physics body tracking it; linked from Q3's "
        "qualitative section (the PDF keeps the static figure)",
    )
    p.add_argument(
        "--style-steps",
        type=int,
        default=None,
        metavar="N",
        help="training steps of the classifier (default generator.model.classifier's, 800)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    # inner import: keeps psp --help fast (report_viewer pulls in reports.build: matplotlib and jinja2, about 3 s)
    from psp.cli.report_viewer import write_player_report, write_workspace_report

    if args.bootstrap < 10:
        raise WorkspaceError(f"expected at least 10 bootstrap replicates, got {args.bootstrap}", field="--bootstrap")
    if args.player and args.viewer:
        raise WorkspaceError("--viewer belongs to the workspace report, not a player's", field="--viewer")
    _analyses(args)
    if args.player:
        paths = write_player_report(
            args.workspace, args.player, run_dir=args.run, formats=args.format, out=args.out, band=args.band
        )
    else:
        paths = write_workspace_report(
            args.workspace,
            run_dir=args.run,
            formats=args.format,
            out=args.out,
            n_boot=args.bootstrap,
            seed=args.seed,
            band=args.band,
            viewer=args.viewer or args.traces,
        )
    for fmt, path in paths.items():
        print(f"wrote {fmt}: {path}")
    return 0


def _analyses(args) -> None:
    """The optional inputs that need the trained player model (and torch), computed before the report reads them."""
    ws = Workspace.at(args.workspace)
    if getattr(args, "skill_ranks", False):
        print(f"wrote skill ranks: {write_skill_ranks(ws)}")
    if getattr(args, "style", False):
        got = style_recognition(ws, steps=args.style_steps)
        done = "kept: its inputs are unchanged" if got["reused"] else f"{got['seconds']} s"
        print(f"wrote style recognition ({got['players']} players, {done}): {style_path(ws)}")
    if getattr(args, "traces", False):
        path, data = write_traces(ws)
        print(f"wrote traces ({data['elite']} and {data['novice']} on {data['map_id']}): {path}")
