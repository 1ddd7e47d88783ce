"""``psp ingest``: a workspace of real plays from BSOR/XROR replays and map folders or BeatSaver zips.

Thin: parses, calls :func:`psp.ingest.ingest`, prints the table of ingested and skipped inputs (or JSON).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from generator.errors import ReplayError

EPILOG = """examples:
  psp ingest --replays ~/BeatLeader/Replays --maps "~/Beat Saber/Beat Saber_Data/CustomLevels" --out WS
  psp ingest --replays ../shared/data/replays --maps ../shared/data/maps --out real-ws
  psp ingest --replays new-replays/ --out real-ws        re-run: adds only new files (maps already stored match)
  psp ingest --replays R.bsor --maps 1677a.zip --out WS --json

Each replay is matched to its map by the map's BeatSaver hash (SHA-1 of Info.dat and the difficulty files in
Info order) and to its difficulty and characteristic, then scored by TorchSaber (the human score) beside the
recorded game score. Kept out, with the reason: unreadable files, replays with no map, difficulties the map
lacks, failed plays, practice mode, speed / no-fail / map-changing modifiers, 360/90-degree characteristics.
Writes WS/scores/human.csv, WS/world/maps.csv and players.csv (ids only, no names), WS/replays/ (the play
store) and WS/manifest.json (kind psp-replays). Exit 0 when any replay is a play, 1 when none is.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("ingest", help="a workspace from your own replays and maps",
                              description=__doc__, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--replays", nargs="+", type=Path, required=True, metavar="DIR",
                   help="folders (searched recursively for .bsor/.xror) or replay files")
    p.add_argument("--maps", nargs="+", type=Path, default=[], metavar="DIR",
                   help="map folders, folders of map folders (e.g. CustomLevels), or BeatSaver .zip files")
    p.add_argument("--out", required=True, type=Path, help="the workspace to create or add to")
    p.add_argument("--workers", type=int, default=1, help="processes scoring replays (default 1)")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="TorchSaber's device (default: cuda when available)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _table(result) -> str:
    head = ("status", "kind", "file", "player", "map_id", "TorchSaber", "recorded", "reason")
    lines = [head]
    for r in result.rows:
        lines.append((r.status, r.kind, r.file, r.player_id, r.map_id,
                      "" if r.score is None else f"{r.score:.4f}",
                      "" if r.recorded_score is None else f"{r.recorded_score:,}", r.reason))
    w = [max(len(str(x[i])) for x in lines) for i in range(len(head) - 1)]
    out = ["  ".join(f"{str(x[i]):<{w[i]}}" for i in range(len(head) - 1)) + "  " + str(x[-1]) for x in lines]
    out.append(f"\n{result.n_ingested} ingested, {result.n_present} already in the workspace, "
               f"{result.n_skipped} skipped → {result.workspace}")
    return "\n".join(s.rstrip() for s in out)


def run(args) -> int:
    from psp.ingest import IngestRequest, ingest

    if args.workers < 1:
        raise ReplayError("must be ≥ 1", field="--workers")
    if args.device == "cuda":
        import torch
        if not torch.cuda.is_available():
            from generator.errors import SimulationError
            raise SimulationError("CUDA was requested but is not available", field="--device", hint="use --device cpu")
    req = IngestRequest(replays=list(args.replays), maps=list(args.maps), out=args.out, workers=args.workers,
                        device=args.device)
    result = ingest(req, progress=not (args.no_progress or args.json))
    if args.json:
        json.dump(result.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(_table(result))
    if not result.any_plays:
        raise ReplayError("no replay was ingested (see the reasons above)", file=args.out,
                          hint="give the maps of your replays with --maps (folders or BeatSaver zips)")
    return 0
