"""One recording of 3-point play (headset + two controllers) from any source.

Replay readers (BSOR, XROR), the synthetic world's motion model, Robo-Saber rollouts and
physics tracking all produce a ``Recording``; TorchSaber and the models consume it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

DEVICES = ("head", "left", "right")

EVENT_GOOD = 0
EVENT_BAD = 1
EVENT_MISS = 2
EVENT_BOMB = 3


@dataclass(frozen=True)
class NoteEvents:
    """The game's per-note verdicts as recorded (BSOR notes). All arrays (E,), in recording order."""

    note_id: np.ndarray  # int64 scoringType·10000 + lineIndex·1000 + lineLayer·100 + colorType·10 + cutDirection
    event_time: np.ndarray  # float64 song seconds of the cut / miss
    spawn_time: np.ndarray  # float64 the note's song time
    event_type: np.ndarray  # int64 EVENT_*
    pre: np.ndarray  # float64 before-cut rating in [0, 1] (NaN when not a cut)
    post: np.ndarray  # float64 after-cut rating in [0, 1] (NaN when not a cut)
    cut_distance: np.ndarray  # float64 metres from the cut to the note centre (NaN when not a cut)
    saber_speed: np.ndarray  # float64 m/s at the cut (NaN when not a cut)
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # other per-event fields kept by the reader

    def __len__(self) -> int:
        return int(self.note_id.shape[0])

    @staticmethod
    def empty() -> NoteEvents:
        f = np.zeros(0, dtype=np.float64)
        i = np.zeros(0, dtype=np.int64)
        return NoteEvents(i, f, f, i, f, f, f, f)


@dataclass(frozen=True)
class Recording:
    """3p motion at its own rate, with who played and what the game said.

    ``poses[f, d]`` = (x, y, z, qx, qy, qz, qw) of device d ∈ (head, left, right) at ``times[f]``,
    in Unity world coordinates (x right, y up, z forward), metres; quaternions xyzw, unit norm.
    """

    times: np.ndarray  # (F,) float64 song seconds, non-decreasing after resampling
    poses: np.ndarray  # (F, 3, 7) float32/float64
    rate: float  # nominal frames per second
    height: float  # player height in metres as recorded (NaN if unknown)
    left_handed: bool
    events: NoteEvents
    recorded_score: int | None = None
    source: str = ""  # file path or "world:<player>:<map>"
    metadata: dict[str, Any] = field(default_factory=dict)  # difficulty, mode, song hash, jump distance, ...

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])
