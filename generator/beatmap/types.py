"""The typed, time-sorted map that every simulator and model reads.

Coordinates follow the map file: ``x`` is the line index 0-3 (left to right), ``y`` the line
layer 0-2 (bottom to top). Times are song seconds (the moment a note is to be cut), already
passed through the tempo events the game honours.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Note kinds: how the note scores in the game.
KIND_NORMAL = 0  # arrow or dot colour note: 70 pre + 30 post + 15 accuracy
KIND_CHAIN_HEAD = 1  # head of a burst slider (chain): 70 pre + 15 accuracy, no post rating
KIND_CHAIN_LINK = 2  # chain link segment: fixed 20 points when cut by the right saber
KIND_ARC_HEAD = 3  # colour note at the head of an arc: scores as normal, post rating granted in full

DIRECTION_DOT = 8
STANDARD_DIRECTIONS = (
    0,
    1,
    2,
    3,
    4,
    5,
    6,
    7,
    8,
)  # up, down, left, right, up-left, up-right, down-left, down-right, any
# Roll angle θ (degrees) of each cut direction 0-8 (a dot rolls as a down arrow): the note's local −y turns to the
# arrow's direction (sin θ, −cos θ) in the player's view (x right, y up), so 0 is down and angles run
# counter-clockwise as the player sees them. The one table map parsing, TorchSaber and the world's motion read.
DIRECTION_ANGLE = np.array([180.0, 0.0, -90.0, 90.0, -135.0, 135.0, -45.0, 45.0, 0.0])


def direction_angle(direction) -> np.ndarray:
    """The roll angle (degrees, :data:`DIRECTION_ANGLE`) of each cut direction; a value outside 0-8 rolls as a
    dot (8). The one lookup map parsing and TorchSaber use, so an unknown direction means the same in both."""
    d = np.asarray(direction)
    return DIRECTION_ANGLE[np.where((d >= 0) & (d <= 8), d, 8)]


@dataclass(frozen=True)
class TempoMap:
    """Piecewise-constant tempo: beat → seconds.

    ``beats[i]`` is where segment i starts (beats[0] == 0), ``bpms[i]`` its tempo and
    ``seconds[i]`` the song time at ``beats[i]``.
    """

    beats: np.ndarray  # (S,) float64, sorted, beats[0] == 0
    bpms: np.ndarray  # (S,) float64 > 0
    seconds: np.ndarray  # (S,) float64

    @staticmethod
    def constant(bpm: float) -> TempoMap:
        return TempoMap(np.array([0.0]), np.array([float(bpm)]), np.array([0.0]))

    def to_seconds(self, beat) -> np.ndarray:
        beat = np.asarray(beat, dtype=np.float64)
        seg = np.clip(np.searchsorted(self.beats, beat, side="right") - 1, 0, len(self.beats) - 1)
        return self.seconds[seg] + (beat - self.beats[seg]) * 60.0 / self.bpms[seg]


@dataclass(frozen=True)
class ColorNotes:
    """Colour notes, chain links included (kind tells them apart). All arrays (N,)."""

    time: np.ndarray  # float64 seconds
    beat: np.ndarray  # float64 beats as written in the file
    x: np.ndarray  # int64 line index 0-3 (may exceed for mapping extensions)
    y: np.ndarray  # int64 line layer 0-2
    color: np.ndarray  # int64 0 left/red, 1 right/blue
    direction: np.ndarray  # int64 0-8 as in the map file
    angle: np.ndarray  # float64 extra rotation in degrees (v3 angle offset; chain link slope)
    kind: np.ndarray  # int64 KIND_*
    pos_x: np.ndarray  # float64 exact lane position (chain links sit between lanes), in lanes
    pos_y: np.ndarray  # float64 exact layer position, in layers

    def __len__(self) -> int:
        return int(self.time.shape[0])


@dataclass(frozen=True)
class Bombs:
    time: np.ndarray  # (B,) float64 seconds
    beat: np.ndarray  # (B,) float64
    x: np.ndarray  # (B,) int64
    y: np.ndarray  # (B,) int64

    def __len__(self) -> int:
        return int(self.time.shape[0])


@dataclass(frozen=True)
class Walls:
    time: np.ndarray  # (W,) float64 start, seconds
    beat: np.ndarray  # (W,) float64 start beat
    duration: np.ndarray  # (W,) float64 seconds (through the tempo map: end − start)
    x: np.ndarray  # (W,) int64 lane of the left edge
    y: np.ndarray  # (W,) int64 bottom layer (v2 full wall → 0, crouch wall → 2)
    w: np.ndarray  # (W,) int64 width in lanes
    h: np.ndarray  # (W,) int64 height in layers (v2 full → 5, crouch → 3)

    def __len__(self) -> int:
        return int(self.time.shape[0])


@dataclass(frozen=True)
class Beatmap:
    """One difficulty of one map, ready to simulate."""

    notes: ColorNotes
    bombs: Bombs
    walls: Walls
    tempo: TempoMap
    bpm: float  # base BPM from Info
    njs: float  # note jump speed, m/s
    jump_offset: float  # noteJumpStartBeatOffset, beats
    half_jump_beats: float  # half jump duration in beats (the game's rule, offset applied)
    jump_duration: float  # seconds a note spends jumping (2 × hjd × beat)
    jump_distance: float  # metres (njs × jump_duration)
    characteristic: str  # Standard, OneSaber, NoArrows, Lawless, ...
    difficulty: str  # Easy, Normal, Hard, Expert, ExpertPlus
    song_duration: float  # seconds, last object end (or audio length when known)
    version: str  # difficulty file format version string
    source: str  # path of the difficulty file
    metadata: dict[str, Any] = field(default_factory=dict)  # song name, mapper, _BPMChanges, arcs, ...
