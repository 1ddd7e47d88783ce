"""What TorchSaber returns for one (map, recording): per-object outcomes and the map score."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

OUTCOME_GOOD = 0
OUTCOME_BAD = 1
OUTCOME_MISS = 2
OUTCOME_NAMES = ("good", "bad", "miss")


@dataclass(frozen=True)
class SimResult:
    """Per-note table in map order (arrays (N,)) plus bombs, walls and the map score.

    ``pre``/``post`` are the game's before/after-cut ratings in [0, 1] (70/30 points);
    ``swing`` = 0.7·pre + 0.3·post, zero for bad cuts and misses. ``score`` is the mean
    per-note swing score over colour notes (the paper's TorchSaber map score).
    """

    outcome: np.ndarray  # (N,) int64 OUTCOME_*
    pre: np.ndarray  # (N,) float64 in [0, 1]
    post: np.ndarray  # (N,) float64 in [0, 1]
    swing: np.ndarray  # (N,) float64 in [0, 1]
    cut_time: np.ndarray  # (N,) float64 song seconds of the cut (NaN for misses)
    cut_distance: np.ndarray  # (N,) float64 metres from cut to note centre (NaN for misses)
    bomb_hit: np.ndarray  # (B,) bool: each bomb counts once
    wall_hit: np.ndarray  # (W,) bool: head entered the wall
    wall_frames: int  # frames with the head inside any wall
    score: float  # mean swing score over colour notes, in [0, 1]
    game_score_estimate: int  # full game score: swing + accuracy points with the combo multiplier
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_good(self) -> int:
        return int((self.outcome == OUTCOME_GOOD).sum())

    @property
    def n_bad(self) -> int:
        return int((self.outcome == OUTCOME_BAD).sum())

    @property
    def n_miss(self) -> int:
        return int((self.outcome == OUTCOME_MISS).sum())

    @property
    def bomb_hits(self) -> int:
        return int(self.bomb_hit.sum())

    @property
    def wall_hits(self) -> int:
        return int(self.wall_hit.sum())
