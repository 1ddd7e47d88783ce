"""``psp ingest``: a workspace of real plays from BSOR/XROR replays and map folders or BeatSaver zips
(``--replays``), or of a real leaderboard: a score table and its maps, optionally per-note outcomes (``--scores``).

Thin: parses, calls :func:`psp.ingest.ingest` or :func:`psp.leaderboard.ingest.ingest_leaderboard`, prints the
table of ingested and skipped inputs or the leaderboard's summary (or JSON).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from generator.errors import ReplayError, SimulationError
from psp.ingest import IngestRequest, ingest
from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard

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

leaderboards (--scores instead of --replays):
  psp ingest --scores board.csv --maps maps/ --out lb-ws
  psp ingest --scores board.csv --maps 1a2b.zip 3c4d.zip --notes notes.csv --out lb-ws --json

The score table has player_id,map_id and one of score (0-1), accuracy (0-1, or 0-100 when the column's
maximum is above 1) or base_score (divided by the map's maximum with the combo ramp), optionally difficulty;
comma, semicolon, tab or | delimited, UTF-8 (BOM or not) or UTF-16. Each map_id is the name of a map folder or
BeatSaver zip under --maps (one named "<key> (<song> - <mapper>)", as BeatSaver and CustomLevels name them,
also answers to its key); without a difficulty column its only Standard difficulty is used (several: an
error), with one the workspace map_id is <map_id>-<Difficulty>. --notes: map_id,player_id,t,good per note
(t in song seconds, good 1/0). Rows that cannot be used (no such map, a map that does not parse, a difficulty
the map lacks, a score out of range, a duplicate play) are skipped and counted; malformed cells are an error
naming the file, line and column. --out must be new: the workspace (kind psp-leaderboard) appears whole or not
at all.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "ingest",
        help="a workspace from your own replays and maps",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--replays",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="folders (searched recursively for .bsor/.xror) or replay files",
    )
    src.add_argument(
        "--scores",
        type=Path,
        metavar="FILE.csv",
        help="a leaderboard's score table (player_id,map_id,score|accuracy|base_score[,difficulty])",
    )
    p.add_argument(
        "--notes",
        type=Path,
        metavar="FILE.csv",
        default=None,
        help="with --scores: per-note outcomes map_id,player_id,t,good",
    )
    p.add_argument(
        "--maps",
        nargs="+",
        type=Path,
        default=[],
        metavar="DIR",
        help="map folders, folders of map folders (e.g. CustomLevels), or BeatSaver .zip files",
    )
    p.add_argument("--out", required=True, type=Path, help="the workspace to create or add to")
    p.add_argument("--workers", type=int, default=1, help="processes scoring replays (default 1)")
    p.add_argument(
        "--device", choices=("cpu", "cuda"), default=None, help="TorchSaber's device (default: cuda when available)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _table(result) -> str:
    head = ("status", "kind", "file", "player", "map_id", "TorchSaber", "recorded", "reason")
    lines = [head]
    for r in result.rows:
        lines.append(
            (
                r.status,
                r.kind,
                r.file,
                r.player_id,
                r.map_id,
                "" if r.score is None else f"{r.score:.4f}",
                "" if r.recorded_score is None else f"{r.recorded_score:,}",
                r.reason,
            )
        )
    w = [max(len(str(x[i])) for x in lines) for i in range(len(head) - 1)]
    out = ["  ".join(f"{str(x[i]):<{w[i]}}" for i in range(len(head) - 1)) + "  " + str(x[-1]) for x in lines]
    out.append(
        f"\n{result.n_ingested} ingested, {result.n_present} already in the workspace, "
        f"{result.n_skipped} skipped → {result.workspace}"
    )
    return "\n".join(s.rstrip() for s in out)


LIST_MAX = 10  # map names printed per list in the summary (a 200-map leaderboard would flood the terminal)


def _summary_text(res) -> str:
    """The leaderboard summary a user must read: counts, the score column's reading, skips by reason."""
    s = res.summary
    pp = s["plays_per_player"]
    lines = [
        f"{s['plays']} plays by {s['players']} players on {s['maps']} maps → {res.workspace}",
        f"plays per player: min {pp['min']}, median {pp['median']:g}, max {pp['max']}",
        f"score column: {s['score_scale']}",
    ]
    if len(s["score_columns_present"]) > 1:
        lines.append(f"  (also present, not used: {', '.join(s['score_columns_present'][1:])})")
    nws = s["maps_without_scores"]
    kept = nws["kept"][:LIST_MAX] + (
        [f"… {len(nws['kept']) - LIST_MAX} more (--json lists all)"] if len(nws["kept"]) > LIST_MAX else []
    )
    lines.append(
        f"maps without scores: {nws['count']}"
        + (f" ({len(nws['kept'])} kept to predict: {', '.join(kept)})" if kept else "")
    )
    lines += [f"  not kept: {m}" for m in nws["not_kept"][:LIST_MAX]]
    for table in ("scores", "notes"):
        for reason, n in s["skipped_rows"][table].items():
            lines.append(f"skipped {n} {table} row{'s' if n != 1 else ''}: {reason}")
    if s["notes"]:
        lines.append(f"per-note outcomes: {s['notes']}")
    lines += [f"not a map input: {m}" for m in s["map_inputs_not_maps"]]
    if len(res.skipped):
        lines.append(f"skipped rows, one by one: {res.workspace / 'leaderboard' / 'skipped.csv'}")
    return "\n".join(lines)


def _run_scores(args) -> int:
    res = ingest_leaderboard(
        LeaderboardRequest(scores=args.scores, maps=list(args.maps), out=args.out, notes=args.notes)
    )
    if args.json:
        json.dump(res.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(_summary_text(res))
    return 0


def run(args) -> int:
    if args.scores is not None:
        return _run_scores(args)
    if args.notes is not None:
        raise ReplayError(
            "--notes goes with --scores (a leaderboard); replays carry their own per-note outcomes", field="--notes"
        )
    if args.workers < 1:
        raise ReplayError("must be ≥ 1", field="--workers")
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise SimulationError("CUDA was requested but is not available", field="--device", hint="use --device cpu")
    req = IngestRequest(
        replays=list(args.replays), maps=list(args.maps), out=args.out, workers=args.workers, device=args.device
    )
    result = ingest(req, progress=not (args.no_progress or args.json))
    if args.json:
        json.dump(result.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(_table(result))
    if not result.any_plays:
        raise ReplayError(
            "no replay was ingested (see the reasons above)",
            file=args.out,
            hint="give the maps of your replays with --maps (folders or BeatSaver zips)",
        )
    return 0
