"""Write procedural songs as real map folders: ``Info.dat`` v2.0.0 + v3.2.0 difficulty files.

The same folder layout the game and BeatSaver use, so the world is read back through the project's
own map parser (``generator.beatmap.load_beatmap``) exactly like a downloaded map. A folder appears
whole or not at all: it is written under a temporary name and renamed into place.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from .config import DIFFICULTIES
from .mapgen import MapSpec

RANKS = {"Easy": 1, "Normal": 3, "Hard": 5, "Expert": 7, "ExpertPlus": 9}


def _num(v: float):
    """JSON number: ints stay ints, floats keep their exact value."""
    f = float(v)
    return int(f) if f.is_integer() else f


def difficulty_json(spec: MapSpec) -> dict:
    """The v3.2.0 difficulty file for one spec."""
    n, b, w = spec.notes, spec.bombs, spec.walls
    return {
        "version": "3.2.0",
        "bpmEvents": [{"b": 0, "m": _num(spec.bpm)}],
        "rotationEvents": [],
        "colorNotes": [
            {
                "b": _num(n["b"][i]),
                "x": int(n["x"][i]),
                "y": int(n["y"][i]),
                "c": int(n["c"][i]),
                "d": int(n["d"][i]),
                "a": int(n["a"][i]),
            }
            for i in range(len(n["b"]))
        ],
        "bombNotes": [{"b": _num(b["b"][i]), "x": int(b["x"][i]), "y": int(b["y"][i])} for i in range(len(b["b"]))],
        "obstacles": [
            {
                "b": _num(w["b"][i]),
                "x": int(w["x"][i]),
                "y": int(w["y"][i]),
                "d": _num(w["d"][i]),
                "w": int(w["w"][i]),
                "h": int(w["h"][i]),
            }
            for i in range(len(w["b"]))
        ],
        "sliders": [],
        "burstSliders": [],
        "waypoints": [],
        "basicBeatmapEvents": [],
        "colorBoostBeatmapEvents": [],
        "lightColorEventBoxGroups": [],
        "lightRotationEventBoxGroups": [],
        "lightTranslationEventBoxGroups": [],
        "basicEventTypesWithKeywords": {},
        "useNormalEventsAsCompatibleEvents": False,
    }


def info_json(specs: list[MapSpec]) -> dict:
    """The v2.0.0 Info.dat listing every difficulty of one song (Standard characteristic)."""
    s = specs[0]
    ordered = sorted(specs, key=lambda x: DIFFICULTIES.index(x.difficulty))
    return {
        "_version": "2.0.0",
        "_songName": f"World song {s.song}",
        "_songSubName": "",
        "_songAuthorName": "psp world",
        "_levelAuthorName": "psp procedural mapper",
        "_beatsPerMinute": _num(s.bpm),
        "_shuffle": 0,
        "_shufflePeriod": 0.5,
        "_previewStartTime": 0,
        "_previewDuration": 10,
        "_songFilename": "song.egg",
        "_coverImageFilename": "cover.png",
        "_environmentName": "DefaultEnvironment",
        "_allDirectionsEnvironmentName": "GlassDesertEnvironment",
        "_songTimeOffset": 0,
        "_customData": {"_psp_world": {"song": s.song, "duration": s.duration}},
        "_difficultyBeatmapSets": [
            {
                "_beatmapCharacteristicName": "Standard",
                "_difficultyBeatmaps": [
                    {
                        "_difficulty": x.difficulty,
                        "_difficultyRank": RANKS[x.difficulty],
                        "_beatmapFilename": f"{x.difficulty}Standard.dat",
                        "_noteJumpMovementSpeed": _num(x.njs),
                        "_noteJumpStartBeatOffset": _num(x.offset),
                    }
                    for x in ordered
                ],
            }
        ],
    }


def write_song(folder: str | Path, specs: list[MapSpec]) -> Path:
    """Write one song folder atomically (skipped when it already exists). Returns the folder."""
    folder = Path(folder)
    if folder.exists():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        (tmp / "Info.dat").write_text(json.dumps(info_json(specs), separators=(",", ":")), encoding="utf-8")
        for x in specs:
            (tmp / f"{x.difficulty}Standard.dat").write_text(
                json.dumps(difficulty_json(x), separators=(",", ":")), encoding="utf-8"
            )
        os.rename(tmp, folder)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return folder
