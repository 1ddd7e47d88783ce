"""Physics-tracked plays of one map, rescored by TorchSaber: what ``source = P`` rows are made of.

Physics sits below the world (the world's motion model uses the body's arm): nothing here imports
``generator.world``; world plays come from the reader that is passed in.
"""

from __future__ import annotations

import time

import numpy as np

from generator.beatmap.types import Beatmap
from generator.physics.track import track_play
from generator.torchsaber.simulate import simulate_heights


def track_and_score(
    beatmap: Beatmap,
    poses: np.ndarray,
    times: np.ndarray,
    heights: np.ndarray,
    player_ids,
    map_id: str,
    bodies: dict | None = None,
) -> list[dict]:
    """Track C plays (C, F, 3, 7) of ``beatmap`` at 60 Hz ``times`` by bodies of the players' ``heights`` and
    score the tracked motion; per play: ``score`` (TorchSaber map score of the tracked motion), ``outcome``
    (its per-note verdicts, (N,) OUTCOME_* codes), the tracking summary (``Tracked.summary``), ``wall_s`` and
    ``cpu_s`` (wall-clock and this process's CPU seconds the tracking took; on a shared machine the CPU time is
    the one-core cost)."""
    bodies = {} if bodies is None else bodies
    tracked, info = [], []
    for i in range(len(poses)):
        t0, c0 = time.perf_counter(), time.process_time()
        sim, tr = track_play(poses[i], times, float(heights[i]), bodies)
        tracked.append(sim)
        info.append({**tr.summary(), "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0})
    results = simulate_heights(beatmap, np.stack(tracked), times, np.asarray(heights, np.float64))
    return [{"score": float(r.score), "outcome": np.asarray(r.outcome), **row} for r, row in zip(results, info)]


REFERENCE_STREAM = 30  # random stream of reference players' fresh world plays (builder 1–5, oracle 20)


def world_plays(reader, map_id: str, player_ids, seed: int | None = None):
    """Poses (C, F, 3, 7), times (F,) and heights (C,) of ``player_ids`` on ``map_id`` from the world's motion
    model: their stored plays (``seed`` None; every id must have played the map) or fresh plays keyed by
    (seed, map, player) on REFERENCE_STREAM — any player on any map, as the paper's reference players need.
    ``reader`` is a ``generator.world.WorldReader``."""
    bm = reader.beatmap(map_id)
    if seed is None:
        return (*reader.map_trajectories(map_id, list(player_ids), bm), bm)
    return (*reader.fresh_trajectories(map_id, list(player_ids), int(seed), REFERENCE_STREAM, bm), bm)
