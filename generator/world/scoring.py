"""Human scores of world plays: TorchSaber's score of each trajectory, nothing else.

The world's "human" score of a play is ``SimResult.score`` of the play's trajectory, computed by the
same simulator that scores Robo-Saber's candidates. Uses TorchSaber's batched entry point for the
plays of one map when it exists, else ``simulate`` per play.
"""

from __future__ import annotations

import numpy as np

from generator.beatmap.types import Beatmap
from generator.replay.types import NoteEvents, Recording
from generator.torchsaber.simulate import simulate_heights


def make_recording(
    poses: np.ndarray, times: np.ndarray, height: float, player_id: str, map_id: str, beatmap: Beatmap
) -> Recording:
    """A world play as a ``Recording`` (60 Hz, float64 poses, no game verdicts)."""
    return Recording(
        times=times,
        poses=poses,
        rate=60.0,
        height=float(height),
        left_handed=False,
        events=NoteEvents.empty(),
        recorded_score=None,
        source=f"world:{player_id}:{map_id}",
        metadata={
            "player_id": player_id,
            "map_id": map_id,
            "difficulty": beatmap.difficulty,
            "mode": beatmap.characteristic,
            "jump_distance": float(beatmap.jump_distance),
            "world": True,
        },
    )


def score_plays(
    beatmap: Beatmap,
    poses: np.ndarray,
    times: np.ndarray,
    heights: np.ndarray,
    player_ids,
    map_id: str,
    device: str = "cpu",
) -> list:
    """SimResults (one per play, in order) of C plays of ``beatmap``: poses (C, F, 3, 7), times (F,).

    TorchSaber's batch entry point scores candidates of one player height at once, so plays are
    grouped by height (``simulate_heights``; world heights come in 5 cm steps, so a map's plays form a few
    groups). ``player_ids`` and ``map_id`` name the plays for callers; the scores do not depend on them.
    """
    return simulate_heights(beatmap, poses, times, heights, device=device)
