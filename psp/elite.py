"""The paper's Q1 protocol as a plan: elite held-out players with fixed exemplars on the most-played maps of each
level (``psp generate --synthetic K --elite paper``).

Robo-Saber's Q1 (does elite Robo-Saber play like a strong human?) conditions the player model on exemplars of
the **top 5 % of held-out players**, keeps **the same exemplars for a player on every map**, plays **the
most-played maps of each difficulty** (the paper: 100 a level) and compares **N_ref 0, 1 and 5**; Q2 (does
choosing among candidates help?) compares best-of-N_traj with argmax on the same maps and exemplars. Here:

* **elite** — the split's held-out players ranked by their mean human score on R (the split's train rows:
  scores a paper-protocol model may know; never N's answers), the top ``ELITE_SHARE`` (at least one); a seeded
  panel of at most ``MAX_PLAYERS`` of them plays (all of them when fewer), so the bill stays a few thousand
  rollouts at the paper's scale;
* **exemplars** — each elite player's plays on maps neither held out nor dropped (the cache's ``ref`` plays,
  what a held-out player's exemplars are drawn from in every K job), less the protocol's maps (an exemplar is
  never the target map's play), in a seeded order fixed per player; N_ref n uses the first n (N_ref 1's
  exemplar is one of N_ref 5's), each with a fixed segment start (:class:`FixedExemplarMaker`);
* **maps** — per difficulty level of the world's map table, the maps with the most distinct human players
  (ties by map id), :func:`maps_per_level` of them: the paper's 100 scaled by the level's size against the
  paper world's ≈ 17 000 maps a level, at least ``MIN_MAPS_PER_LEVEL`` (or all the level has), at most 100;
* **variants** — N_ref 0, 1, 5 at best of N_traj (the largest requested; the paper's 32 by default) and
  argmax, rows flagged ``exemplars = elite`` (the row's player is the elite player; as every held-out player is
  outside the training players, these rows never share a key with psp's older ``--elite`` rows of training
  players, and reports tell them apart by the split's held-out players).

Deterministic for (split, human table, map table, seed); the plan's record goes to K.json under ``q1_paper``.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np
import pandas as pd

from generator.errors import ModelError
from generator.rollout.grid import JobMaker, Variant, plan
from generator.rollout.rollout import Exemplars

ELITE = "elite"  # the exemplars flag of elite rows (as psp's older --elite rows)
ELITE_SHARE = 0.05  # the paper: exemplars from the top 5 % of held-out players
MAX_PLAYERS = 5  # elite players who play every protocol map (a seeded draw among the top 5 %)
N_REFS = (0, 1, 5)  # the paper's exemplar counts
PAPER_MAPS_PER_LEVEL = 100  # the paper's most-played maps of each difficulty
PAPER_LEVEL_MAPS = 17_000  # maps a level in the paper's world (≈ 85 k maps over 5 levels; the paper scale)
MIN_MAPS_PER_LEVEL = 3
ELITE_STREAM = 41  # random stream of the panel draw and the exemplar orders (agents 31, experts 12, grid 16)


def maps_per_level(n_maps: int) -> int:
    """How many of a level's ``n_maps`` maps the protocol plays: the paper's 100 a level scaled to the level's
    size (``100 × n / 17 000``, rounded), at least MIN_MAPS_PER_LEVEL, at most 100, never more than it has."""
    scaled = int(round(PAPER_MAPS_PER_LEVEL * n_maps / PAPER_LEVEL_MAPS))
    return int(min(n_maps, PAPER_MAPS_PER_LEVEL, max(MIN_MAPS_PER_LEVEL, scaled)))


def most_played_maps(human: pd.DataFrame, maps: pd.DataFrame | None) -> pd.DataFrame:
    """The protocol's maps (``map_id, difficulty, players``): per difficulty level of the map table (maps
    without one: ``unknown``), the :func:`maps_per_level` maps with the most distinct human players, ties by
    map id; levels in the game's order (the table's ``level``), maps by rank."""
    players = human.groupby(human["map_id"].astype(str))["player_id"].nunique()
    if maps is not None and "difficulty" in maps.columns:
        table = maps.drop_duplicates("map_id").assign(map_id=lambda f: f["map_id"].astype(str))
        level = table.set_index("map_id")["difficulty"].astype(str)
        level = pd.concat([level, pd.Series("unknown", index=players.index.difference(level.index))])
    else:
        level = pd.Series("unknown", index=players.index)
    frame = pd.DataFrame({"map_id": level.index, "difficulty": level.to_numpy()})
    frame["players"] = frame["map_id"].map(players).fillna(0).astype(int)
    rank = {}  # levels in the game's order where the table has it (its numeric ``level``), else by name
    if maps is not None and {"difficulty", "level"} <= set(maps.columns):
        rank = pd.to_numeric(maps["level"], errors="coerce").groupby(maps["difficulty"].astype(str)).min().to_dict()
    out = []
    for lv in sorted(dict.fromkeys(frame["difficulty"]), key=lambda v: (rank.get(v, math.inf), v)):
        g = frame[frame["difficulty"] == lv].sort_values(["players", "map_id"], ascending=[False, True])
        g = g[g["players"] > 0]  # a map nobody played has no human to rank against
        out.append(g.head(maps_per_level(int((frame["difficulty"] == lv).sum()))))
    return pd.concat(out, ignore_index=True) if out else frame.iloc[:0]


def elite_heldout(split, share: float = ELITE_SHARE) -> pd.DataFrame:
    """The top ``share`` of the split's held-out players (``player_id, skill, r_plays``, strongest first) by
    their mean human score on R (the split's train rows), among those with an R row; at least one player."""
    held = {str(p) for p in split.holdout_players}
    r = split.train[split.train["player_id"].astype(str).isin(held)]
    stats = r.groupby(r["player_id"].astype(str))["score"].agg(["mean", "count"])
    if not len(stats):
        raise ModelError("no held-out player has an R row: the paper's Q1 has no elite player", field="--elite")
    stats = stats.rename_axis("player_id").reset_index().sort_values(["mean", "player_id"], ascending=[False, True])
    k = max(1, int(round(share * len(stats))))
    top = stats.head(k)
    return pd.DataFrame(
        {"player_id": top["player_id"].to_numpy(str), "skill": top["mean"].to_numpy(float), "r_plays": top["count"]}
    ).reset_index(drop=True)


def _player_rng(seed: int, player_id: str, part: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), ELITE_STREAM, zlib.crc32(str(player_id).encode()), part])


def exemplar_maps(human: pd.DataFrame, split, players, avoid, n: int, seed: int) -> dict[str, list[str]]:
    """Each player's fixed exemplar maps: up to ``n`` of their played maps that are neither held out, dropped nor
    in ``avoid`` (the protocol's maps), in a seeded order fixed per player (the first k serve N_ref k)."""
    banned = {str(m) for m in (*split.holdout_maps, *split.dropped_maps, *avoid)}
    out = {}
    for p in players:
        mine = human.loc[human["player_id"].astype(str) == str(p), "map_id"].astype(str)
        pool = np.array(sorted(set(mine) - banned), dtype=object)
        order = _player_rng(seed, p, 0).permutation(len(pool))
        out[str(p)] = [str(m) for m in pool[order][:n]]
    return out


@dataclass(frozen=True)
class EliteProtocol:
    """The paper's Q1 plan: its elite panel, maps and each player's fixed exemplar maps."""

    elite: pd.DataFrame  # the top ELITE_SHARE of held-out players (player_id, skill, r_plays)
    players: pd.DataFrame  # the panel that plays (a seeded draw of at most MAX_PLAYERS of ``elite``)
    maps: pd.DataFrame  # map_id, difficulty, players (distinct humans)
    exemplars: dict  # player_id -> exemplar map ids, in order
    seed: int

    def pairs(self) -> pd.DataFrame:
        """Every panel player on every protocol map (``player_id, map_id``)."""
        ps, ms = self.players["player_id"].astype(str).to_numpy(), self.maps["map_id"].astype(str).to_numpy()
        return pd.DataFrame({"player_id": np.tile(ps, len(ms)), "map_id": np.repeat(ms, len(ps))})

    def variants(self, n_traj: int) -> list[Variant]:
        """N_ref 0, 1, 5 at best of ``n_traj`` and at argmax (Q2 on the same maps and exemplars)."""
        best = [Variant(n, int(n_traj), "best", ELITE) for n in N_REFS]
        return best + [Variant(n, 1, "argmax", ELITE) for n in N_REFS]

    def jobs(self, n_traj: int) -> pd.DataFrame:
        return plan(self.pairs(), self.variants(n_traj), self.seed)

    def record(self, n_traj: int) -> dict:
        """What K.json keeps under ``q1_paper``."""
        levels = {str(lv): g["map_id"].astype(str).tolist() for lv, g in self.maps.groupby("difficulty", sort=False)}
        return {
            "seed": int(self.seed),
            "share": ELITE_SHARE,
            "elite": self.elite["player_id"].astype(str).tolist(),
            "players": self.players["player_id"].astype(str).tolist(),
            "skill": [round(float(s), 6) for s in self.players["skill"]],
            "exemplars": {p: list(m) for p, m in self.exemplars.items()},
            "maps": levels,
            "maps_rule": f"per level max({MIN_MAPS_PER_LEVEL}, round({PAPER_MAPS_PER_LEVEL} x maps / "
            f"{PAPER_LEVEL_MAPS})), at most {PAPER_MAPS_PER_LEVEL}",
            "n_ref": list(N_REFS),
            "n_traj": int(n_traj),
        }


def q1_protocol(human: pd.DataFrame, maps: pd.DataFrame | None, split, seed: int) -> EliteProtocol:
    """The paper's Q1 plan of a world's human table, map table and paper split, for ``seed``."""
    elite = elite_heldout(split)
    k = min(MAX_PLAYERS, len(elite))
    pick = np.sort(np.random.default_rng([int(seed), ELITE_STREAM]).choice(len(elite), k, replace=False))
    players = elite.iloc[pick].reset_index(drop=True)
    chosen = most_played_maps(human, maps)
    ex = exemplar_maps(human, split, players["player_id"], chosen["map_id"], max(N_REFS), seed)
    return EliteProtocol(elite, players, chosen, ex, int(seed))


class FixedExemplarMaker(JobMaker):
    """A JobMaker whose elite rows of the protocol's players take fixed exemplars: the first n_ref of the
    player's exemplar plays, each with a segment start drawn once per player, so a player shows the model the
    same exemplars on every map; every other row is made as the base maker makes it (same sampler, caches)."""

    @classmethod
    def of(cls, base: JobMaker, protocol: EliteProtocol) -> FixedExemplarMaker:
        out = cls.__new__(cls)
        out.__dict__.update(base.__dict__)
        out.fixed = {p: out._fixed_plays(p, m, protocol.seed) for p, m in protocol.exemplars.items()}
        return out

    def _fixed_plays(self, player_id: str, maps: list[str], seed: int) -> tuple[np.ndarray, np.ndarray]:
        """(cache plays, segment starts) of ``player_id``'s exemplar maps, in order; maps the cache has no
        exemplar play of (too short, absent) are skipped."""
        p = self.player_index.get(player_id)
        pool = self.sampler.player_pool(p, -1) if p is not None else np.zeros(0, np.int64)
        by_map = {str(self.cache.map_ids[self.cache.map[i]]): int(i) for i in pool}
        plays = np.array([by_map[m] for m in maps if m in by_map], np.int64)
        u = _player_rng(seed, player_id, 1).random(len(plays))
        return plays, (u * self.sampler.n_starts[plays]).astype(np.int64)

    def row_exemplars(self, row) -> tuple[Exemplars, np.ndarray]:
        """The protocol's elite rows: the first n_ref of the player's fixed plays at their fixed starts, in play
        order; every other row as the base maker draws it."""
        fixed = self.fixed.get(str(row.player_id)) if str(row.exemplars) == ELITE else None
        if fixed is None:
            return super().row_exemplars(row)
        k = int(min(int(row.n_ref), len(fixed[0])))
        order = np.argsort(fixed[0][:k], kind="stable")
        plays, start = fixed[0][:k][order], fixed[1][:k][order]
        return self.exemplars_at(plays, start), plays


def describe(protocol: EliteProtocol) -> str:
    """One line on the plan (for logs and the CLI)."""
    levels = protocol.maps.groupby("difficulty", sort=False).size()
    n_ex = [len(v) for v in protocol.exemplars.values()]
    return (
        f"Q1 paper protocol: {len(protocol.players)} of {len(protocol.elite)} elite held-out players on "
        f"{len(protocol.maps)} maps ({', '.join(f'{lv} {n}' for lv, n in levels.items())}); exemplars per player "
        f"{min(n_ex, default=0)}–{max(n_ex, default=0)} (N_ref {', '.join(map(str, N_REFS))})"
    )
