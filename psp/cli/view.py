"""``psp view``: an offline 3D replay viewer (one HTML file) of real BSOR / XROR replays on their map.

Thin: loads the map (generator.beatmap) and the replays (generator.replay), and reports.viewer builds the page
(TorchSaber's verdicts, object positions from its placement, the trajectories quantised at 30 Hz).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from generator.beatmap import load_beatmap
from generator.beatmap.info import read_info
from generator.errors import ReplayError
from generator.ingest.maps import beatsaver_hash
from generator.replay import load_recording
from reports.viewer import ViewerPlay, write_viewer

EPILOG = """examples:
  psp view --map maps/king-for-a-day --replay king-for-a-day-expertplus.bsor
  psp view --map maps/bang --replay bang-normal.bsor --difficulty Normal --out bang.html
  psp view --map MAPDIR --replay mine.bsor --replay friend.bsor --label me --label friend --out duel.html

Open the page in any browser, offline: drag to orbit, wheel to zoom, space to play. Append #autoplay to the
URL to start playing on open, #t=SECONDS to open at a time (e.g. bang.html#t=42&autoplay). A second --replay
of the same difficulty is drawn overlaid on the first (or side by side: the page's layout menu). The
difficulty and characteristic default to the first replay's header. Notes show TorchSaber's verdicts (good,
bad cut, miss; pre / post / accuracy points on hover) and, where the replay recorded them, the game's.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "view",
        help="an offline 3D replay viewer (one HTML file)",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--map", required=True, type=Path, help="map folder (Info.dat + difficulty files)")
    p.add_argument(
        "--replay",
        required=True,
        type=Path,
        action="append",
        help="BSOR or XROR replay of that map; give it twice to overlay a second play",
    )
    p.add_argument("--label", action="append", default=None, help="a name per replay (default: player id or file)")
    p.add_argument("--difficulty", default=None, help="difficulty name (default: the first replay's)")
    p.add_argument("--characteristic", default=None, help="characteristic (default: the replay's, else Standard)")
    p.add_argument("--out", type=Path, default=None, help="output HTML file (default: <first replay's name>.html)")
    p.set_defaults(func=run)


def _labels(args, recordings) -> list[str]:
    if args.label and len(args.label) != len(recordings):
        raise ReplayError(f"got {len(args.label)} --label for {len(recordings)} --replay", field="--label")
    if args.label:
        return list(args.label)
    return [str((r.metadata or {}).get("player_id") or path.stem) for r, path in zip(recordings, args.replay)]


def _check_same_difficulty(recordings, paths, difficulty: str) -> None:
    for rec, path in zip(recordings[1:], paths[1:]):
        theirs = (rec.metadata or {}).get("difficulty")
        if theirs and str(theirs).lower() != difficulty.lower():
            raise ReplayError(
                f"replay is of difficulty {theirs}, the first of {difficulty}: a viewer shows one map",
                file=path,
                field="difficulty",
                hint="give replays of one difficulty",
            )


def _warn_other_map(recordings, paths, map_dir: Path) -> None:
    """Say so when a replay's song hash is not the map folder's BeatSaver hash (edited copies differ too)."""
    digest = beatsaver_hash(read_info(map_dir))
    for rec, path in zip(recordings, paths):
        theirs = str((rec.metadata or {}).get("song_hash") or "").upper()
        if theirs and theirs != digest:
            print(
                f"warning: {path}: recorded on a map with hash {theirs}, {map_dir} has {digest} "
                "(another map, or an edited copy): notes may not line up",
                file=sys.stderr,
            )


def run(args) -> int:
    if len(args.replay) > 4:
        raise ReplayError(f"at most 4 replays in one viewer, got {len(args.replay)}", field="--replay")
    recordings = [load_recording(p) for p in args.replay]
    meta = recordings[0].metadata or {}
    difficulty = args.difficulty or meta.get("difficulty") or None
    characteristic = args.characteristic or meta.get("mode") or "Standard"
    beatmap = load_beatmap(args.map, difficulty, characteristic)
    _warn_other_map(recordings, args.replay, args.map)
    if not args.difficulty:
        _check_same_difficulty(recordings, args.replay, beatmap.difficulty)
    plays = [ViewerPlay(label, rec) for label, rec in zip(_labels(args, recordings), recordings)]
    out = args.out or Path(f"{args.replay[0].stem}.html")
    path = write_viewer(out, beatmap, plays)
    print(
        f"{path}  ({path.stat().st_size / 1e6:.2f} MB, {len(plays)} play{'s' if len(plays) > 1 else ''}; "
        f"open {path.resolve().as_uri()}#autoplay)"
    )
    for p in plays:
        print(f"  {p.label}: {p.recording.source}", file=sys.stderr)
    return 0
