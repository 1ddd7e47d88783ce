"""The world oracle: what a perfect player model would score.

A pair (player, map) is replayed with the world's own motion model and the player's true traits, but
with *fresh* random draws: ``default_rng([seed, ORACLE_STREAM, map_index, player_index])`` through the
same ``store.sample_draws`` (same float16 quantisation) that made the stored play, then scored by the
same TorchSaber path (``scoring.score_plays``). No model can know a play's draws, so the oracle's
score is the best prediction of a fresh play a player model could hope to match; its gap to the stored
human score is the world's play-to-play noise.

A pair's draws depend only on (world, seed, pair), never on which other pairs share the call or the
batch. TorchSaber scores a batch in float32, so the other plays of a batch can move a score in its last
bits (measured <= 6e-8). :func:`oracle_blocks` names those batches: scoring whole blocks in separate calls
(shards on the executor) gives the bits of one call over all pairs.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable

import numpy as np
import pandas as pd

from generator.errors import TableError, WorldError

from . import motion
from .builder import _check_seed
from .players import player_arrays
from .scoring import score_plays
from .store import DRAW_STREAM, WorldReader, play_motion, sample_draws

# random stream of oracle plays (the builder uses 1-5, DRAW_STREAM = 5 for stored plays; the player
# model 7-14)
ORACLE_STREAM = 20
assert ORACLE_STREAM != DRAW_STREAM
OUTSIDE_MAPS = 10**7  # map indices from here on key the draws of maps outside the world (no world has this many)
# pairs of one map scored per motion + TorchSaber call (the world builder's batch too, build_world(batch=64));
# memory per call grows with batch × the map's frames
BATCH = 64


def _indices(reader: WorldReader, pairs: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Map and player indices of every pair; an unknown id raises WorldError naming it."""
    for col in ("player_id", "map_id"):
        if col not in pairs.columns:
            raise TableError(f"pairs lack the {col!r} column", field=col)
    players = pd.Series(np.arange(len(reader.players)), index=reader.players["player_id"].astype(str))
    maps = pd.Series(np.arange(len(reader.maps)), index=reader.maps["map_id"].astype(str))
    out = []
    for col, table, csv in (("map_id", maps, reader.maps_csv), ("player_id", players, reader.players_csv)):
        ids = pairs[col].astype(str)
        known = ids.isin(table.index).to_numpy()
        if not known.all():
            bad = ids[~known].iloc[0]
            raise WorldError(f"unknown {col} {bad!r}: not in this world", file=csv, field=col)
        out.append(table[ids].to_numpy(dtype=np.int64))
    return out[0], out[1]


def _unique_pairs(reader: WorldReader, pairs: pd.DataFrame):
    """(map index, player index, inverse) of the unique pairs, sorted by map then player index."""
    mi, pi = _indices(reader, pairs)
    uniq, inverse = np.unique(mi * len(reader.players) + pi, return_inverse=True)
    return uniq // len(reader.players), uniq % len(reader.players), inverse.reshape(-1)


def oracle_blocks(reader: WorldReader, pairs: pd.DataFrame, batch: int = BATCH) -> pd.DataFrame:
    """The unique pairs of ``pairs`` in the order :func:`oracle_scores` scores them (by map, then player),
    with ``block``: the number of the batch each falls in. Any run of whole consecutive blocks scored in one
    call gives exactly the scores (to the bit) that one call over all of ``pairs`` gives."""
    u_mi, u_pi, _ = _unique_pairs(reader, pairs)
    new_map = np.r_[True, u_mi[1:] != u_mi[:-1]][: len(u_mi)]
    starts = np.nonzero(new_map)[0]
    rank = np.arange(len(u_mi)) - np.repeat(starts, np.diff(np.r_[starts, len(u_mi)]))
    first_of_block = new_map | (rank % int(batch) == 0)
    return pd.DataFrame(
        {
            "player_id": reader.players["player_id"].astype(str).to_numpy()[u_pi],
            "map_id": reader.maps["map_id"].astype(str).to_numpy()[u_mi],
            "block": np.cumsum(first_of_block) - 1,
        }
    )


def outside_map_index(map_id: str) -> int:
    """The draws' map key of a map outside the world (a playtest's new map): fixed by its id, apart from every
    world map's index."""
    return OUTSIDE_MAPS + zlib.crc32(str(map_id).encode("utf-8"))


def fresh_plays(
    bm,
    geom: motion.MapGeom,
    players: pd.DataFrame,
    pidx: np.ndarray,
    seed: int,
    map_index: int,
    *,
    stream: int = ORACLE_STREAM,
    device: str = "cpu",
):
    """Fresh plays of one map by the players at rows ``pidx`` of ``players`` (their true traits), each with the
    draws of ``(seed, stream, map_index, player index)``: (poses (C, F, 3, 7), times (F,), SimResults). A map
    outside the world (a playtest's new map) takes a ``map_index`` no world map has, so its draws are its own."""
    n_notes, n_walls = len(bm.notes), len(bm.walls)
    draws = [sample_draws(seed, map_index, int(p), n_notes, n_walls, stream=stream) for p in pidx]
    traits = player_arrays(players, pidx)
    poses, times, _ = play_motion(geom, traits, *(np.stack([d[i] for d in draws]) for i in range(3)))
    names = players["player_id"].to_numpy()[pidx]
    res = score_plays(bm, poses, times, traits["height"], names, str(bm.difficulty), device=device)
    return poses, times, res


def oracle_scores(
    reader: WorldReader,
    pairs: pd.DataFrame,
    seed: int,
    *,
    device: str = "cpu",
    progress: Callable[[int], object] | None = None,
    batch: int = BATCH,
    stream: int = ORACLE_STREAM,
) -> pd.DataFrame:
    """Oracle scores of ``pairs`` (columns player_id, map_id; any pairs, played or not).

    Returns ``player_id, map_id, score, source="oracle", seed`` in the input order (duplicate pairs get the
    same score). Pairs are grouped by map: one map geometry and ⌈n/batch⌉ motion + TorchSaber calls per
    map. ``progress(n)`` is called with the number of input rows just finished (``tqdm.update`` fits).
    ``stream=store.DRAW_STREAM`` with the world's seed replays the stored plays (a check, not an oracle).
    """
    seed = _check_seed(seed)
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise WorldError(f"expected batch >= 1, got {batch!r}", field="batch")
    u_mi, u_pi, inverse = _unique_pairs(reader, pairs)
    u_score = np.full(len(u_mi), np.nan)
    rows_per_pair = np.bincount(inverse, minlength=len(u_mi))
    for m in np.unique(u_mi):
        sel = np.nonzero(u_mi == m)[0]  # this map's unique pairs, ascending player index
        bm = reader.beatmap(str(reader.maps["map_id"].iloc[int(m)]))
        geom = motion.map_geometry(bm)
        for s in range(0, len(sel), int(batch)):
            part = sel[s : s + int(batch)]
            pidx = u_pi[part]
            _, _, res = fresh_plays(bm, geom, reader.players, pidx, seed, int(m), stream=stream, device=device)
            u_score[part] = [float(r.score) for r in res]
            if progress is not None:
                progress(int(rows_per_pair[part].sum()))
    scores = u_score[inverse]
    return pd.DataFrame(
        {
            "player_id": pairs["player_id"].astype(str).to_numpy(),
            "map_id": pairs["map_id"].astype(str).to_numpy(),
            "score": scores,
            "source": "oracle",
            "seed": seed,
        }
    )
