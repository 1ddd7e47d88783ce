"""Training and validation items from the cache: (history, game state, exemplars, target chunk) as a Batch.

An item is a play and the keyframe index ``s`` of its chunk's first keyframe; its history is keyframes
``s−H … s−1`` (clamped at the play's first keyframe, as a rollout's first chunk sees it) and its target
``s … s+T−1``. Exemplars are segments of the **same player's plays on other maps**, each from a distinct
play (one segment repeated is not several exemplars), drawn from the roles the sampler is told to use
(``train`` plays for training items; a held-out player's ``ref`` plays for validation). ``n_ref`` is drawn
uniformly from 0 … max_ref per item so one model serves every exemplar count.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd
import torch

from .batch import Batch, GameState
from .cache import RATE, PlayCache
from .config import ModelConfig
from .gamestate import gather


@dataclass(frozen=True)
class Items:
    """B items as cache indices: play (B,) and chunk start keyframe (B,)."""

    play: np.ndarray
    start: np.ndarray


class ItemSampler:
    """Draws items of ``target_role`` plays and exemplars from ``ref_role`` plays of the same player.

    ``shard = (rank, world)`` keeps the target plays of players ``player % world == rank`` (data-parallel
    training: each rank draws its own players; their exemplars are the same players' plays, so in-shard too).
    """

    def __init__(
        self,
        cache: PlayCache,
        cfg: ModelConfig,
        target_role: str = "train",
        ref_role: str | tuple[str, ...] = "train",
        shard: tuple[int, int] = (0, 1),
    ):
        self.cache, self.cfg = cache, cfg
        self.targets = cache.plays_of(target_role)
        n_kf = cache.n_keyframes()
        self.n_starts = np.maximum(n_kf - cfg.chunk + 1, 0)  # chunk starts per play (0 … K−T)
        rank, world = shard
        self.targets = self.targets[(self.n_starts[self.targets] > 0) & (cache.player[self.targets] % world == rank)]
        if not len(self.targets):
            raise ValueError(
                f"no {target_role} play{f' of shard {rank}/{world}' if world > 1 else ''} is long "
                f"enough for a {cfg.chunk}-keyframe chunk"
            )
        w = self.n_starts[self.targets].astype(np.float64)
        self.target_cdf = np.cumsum(w) / w.sum()
        roles = (ref_role,) if isinstance(ref_role, str) else tuple(ref_role)
        refs = np.concatenate([cache.plays_of(r) for r in roles])
        refs = refs[self.n_starts[refs] > 0]
        order = np.argsort(cache.player[refs], kind="stable")
        self.refs = refs[order]
        self.ref_off = np.searchsorted(cache.player[self.refs], np.arange(len(cache.player_ids) + 1))

    @cached_property
    def play_percentile(self) -> np.ndarray:
        """Each exemplar-pool play's within-map percentile (float64 over cache plays; NaN outside the pool): the
        rank of its score among the pool's plays of the same map, ties counted half, over their number."""
        c = self.cache
        scores = pd.Series(c.score[self.refs])
        by_map = scores.groupby(c.map[self.refs])
        out = np.full(len(c.score), np.nan)
        out[self.refs] = ((by_map.rank(method="average") - 0.5) / by_map.transform("size")).to_numpy(np.float64)
        return out

    @cached_property
    def player_skill(self) -> np.ndarray:
        """Each player's skill (n_players,) float32: the mean of their pool plays' ``play_percentile`` (the rank
        grid.JobMaker.skill reads for a rollout, over all of the player's pool plays); 0.5 for a player with no
        pool play. The target of the style tokens' skill head (``skill_weight``)."""
        c = self.cache
        skill = np.full(len(c.player_ids), 0.5, np.float32)
        mean = pd.Series(self.play_percentile[self.refs]).groupby(c.player[self.refs]).mean()
        skill[mean.index.to_numpy()] = mean.to_numpy(np.float32)
        return skill

    # --- choosing items -------------------------------------------------------------------------------
    def draw_items(self, rng: np.random.Generator, n: int) -> Items:
        """``n`` items uniform over (play, chunk start) pairs of the target plays."""
        play = self.targets[
            np.searchsorted(self.target_cdf, rng.random(n), side="right").clip(0, len(self.targets) - 1)
        ]
        start = (rng.random(n) * self.n_starts[play]).astype(np.int64)
        return Items(play, start)

    def exemplar_pool(self, play: int, target_map: int | None = None) -> np.ndarray:
        """Plays that may lend exemplars to an item of ``play``: the same player's ref-role plays on maps other
        than ``target_map`` (default: the map of ``play``)."""
        return self.player_pool(
            int(self.cache.player[play]), int(self.cache.map[play] if target_map is None else target_map)
        )

    def player_pool(self, player: int, exclude_map: int) -> np.ndarray:
        """Player ``player``'s ref-role plays on maps other than ``exclude_map`` (cache indices)."""
        pool = self.refs[self.ref_off[player] : self.ref_off[player + 1]]
        return pool[self.cache.map[pool] != exclude_map]

    def draw_exemplars(
        self, rng: np.random.Generator, items: Items, n_ref=None, donors: np.ndarray | None = None
    ) -> tuple[Items, np.ndarray, np.ndarray]:
        """Exemplar segments for each item: (segments, item of each, n_ref per item).

        ``n_ref`` None draws 0 … max_ref per item; an int fixes it (capped by the pool). ``donors`` (B,) plays
        whose *player* lends the exemplars instead (shuffled-exemplar controls); the target map is still excluded.
        """
        B = len(items.play)
        want = rng.integers(0, self.cfg.max_ref + 1, B) if n_ref is None else np.full(B, int(n_ref))
        ex_play, ex_item = [], []
        got = np.zeros(B, np.int64)
        for b in range(B):
            lender = int(items.play[b] if donors is None else donors[b])
            pool = self.exemplar_pool(lender, int(self.cache.map[items.play[b]]))
            k = int(min(want[b], len(pool)))
            if k:
                ex_play.append(rng.choice(pool, size=k, replace=False))
                ex_item.append(np.full(k, b))
                got[b] = k
        ex_play = np.concatenate(ex_play).astype(np.int64) if ex_play else np.zeros(0, np.int64)
        ex_item = np.concatenate(ex_item).astype(np.int64) if ex_item else np.zeros(0, np.int64)
        start = (rng.random(len(ex_play)) * self.n_starts[ex_play]).astype(np.int64)
        return Items(ex_play, start), ex_item, got

    # --- assembling tensors ---------------------------------------------------------------------------
    def motion(self, items: Items) -> tuple[np.ndarray, np.ndarray]:
        """History (B, H, 27) and chunk (B, T, 27) float32 of the items."""
        H, T = self.cfg.history, self.cfg.chunk
        base = self.cache.kf_off[items.play]
        rel = items.start[:, None] + np.arange(-H, T)[None, :]  # (B, H+T), history clamped at 0
        kf = self.cache.keyframes[base[:, None] + np.maximum(rel, 0)].astype(np.float32)
        return kf[:, :H], kf[:, H:]

    def chunk_times(self, items: Items) -> np.ndarray:
        """Song time (B,) of each item's first chunk keyframe."""
        return self.cache.t0[items.play] + items.start * self.cache.stride / RATE

    def game(self, items: Items) -> GameState:
        return GameState.from_arrays(
            gather(self.cache.objects, self.cache.map[items.play], self.chunk_times(items), self.cfg)
        )

    def batch(self, items: Items, exemplars: Items, ex_item: np.ndarray, n_ref: np.ndarray) -> Batch:
        hist, target = self.motion(items)
        ex_hist, ex_chunk = self.motion(exemplars)
        return Batch(
            history=torch.from_numpy(hist),
            game=self.game(items),
            ex_history=torch.from_numpy(ex_hist),
            ex_chunk=torch.from_numpy(ex_chunk),
            ex_game=self.game(exemplars),
            ex_item=torch.from_numpy(ex_item),
            n_ref=torch.from_numpy(n_ref.astype(np.int64)),
            target=torch.from_numpy(target),
            ex_player=torch.from_numpy(self.cache.player[exemplars.play].astype(np.int64)),
            ex_skill=torch.from_numpy(self.player_skill[self.cache.player[exemplars.play]])
            if self.cfg.skill_weight > 0
            else None,
        )

    def sample(self, rng: np.random.Generator, n: int) -> Batch:
        """A training batch of ``n`` random items with 0 … max_ref exemplars each."""
        items = self.draw_items(rng, n)
        ex, ex_item, n_ref = self.draw_exemplars(rng, items)
        return self.batch(items, ex, ex_item, n_ref)
