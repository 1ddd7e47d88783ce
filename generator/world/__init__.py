"""The synthetic Beat Saber world: procedural maps, simulated players, their motion and plays.

Public API::

    cfg = preset("tiny")                          # WorldConfig (micro, tiny, small, paper)
    manifest = build_world(cfg, seed, WorldPaths(...), workers=2)
    reader = WorldReader(maps_dir, plays_dir, players_csv, maps_csv, cfg.maps_per_chunk, seed)
    rec = reader.recording("p00012", "m00042-Expert")   # the stored play, as a 60 Hz Recording
    oracle = oracle_scores(reader, pairs, seed=0)      # fresh plays of pairs by their true players
    poses, times, results = fresh_plays(bm, geom, players, rows, seed, map_index)   # any map, any players

Lower levels: ``mapgen.generate_song`` + ``mapfiles.write_song`` (maps), ``players.sample_players``,
``motion.map_geometry`` + ``motion.generate`` (trajectories), ``playmatrix.sample_plays``,
``scoring.score_plays`` (TorchSaber). Nothing here imports psp.
"""

from .builder import WorldPaths, build_world
from .config import SCALES, WorldConfig, preset
from .oracle import ORACLE_STREAM, fresh_plays, oracle_blocks, oracle_scores
from .store import WorldReader

__all__ = [
    "ORACLE_STREAM",
    "SCALES",
    "WorldConfig",
    "WorldPaths",
    "WorldReader",
    "build_world",
    "fresh_plays",
    "oracle_blocks",
    "oracle_scores",
    "preset",
]
