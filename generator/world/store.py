"""World plays on disk: per-play random draws (float16) from which trajectories regenerate exactly.

Why draws, not frames: a 60 Hz float16 trajectory costs 42 bytes a frame (≈ 1.5 GB for tiny's 40 k+
plays); the motion model is a deterministic float64 function of (map file, player traits, draws), so
storing the draws — 12 bytes per note plus a few per play, ≈ 1 KB a play — keeps everything that
makes a play what it is. The builder quantises the draws to float16 *before* generating motion, so
the trajectory it scored and the one regenerated from disk are the same bits.

Chunk file ``plays/chunk-00012.npz`` (one per ``maps_per_chunk`` map difficulties, in maps.csv order):
``map_index, player_index`` (P,) int32; ``note_off`` (P+1,) int64 and ``note_draws`` (ΣN, 6) float16;
``play_draws`` (P, 4) float16; ``wall_off`` (P+1,) and ``wall_draws`` (ΣW,) float16; outcomes
``score`` float64, ``n_good, n_bad, n_miss, bomb_hits, wall_hits`` int32, ``game_score`` int64.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from generator.beatmap import load_beatmap
from generator.errors import WorldError
from generator.io import write_npz_atomic

from . import motion
from .players import player_arrays
from .scoring import make_recording
from .version import WORLD_VERSION

DRAW_STREAM = 5


def sample_draws(seed: int, map_index: int, player_index: int, n_notes: int, n_walls: int, stream: int = DRAW_STREAM):
    """The random draws of one play, float16-quantised: (N, 6), (4,), (W,). Depends only on its keys.

    ``stream`` is DRAW_STREAM for the world's stored plays; other streams give fresh plays of the same
    pair (``oracle.ORACLE_STREAM``).
    """
    rng = np.random.default_rng([int(seed), int(stream), int(map_index), int(player_index)])
    nd = rng.standard_normal((n_notes, motion.N_NOTE_DRAWS))
    nd[:, 4] = rng.random(n_notes)
    pd_ = rng.random(motion.N_PLAY_DRAWS)
    wd = rng.random(n_walls)
    return tuple(np.clip(a, -60000, 60000).astype(np.float16) for a in (nd, pd_, wd))


def play_motion(geom: motion.MapGeom, traits: dict, note_draws, play_draws, wall_draws, every: int = 1):
    """Poses (C, F, 3, 7), times (F,), plan info for C plays from float16 draws (stacked); ``every``: see
    ``motion.generate``."""
    nd = np.asarray(note_draws, dtype=np.float64)
    return motion.generate(
        geom,
        traits,
        nd,
        np.asarray(play_draws, dtype=np.float64),
        np.asarray(wall_draws, dtype=np.float64),
        every=every,
    )


def play_motions(items, every: int = 1):
    """:func:`play_motion` of several ``(geom, traits, note_draws, play_draws, wall_draws)`` batches (a chunk's
    maps), the arm's solves batched across them (``motion.generate_many``: the same bits); yields per item."""
    return motion.generate_many(
        [(geom, traits, *(np.asarray(a, dtype=np.float64) for a in draws)) for geom, traits, *draws in items],
        every=every,
    )


def read_table(path: str | Path) -> pd.DataFrame:
    """players.csv / maps.csv with floats parsed exactly as written (trajectories depend on them)."""
    return pd.read_csv(path, keep_default_na=False)


def chunk_path(plays_dir: str | Path, k: int) -> Path:
    return Path(plays_dir) / f"chunk-{k:05d}.npz"


def write_chunk(path: Path, arrays: dict) -> None:
    write_npz_atomic(path, arrays)


def read_chunk(path: Path) -> dict:
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError) as exc:
        raise WorldError(
            f"unreadable plays chunk ({exc})", file=path, hint="delete the chunk and rerun `psp world` to rebuild it"
        ) from None


@dataclass
class WorldReader:
    """Read access to a built world: beatmaps, player traits, plays and regenerated recordings."""

    maps_dir: Path
    plays_dir: Path
    players_csv: Path
    maps_csv: Path
    maps_per_chunk: int
    seed: int

    def __post_init__(self):
        for p in (self.players_csv, self.maps_csv):
            if not Path(p).exists():
                raise WorldError("missing world table", file=p, hint="build the world with `psp world`")
        self.players = read_table(self.players_csv)
        self.maps = read_table(self.maps_csv)
        self._map_index = {m: i for i, m in enumerate(self.maps["map_id"])}
        self._player_index = {p: i for i, p in enumerate(self.players["player_id"])}
        self._last_chunk: tuple[int, dict] | None = None  # consecutive reads of one chunk's maps load it once

    @classmethod
    def open(cls, paths) -> WorldReader:
        """A reader for a world built into ``paths`` (a WorldPaths); chunking and seed from its manifest."""
        if not Path(paths.manifest).exists():
            raise WorldError("missing world manifest", file=paths.manifest, hint="build the world with `psp world`")
        man = json.loads(Path(paths.manifest).read_text())
        if man.get("kind") != "psp-world":
            raise WorldError("not a world manifest (kind != psp-world)", file=paths.manifest, field="kind")
        if man.get("world_version") != WORLD_VERSION:
            raise WorldError(
                f"built by world model version {man.get('world_version')}, this code is version "
                f"{WORLD_VERSION}: its plays would not regenerate the same",
                file=paths.manifest,
                field="world_version",
                hint="rebuild the world with `psp world`",
            )
        return cls(
            Path(paths.maps_dir),
            Path(paths.plays_dir),
            Path(paths.players_csv),
            Path(paths.maps_csv),
            int(man["files"]["maps_per_chunk"]),
            int(man["seed"]),
        )

    def beatmap(self, map_id: str):
        row = self.maps.iloc[self._index(self._map_index, map_id, "map_id")]
        return load_beatmap(Path(self.maps_dir) / row["folder"], row["difficulty"])

    @staticmethod
    def _index(table: dict, key: str, field: str) -> int:
        if key not in table:
            raise WorldError(f"unknown {field} {key!r}", field=field)
        return table[key]

    def positions(self, ids, field: str) -> np.ndarray:
        """Row numbers of ``ids`` in the players' (``field`` player_id) or maps' (map_id) table; an unknown id is a
        WorldError naming it and the table's file."""
        table, file = (self.players, self.players_csv) if field == "player_id" else (self.maps, self.maps_csv)
        index = {str(v): i for i, v in enumerate(table[field])}
        missing = [i for i in ids if str(i) not in index]
        if missing:
            raise WorldError(f"unknown {field} {missing[0]!r}: not in this world", file=file, field=field)
        return np.array([index[str(i)] for i in ids], np.int64)

    def fresh_trajectories(self, map_id: str, player_ids, seed: int, stream: int, beatmap=None):
        """Fresh plays of ``player_ids`` on ``map_id`` (any player on any map): draws keyed by (seed, stream, map,
        player) through :func:`sample_draws`. Returns poses (C, F, 3, 7), times (F,) and heights (C,)."""
        bm = beatmap if beatmap is not None else self.beatmap(map_id)
        mi = self.positions([map_id], "map_id")[0]
        pis = self.positions(list(player_ids), "player_id")
        draws = [sample_draws(int(seed), int(mi), int(p), len(bm.notes), len(bm.walls), stream=stream) for p in pis]
        traits = player_arrays(self.players, pis)
        poses, times, _ = play_motion(
            motion.map_geometry(bm), traits, *(np.stack([d[i] for d in draws]) for i in range(3))
        )
        return poses, times, traits["height"]

    def chunk(self, k: int) -> dict:
        if self._last_chunk is None or self._last_chunk[0] != k:
            self._last_chunk = (k, read_chunk(chunk_path(self.plays_dir, k)))
        return self._last_chunk[1]

    def play_table(self) -> pd.DataFrame:
        """Every stored play: player_id, map_id, score (chunk order)."""
        parts = []
        n_chunks = (len(self.maps) + self.maps_per_chunk - 1) // self.maps_per_chunk
        for k in range(n_chunks):
            ch = self.chunk(k)
            parts.append(
                pd.DataFrame(
                    {
                        "player_id": self.players["player_id"].to_numpy()[ch["player_index"]],
                        "map_id": self.maps["map_id"].to_numpy()[ch["map_index"]],
                        "score": ch["score"],
                    }
                )
            )
        return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=["player_id", "map_id", "score"])

    def map_trajectories(self, map_id: str, player_ids, beatmap=None, every: int = 1):
        """The stored plays of ``player_ids`` on ``map_id``, regenerated in one batch.

        Returns poses (C, F, 3, 7) float64, times (F,) and heights (C,) in the order of ``player_ids``;
        ``every`` > 1 leaves the hands NaN off frames 0, every, … (``motion.generate``).
        """
        mi = self._index(self._map_index, map_id, "map_id")
        pis = np.array([self._index(self._player_index, p, "player_id") for p in player_ids], dtype=np.int64)
        ch = self.chunk(mi // self.maps_per_chunk)
        rows = np.nonzero(ch["map_index"] == mi)[0]
        by_player = {int(ch["player_index"][j]): int(j) for j in rows}
        missing = [p for p, i in zip(player_ids, pis) if int(i) not in by_player]
        if missing:
            raise WorldError(f"player {missing[0]} did not play {map_id}", field="player_id")
        js = [by_player[int(i)] for i in pis]
        bm = beatmap if beatmap is not None else self.beatmap(map_id)
        geom = motion.map_geometry(bm)
        nd = np.stack([ch["note_draws"][ch["note_off"][j] : ch["note_off"][j + 1]] for j in js])
        wd = np.stack([ch["wall_draws"][ch["wall_off"][j] : ch["wall_off"][j + 1]] for j in js])
        traits = player_arrays(self.players, pis)
        poses, times, _ = play_motion(geom, traits, nd, ch["play_draws"][js], wd, every=every)
        return poses, times, traits["height"]

    def recording(self, player_id: str, map_id: str):
        """The stored play of ``player_id`` on ``map_id``, regenerated as a 60 Hz Recording."""
        bm = self.beatmap(map_id)
        poses, times, heights = self.map_trajectories(map_id, [player_id], bm)
        return make_recording(poses[0], times, float(heights[0]), player_id, map_id, bm)
