"""generator.beatmap — read Beat Saber map folders (v2, v3, v4) into typed, time-sorted Beatmaps.

Public API:
    read_info(map_dir) -> MapInfo
    load_beatmap(map_dir, difficulty=None, characteristic="Standard", *, left_handed=False) -> Beatmap
    half_jump_beats(bpm, njs, offset), jump_distance(bpm, njs, offset), jump_duration(bpm, njs, offset)
    mirror(beatmap) -> Beatmap   (left-handed mode)
"""

from .info import DIFFICULTIES, DifficultyInfo, MapInfo, read_info
from .jump import DEFAULT_NJS, effective_njs, half_jump_beats, jump_distance, jump_duration
from .load import load_beatmap
from .mirror import mirror
from .types import (
    DIRECTION_DOT,
    KIND_ARC_HEAD,
    KIND_CHAIN_HEAD,
    KIND_CHAIN_LINK,
    KIND_NORMAL,
    Beatmap,
    Bombs,
    ColorNotes,
    TempoMap,
    Walls,
)

__all__ = [
    "read_info",
    "load_beatmap",
    "half_jump_beats",
    "jump_distance",
    "jump_duration",
    "effective_njs",
    "mirror",
    "MapInfo",
    "DifficultyInfo",
    "DIFFICULTIES",
    "DEFAULT_NJS",
    "Beatmap",
    "ColorNotes",
    "Bombs",
    "Walls",
    "TempoMap",
    "KIND_NORMAL",
    "KIND_CHAIN_HEAD",
    "KIND_CHAIN_LINK",
    "KIND_ARC_HEAD",
    "DIRECTION_DOT",
]
