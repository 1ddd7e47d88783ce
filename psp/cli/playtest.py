"""``psp playtest``: a designer's report (HTML + PDF) of how simulated players across the population's skill do
on one brand-new map. Thin: psp.playtest plays the panel, reports.playtest draws the report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EPILOG = """examples:
  psp playtest --workspace WS --map my-map/                    the hardest Standard difficulty, 32 agents
  psp playtest --workspace WS --map my-map.zip --difficulty Expert --agents 16 --out report.html

The agents are the workspace's population panel (psp.agents: one main player per skill stratum, drawn for
--seed), played by the workspace's player model (5 exemplars, best of 32 candidates per chunk) and scored by
TorchSaber. The report (WS/report/playtest-<map>.html and .pdf unless --out) shows the score distribution per
skill band (quarters of the population by mean score), failures (misses and bad cuts) per second per band over
the note density, failures per grid cell and cut direction, bombs and walls hit, and where the map sits among
the workspace's maps of its difficulty.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("playtest", help="a designer's report: simulated players of every skill on one map",
                              description="Play a panel of simulated players spanning the population's skill on "
                                          "one map and write a report for its designer.", epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workspace", type=Path, required=True, help="workspace with a trained player model")
    p.add_argument("--map", type=Path, required=True, help="map folder or BeatSaver zip")
    p.add_argument("--difficulty", default=None, help="difficulty (default: the hardest Standard one)")
    p.add_argument("--agents", type=int, default=32, help="agents in the panel (default 32)")
    p.add_argument("--seed", type=int, default=0, help="panel and rollout seed (default 0)")
    p.add_argument("--out", type=Path, default=None, help="output file or folder (default WS/report/)")
    p.add_argument("--format", default="html,pdf", help="comma list of html,pdf (default both)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from tqdm.auto import tqdm

    from psp.playtest import playtest
    from psp.workspace import Workspace
    from reports.build import output_paths, parse_formats, write_tree
    from reports.playtest import playtest_report

    formats = parse_formats(args.format)
    ws = Workspace.at(args.workspace)
    bars = []   # made at the first rollout, after the map and the panel were read

    def tick(done, total):
        if not bars:
            bars.append(tqdm(desc="playing", unit="agent", disable=args.quiet, total=total))
        bars[0].update(done - bars[0].n)

    data = playtest(ws, args.map, args.difficulty, args.agents, args.seed, progress=tick)
    for b in bars:
        b.close()
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in data.map_id)
    paths = write_tree(playtest_report(data), output_paths(ws.report_dir, formats, args.out, stem=f"playtest-{safe}"))
    print(f"{data.title}: {len(data.panel)} agents, mean score {data.panel['score'].mean():.3f} "
          f"({data.seconds:.0f} s)")
    for f, path in paths.items():
        print(f"wrote {path}", file=sys.stderr)
    return 0
