"""The world oracle: what a perfect player model would score.

A pair (player, map) is replayed with the world's own motion model and the player's true traits, but
with *fresh* random draws: ``default_rng([seed, ORACLE_STREAM, map_index, player_index])`` through the
same ``store.sample_draws`` (same float16 quantisation) that made the stored play, then scored by the
same TorchSaber path (``scoring.score_plays``). No model can know a play's draws, so the oracle's
score is the best prediction of a fresh play a player model could hope to match; its gap to the stored
human score is the world's play-to-play noise.

A pair's score depends only on (world, seed, pair): draws are keyed by the pair, never by which other
pairs share the call or the batch.
"""

from __future__ import annotations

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


def oracle_scores(reader: WorldReader, pairs: pd.DataFrame, seed: int, *, device: str = "cpu",
                  progress: Callable[[int], object] | None = None, batch: int = 64,
                  stream: int = ORACLE_STREAM) -> pd.DataFrame:
    """Oracle scores of ``pairs`` (columns player_id, map_id; any pairs, played or not).

    Returns ``player_id, map_id, score, source="oracle", seed`` in the input order (duplicate pairs get the
    same score). Pairs are grouped by map: one map geometry and ⌈n/batch⌉ motion + TorchSaber calls per
    map. ``progress(n)`` is called with the number of input rows just finished (``tqdm.update`` fits).
    ``stream=store.DRAW_STREAM`` with the world's seed replays the stored plays (a check, not an oracle).
    """
    seed = _check_seed(seed)
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise WorldError(f"expected batch >= 1, got {batch!r}", field="batch")
    mi, pi = _indices(reader, pairs)
    key = mi * len(reader.players) + pi
    uniq, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    u_mi, u_pi = mi[first], pi[first]
    u_score = np.full(len(uniq), np.nan)
    rows_per_pair = np.bincount(inverse, minlength=len(uniq))
    pid_all = reader.players["player_id"].to_numpy()
    for m in np.unique(u_mi):
        sel = np.nonzero(u_mi == m)[0]                     # this map's unique pairs, ascending player index
        map_id = str(reader.maps["map_id"].iloc[int(m)])
        bm = reader.beatmap(map_id)
        geom = motion.map_geometry(bm)
        N, W = len(bm.notes), len(bm.walls)
        for s in range(0, len(sel), int(batch)):
            part = sel[s:s + int(batch)]
            pidx = u_pi[part]
            draws = [sample_draws(seed, int(m), int(p), N, W, stream=stream) for p in pidx]
            traits = player_arrays(reader.players, pidx)
            poses, times, _ = play_motion(geom, traits, np.stack([d[0] for d in draws]),
                                          np.stack([d[1] for d in draws]), np.stack([d[2] for d in draws]))
            res = score_plays(bm, poses, times, traits["height"], pid_all[pidx], map_id, device=device)
            u_score[part] = [float(r.score) for r in res]
            if progress is not None:
                progress(int(rows_per_pair[part].sum()))
    scores = u_score[inverse.reshape(-1)]
    return pd.DataFrame({"player_id": pairs["player_id"].astype(str).to_numpy(),
                         "map_id": pairs["map_id"].astype(str).to_numpy(),
                         "score": scores, "source": "oracle", "seed": seed})
