"""Who plays what: a heavy-tailed, skill-matched play matrix.

* Map popularity is lognormal (song-level and difficulty-level factors multiply), so a few maps are
  played by many and most by few — "drop the 1 % most-played maps" removes a real head.
* Each player plays a lognormal number of maps (a few play very many), chosen with probability
  ∝ popularity × a Gaussian kernel around the difficulty their skill suits.

Sampling goes through difficulty bins (a player's kernel picks bins, popularity picks maps inside a
bin), so it scales to the paper's 70 k × 85 k without forming the dense matrix.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

N_BINS = 25


def map_difficulty(level: np.ndarray, stars: np.ndarray) -> np.ndarray:
    """One scalar per map difficulty in [0, 5): the level plus the position within it."""
    return np.asarray(level, dtype=np.float64) + np.asarray(stars, dtype=np.float64)


def preferred_difficulty(skill: np.ndarray) -> np.ndarray:
    """The difficulty a player of ``skill`` mostly plays (standardised skill → 0..5 scale)."""
    s = np.asarray(skill, dtype=np.float64)
    z = (s - s.mean()) / max(s.std(), 1e-9) if len(s) > 1 else s * 0
    return np.clip(2.5 + 1.3 * z, 0.2, 4.8)


def sample_plays(maps: pd.DataFrame, players: pd.DataFrame, cfg, rng: np.random.Generator) -> pd.DataFrame:
    """Rows (player_id, map_id) without repeats, sorted by map then player.

    ``maps`` needs map_id, difficulty_value, popularity; ``players`` needs player_id, skill.
    """
    diff = maps["difficulty_value"].to_numpy()
    pop = maps["popularity"].to_numpy()
    n_maps = len(maps)
    edges = np.linspace(0.0, 5.0, N_BINS + 1)
    b = np.clip(np.searchsorted(edges, diff, side="right") - 1, 0, N_BINS - 1)
    order = np.lexsort((np.arange(n_maps), b))  # maps grouped by bin
    b_sorted = b[order]
    start = np.searchsorted(b_sorted, np.arange(N_BINS))
    stop = np.searchsorted(b_sorted, np.arange(N_BINS), side="right")
    mass = np.bincount(b, weights=pop, minlength=N_BINS)
    cum = np.cumsum(pop[order])  # within-bin CDFs from one cumsum
    centres = (edges[:-1] + edges[1:]) / 2

    n_pl = len(players)
    n_plays = np.exp(rng.normal(np.log(cfg.plays_per_player_median), cfg.plays_per_player_sigma, n_pl))
    n_plays = np.clip(np.round(n_plays), 1, min(cfg.max_plays_per_player, n_maps)).astype(np.int64)
    pref = preferred_difficulty(players["skill"].to_numpy())
    # players reach a little above their skill, and the hardest levels draw extra players (as on
    # BeatSaver, where Expert+ is the most played level): these plays score lower and spread wider.
    # The kernel is wider above a player's level than below it (players try maps beyond them more
    # often than they go back to easy ones).
    boost = np.array([1.0, 1.0, 1.0, 1.3, 2.2])[np.minimum(centres.astype(int), 4)]
    gap = centres[None, :] - pref[:, None] - 0.2
    width = cfg.skill_width * np.where(gap > 0, 1.3, 0.85)
    w = mass[None, :] * boost[None, :] * np.exp(-0.5 * (gap / width) ** 2)  # (P, bins)
    w /= w.sum(1, keepdims=True)
    n_draw = np.ceil(n_plays * 1.6 + 3).astype(np.int64)
    who = np.repeat(np.arange(n_pl), n_draw)
    cw = np.cumsum(w, axis=1)
    ub = rng.random(len(who))
    bins = np.minimum((ub[:, None] > cw[who]).sum(1), N_BINS - 1)
    # inside the bin: inverse CDF of popularity
    lo = np.where(start[bins] > 0, cum[np.maximum(start[bins] - 1, 0)], 0.0)
    hi = cum[np.maximum(stop[bins] - 1, 0)]
    um = lo + rng.random(len(who)) * (hi - lo)
    pos = np.clip(np.searchsorted(cum, um, side="right"), start[bins], np.maximum(stop[bins] - 1, start[bins]))
    ok = stop[bins] > start[bins]
    pick = order[pos]
    df = pd.DataFrame({"p": who[ok], "m": pick[ok]}).drop_duplicates()
    df = df[df.groupby("p").cumcount() < n_plays[df["p"].to_numpy()]]
    out = pd.DataFrame(
        {
            "player_id": players["player_id"].to_numpy()[df["p"].to_numpy()],
            "map_id": maps["map_id"].to_numpy()[df["m"].to_numpy()],
        }
    )
    return out.sort_values(["map_id", "player_id"], kind="stable").reset_index(drop=True)
