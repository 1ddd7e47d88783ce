"""Where the player model's plays come from: one small interface over the world and, later, real replays.

A :class:`PlaySource` lists its plays (player, map, score), gives each map as a :class:`Beatmap` and each
play's 60 Hz 3p trajectory in the game's coordinates (not normalised). The training cache reads plays only
through it, so a store of ingested BSOR/XROR replays can stand in for the world without the model knowing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pandas as pd

from generator.beatmap.types import Beatmap


@dataclass(frozen=True)
class Trajectory:
    times: np.ndarray  # (F,) float64 song seconds at 60 Hz
    poses: np.ndarray  # (F, 3, 7) head, left, right: xyz + quaternion xyzw, metres
    height: float  # the player's height, m (for normalisation)


class PlaySource(Protocol):
    def plays(self) -> pd.DataFrame:
        """One row per play: player_id, map_id, score."""

    def beatmap(self, map_id: str) -> Beatmap:
        """The map difficulty ``map_id``."""

    def trajectories(
        self, map_id: str, player_ids: list[str], beatmap: Beatmap | None = None, every: int = 1
    ) -> list[Trajectory]:
        """The plays of ``player_ids`` on ``map_id``, in that order (``beatmap``: the map, if already loaded).

        ``every`` > 1: the caller reads the hands only at frames 0, every, 2·every, …; a source that computes
        its plays may leave the other frames' hands NaN (the head stays complete). Recordings ignore it.
        """

    def identity(self) -> dict:
        """JSON-able facts that change whenever the plays would (kind, version, seed, counts)."""


@dataclass
class WorldPlays:
    """A built synthetic world as a PlaySource (trajectories regenerated exactly from the stored draws)."""

    reader: object  # generator.world.WorldReader
    world_version: int

    def plays(self) -> pd.DataFrame:
        return self.reader.play_table()

    def beatmap(self, map_id: str) -> Beatmap:
        return self.reader.beatmap(map_id)

    def trajectories(
        self, map_id: str, player_ids: list[str], beatmap: Beatmap | None = None, every: int = 1
    ) -> list[Trajectory]:
        poses, times, heights = self.reader.map_trajectories(map_id, list(player_ids), beatmap, every=every)
        return [Trajectory(times, poses[i], float(heights[i])) for i in range(len(player_ids))]

    def identity(self) -> dict:
        return {
            "kind": "psp-world",
            "world_version": int(self.world_version),
            "seed": int(self.reader.seed),
            "maps": int(len(self.reader.maps)),
            "players": int(len(self.reader.players)),
        }
