"""Replay inputs for ingest: find BSOR/XROR files and decide which plays count the way the game counts them.

A play is kept out (with a reason) when the game would not have scored it as a normal full play: a failed play
(BSOR ``failTime`` > 0), practice mode (a start time > 0, or a song speed other than normal; BSOR writes 0 for
normal speed), a modifier that changes speed, failing or the map (FS, SF, SS, NF, NB, NO, NA, SC, PM, SA, OD, …),
or a characteristic psp does not model (360Degree, 90Degree). XROR files carry no fail time, start time or
speed; only their modifiers and characteristic are checked.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from generator.beatmap.info import ROTATING_CHARACTERISTICS
from generator.replay.types import Recording

REPLAY_SUFFIXES = (".bsor", ".xror")
# Modifiers that leave what is played and how it is scored as in a normal play (energy and visual only).
HARMLESS_MODIFIERS = frozenset({"BE", "IF", "DA", "GN"})
MODIFIER_NAMES = {
    "FS": "faster song",
    "SF": "super fast song",
    "SS": "slower song",
    "NF": "no fail",
    "NB": "no bombs",
    "NO": "no walls",
    "NA": "no arrows",
    "SC": "small notes",
    "PM": "pro mode",
    "SA": "strict angles",
    "OD": "old dots",
}
MAX_SCAN_DEPTH = 8


def find_replays(roots: list[Path]) -> tuple[list[Path], list[tuple[Path, str]]]:
    """(replay files, roots that are missing or not replays with a reason), recursively, sorted per root."""
    found: list[Path] = []
    bad: list[tuple[Path, str]] = []
    for root in roots:
        root = Path(root)
        if root.is_file():
            found.append(root)  # named explicitly: let the reader decide by its magic bytes
            continue
        if not root.is_dir():
            bad.append((root, "not found"))
            continue
        base = len(root.parts)
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames.sort()
            if len(Path(dirpath).parts) - base >= MAX_SCAN_DEPTH:
                dirnames[:] = []
            found.extend(Path(dirpath) / f for f in sorted(filenames) if f.lower().endswith(REPLAY_SUFFIXES))
    return list(dict.fromkeys(found)), bad


def file_hash(path: Path) -> str:
    """SHA-256 of the file's bytes (the key that makes re-runs add only new files), 16 hex digits."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def play_problem(rec: Recording) -> str | None:
    """Why the game would not count this play as a normal full play, or None when it would."""
    meta = rec.metadata or {}
    info = meta.get("info") or {}
    fail = info.get("failTime")
    if fail is not None and fail > 0:
        return f"failed play (failTime {float(fail):.2f} s)"
    start = info.get("startTime")
    if start is not None and start > 0:
        return f"practice mode (start time {float(start):.2f} s)"
    speed = info.get("speed")
    if speed is not None and not (speed == 0 or abs(float(speed) - 1.0) < 1e-6):
        return f"practice mode (speed {float(speed):g})"
    mods = [str(m).strip() for m in meta.get("modifiers") or [] if str(m).strip()]
    bad = [m for m in mods if m.upper() not in HARMLESS_MODIFIERS]
    if bad:
        named = ", ".join(f"{m} ({MODIFIER_NAMES[m.upper()]})" if m.upper() in MODIFIER_NAMES else m for m in bad)
        return f"modifier {named}"
    mode = str(meta.get("mode") or "Standard")
    if mode in ROTATING_CHARACTERISTICS:
        return f"unsupported characteristic {mode} (the lanes rotate; psp does not model it)"
    if not str(meta.get("difficulty") or ""):
        return "the replay names no difficulty"
    if not str(meta.get("song_hash") or ""):
        return "the replay names no song hash"
    return None
