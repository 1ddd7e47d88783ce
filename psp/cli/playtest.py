"""``psp playtest``: a designer's report (HTML + PDF) of how simulated players across the population's skill do
on one brand-new map. Thin: psp.playtest plays the panel, reports.playtest draws the report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from generator.errors import TableError
from generator.rollout.selection import selection_words
from psp.playtest import MOTIONS, playtest, playtest_summary
from psp.workspace import Workspace
from reports.viewer.playtest import write_playtest_viewer

EPILOG = """examples:
  psp playtest --workspace WS --map my-map/                    the hardest Standard difficulty, 32 agents
  psp playtest --workspace WS --map my-map.zip --difficulty Expert --agents 16 --out report.html
  psp playtest --workspace LB --map my-map/ --observed notes.csv --json
                 a leaderboard workspace (its donor's model: psp generate --generator), scored against real
                 per-note outcomes (map_id,player_id,t,good): observed_auroc in the JSON
  psp playtest --workspace WS --map my-map/ --generator WORLD   another workspace's model and panel
  psp playtest --workspace WS --map my-map/ --selection best     every agent keeps its best candidate (the paper)
  psp playtest --workspace LB --map my-map/ --motion world --top-agents 2 --agents 8
                 the donor world's own motion model plays the panel, whose 2 strongest agents are the
                 population's top 2: what a leaderboard's top players score, not the learned model's play

The agents are the workspace's population panel (psp.agents: one main player per skill stratum, drawn for --seed),
played by the workspace's player model (5 exemplars, 32 candidates per chunk, each chunk keeping the candidate
K.csv's prediction rows keep: skill-matched where it has such rows, else the best; skill-matched without K rows;
--selection chooses; the output names it) and scored by TorchSaber. The report (WS/report/playtest-<map>.html and
.pdf unless --out) shows the score distribution per skill band (quarters of the population by mean score), failures
(misses and bad cuts) per second per band over the note density, failures per grid cell and cut direction, bombs
and walls hit, and where the map sits among the workspace's maps of its difficulty.

--motion world: the agents are moved by the donor world's own motion model (the hand-built model the world's human
plays come from) with their true traits and fresh random draws, not by the learned player model. It needs a world
(the workspace itself or its --generator). On dense real maps it plays as strong players do where the learned
model falls far short; it is the world's model of a player, not a learned one.
--top-agents T: the panel's last T agents are the population's T strongest players (by mean score), so the
strongest band shows the top of the population rather than a draw from its top 1/A.

--observed FILE.csv: per-note outcomes (map_id,player_id,t,good; t the note's song time in seconds, good 1 for a
good cut, 0 for a miss or bad cut; the rows of this map: map_id = the folder's name, or the file's only map) are
matched to the map's notes (within 0.03 s), and each note's failure share in the panel is scored against them:
observed_auroc, the per-note AUROC (0.5 = chance, 1 = the panel's failures rank every observed failure first),
and per skill band.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "playtest",
        help="a designer's report: simulated players of every skill on one map",
        description="Play a panel of simulated players spanning the population's skill on "
        "one map and write a report for its designer.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--workspace", type=Path, required=True, help="workspace with a trained player model")
    p.add_argument("--map", type=Path, required=True, help="map folder or BeatSaver zip")
    p.add_argument("--difficulty", default=None, help="difficulty (default: the hardest Standard one)")
    p.add_argument("--agents", type=int, default=32, help="agents in the panel (default 32)")
    p.add_argument("--seed", type=int, default=0, help="panel and rollout seed (default 0)")
    p.add_argument(
        "--n-traj",
        type=int,
        default=None,
        metavar="N",
        help="candidates per chunk (default 32; the model's decode, most of the time, scales with it)",
    )
    p.add_argument(
        "--selection",
        choices=("skill", "best"),
        default=None,
        help="which candidate each chunk keeps: skill = at the agent's skill quantile (the bands keep their "
        "spread), best = the highest TorchSaber reward (the paper's rule; every agent near the ceiling); "
        "default: the selection of the workspace's K rows, skill without them",
    )
    p.add_argument(
        "--motion",
        choices=MOTIONS,
        default="model",
        help="who moves the agents: model = the learned player model (default), world = the world's own motion "
        "model (a world workspace or --generator)",
    )
    p.add_argument(
        "--top-agents",
        type=int,
        default=0,
        metavar="T",
        help="the panel's last T agents are the population's T strongest players (default 0: one per stratum)",
    )
    p.add_argument("--out", type=Path, default=None, help="output file or folder (default WS/report/)")
    p.add_argument("--format", default="html,pdf", help="comma list of html,pdf (default both)")
    p.add_argument(
        "--observed",
        type=Path,
        default=None,
        metavar="FILE.csv",
        help="per-note outcomes map_id,player_id,t,good to score the panel's failures against (observed_auroc)",
    )
    p.add_argument(
        "--generator",
        type=Path,
        default=None,
        metavar="DONOR_WS",
        help="play another workspace's player model and agent panel (default: the donor psp generate "
        "--generator recorded, else WS's own model)",
    )
    p.add_argument("--json", action="store_true", help="print the panel's numbers (and observed_auroc) as JSON")
    p.add_argument(
        "--viewer",
        action="store_true",
        help="also write <report>-viewer.html: the weakest, middle and strongest agents' plays in the "
        "offline 3D viewer (psp view), linked from the failures figure",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from tqdm.auto import tqdm

    # inner imports: keep psp --help fast (reports.build and reports.playtest pull in matplotlib, about 1-3 s)
    from reports.build import output_paths, parse_formats, write_tree
    from reports.playtest import playtest_report

    formats = parse_formats(args.format)
    ws = Workspace.at(args.workspace)
    bars = []  # made at the first rollout, after the map and the panel were read

    def tick(done, total):
        if not bars:
            bars.append(tqdm(desc="playing", unit="agent", disable=args.quiet or args.json, total=total))
        bars[0].update(done - bars[0].n)

    if args.n_traj is not None and args.n_traj < 1:
        raise TableError(f"expected --n-traj >= 1, got {args.n_traj}", field="--n-traj")
    data = playtest(
        ws,
        args.map,
        args.difficulty,
        args.agents,
        args.seed,
        progress=tick,
        generator=args.generator,
        observed=args.observed,
        n_traj=args.n_traj,
        selection=args.selection,
        motion=args.motion,
        top=args.top_agents,
    )
    for b in bars:
        b.close()
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in data.map_id)
    where = output_paths(ws.report_dir, formats, args.out, stem=f"playtest-{safe}")
    if args.viewer:  # written first: the report links to it (reports.viewer.playtest)
        viewer = write_playtest_viewer(data, where)
        data.viewer = viewer.name
        print(f"wrote {viewer}", file=sys.stderr)
    paths = write_tree(playtest_report(data), where)
    if args.json:
        print(json.dumps({**playtest_summary(data), "outputs": {f: str(p) for f, p in paths.items()}}, indent=2))
    else:
        how = (
            "the world's own motion model"
            if data.motion == "world"
            else f"{selection_words(data.selection, data.n_traj)} candidates a chunk"
        )
        print(
            f"{data.title}: {len(data.panel)} agents ({how}), mean score {data.panel['score'].mean():.3f} "
            f"({data.seconds:.0f} s)"
        )
        if data.observed:
            a = data.observed["observed_auroc"]
            print(
                f"observed: {data.observed['matched']} of {data.observed['rows']} rows matched to notes, "
                f"{data.observed['failures']} failures; per-note AUROC "
                f"{'n/a (one class only)' if a is None else f'{a:.3f}'}"
            )
    for f, path in paths.items():
        print(f"wrote {path}", file=sys.stderr)
    return 0
