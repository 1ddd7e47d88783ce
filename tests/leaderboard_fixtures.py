"""Hand-written map folders for the leaderboard tests: v2 Info.dat + difficulty files, small and exact.

A map written here has known note counts, so its maximum game score is known by hand: n normal notes score at
most 115 · (1 + 2·4 + 4·8 + 8·(n − 13)) for n ≥ 14 (the combo ramp 1, 2, 4, 8 after 1, 4, 8 notes).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

RANKS = {"Easy": 1, "Normal": 3, "Hard": 5, "Expert": 7, "ExpertPlus": 9}


def write_map(
    folder: Path, notes: dict[str, int], bpm: float = 120.0, njs: float = 10.0, bombs: int = 0, walls: int = 0
) -> Path:
    """A v2 map folder with one Standard difficulty per ``notes`` entry (difficulty → note count): notes every
    half beat alternating hands, down then up, from beat 4; ``bombs`` and ``walls`` after them."""
    folder.mkdir(parents=True, exist_ok=True)
    beatmaps = []
    for diff, n in notes.items():
        fname = f"{diff}Standard.dat"
        ns = [
            {
                "_time": 4 + 0.5 * i,
                "_lineIndex": 1 + (i % 2),
                "_lineLayer": 0,
                "_type": i % 2,
                "_cutDirection": 1 if (i // 2) % 2 == 0 else 0,
            }
            for i in range(n)
        ]
        end = 4 + 0.5 * n
        ns += [
            {"_time": end + 1 + i, "_lineIndex": 0, "_lineLayer": 0, "_type": 3, "_cutDirection": 0}
            for i in range(bombs)
        ]
        obs = [
            {"_time": end + 1 + bombs + i, "_lineIndex": 3, "_type": 0, "_duration": 0.5, "_width": 1}
            for i in range(walls)
        ]
        (folder / fname).write_text(json.dumps({"_version": "2.0.0", "_notes": ns, "_obstacles": obs, "_events": []}))
        beatmaps.append(
            {
                "_difficulty": diff,
                "_difficultyRank": RANKS[diff],
                "_beatmapFilename": fname,
                "_noteJumpMovementSpeed": njs,
                "_noteJumpStartBeatOffset": 0,
            }
        )
    info = {
        "_version": "2.0.0",
        "_songName": folder.name,
        "_songSubName": "",
        "_songAuthorName": "test",
        "_levelAuthorName": "test",
        "_beatsPerMinute": bpm,
        "_songTimeOffset": 0,
        "_songFilename": "song.egg",
        "_coverImageFilename": "cover.jpg",
        "_environmentName": "DefaultEnvironment",
        "_difficultyBeatmapSets": [{"_beatmapCharacteristicName": "Standard", "_difficultyBeatmaps": beatmaps}],
    }
    (folder / "Info.dat").write_text(json.dumps(info))
    return folder


def zip_map(folder: Path, zpath: Path) -> Path:
    """The map folder as a BeatSaver-style zip (files at the zip's root)."""
    with zipfile.ZipFile(zpath, "w") as zf:
        for p in sorted(folder.iterdir()):
            zf.write(p, p.name)
    return zpath


def max_score_normal(n: int) -> int:
    """The game's maximum for n ≥ 14 normal notes, by hand (see the module docstring)."""
    assert n >= 14
    return 115 * (1 + 2 * 4 + 4 * 8 + 8 * (n - 13))
