"""The synthetic grid: many rollout jobs, planned as a table, run in shards that survive being killed.

A **variant** says how a row was made (exemplar count, candidates per chunk, selection rule, whose exemplars and
how they are chosen: ``own`` draws the player's exemplar plays at random, ``similar`` takes those on the maps
most like the target map, :func:`map_profile`);
a **plan** is the job table — one row per (player, map, variant) with the job's own seed — in a fixed order
(map by map, so a shard's jobs share maps and reward calls). ``run_plan`` rolls out consecutive blocks of
jobs (shards) and writes each finished shard atomically to ``shard-NNNNN.npz`` (scores, and optionally the
chosen keyframes from which ``interpolate`` remakes the emitted 60 Hz frames bit for bit). A killed run loses
at most the shard in flight; a rerun skips finished shards, so no row is lost or written twice. A job's result
depends only on the model, its map, height, exemplars and seed, up to float32 rounding in batched arithmetic
(which can flip a near-tie between candidates, docs/ARCHITECTURE.md); a rerun with the same shard size gives the
same rows bit for bit.
"""

from __future__ import annotations

import hashlib
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from generator.errors import ModelError
from generator.executor import Backend, one_torch_thread, run_jobs
from generator.io import remove_leftovers, write_npz_atomic
from generator.model.batch import GameState
from generator.model.cache import PlayCache
from generator.model.ccm import PlayerModel
from generator.model.gamestate import ObjectTable, gather
from generator.model.sampler import Items, ItemSampler

from .rollout import Exemplars, Job, RolloutConfig, rollout_many
from .selection import SELECTIONS

SIMILAR = "similar"  # the pair's own player, exemplars from the plays on the maps most like the target
EXEMPLAR_KINDS = ("own", SIMILAR, "elite", "agent", "expert")  # agent, expert: a panel player with its own exemplars
JOB_COLUMNS = ["player_id", "map_id", "n_ref", "n_traj", "selection", "exemplars", "seed"]
ROW_COLUMNS = ["player_id", "map_id", "score", "source", "n_ref", "n_traj", "selection", "exemplars", "seed"]
EXEMPLAR_STREAM = 16  # a job's exemplar draws (the rollout's Gumbel draws use rollout.SEED_STREAM)
PEAK_WINDOW_S = 4.0  # map_profile's peak density window (as psp.mapfeatures' peak_nps: about two bars)


@dataclass(frozen=True)
class Variant:
    """How rows are made: ``n_ref`` exemplars, ``n_traj`` candidates per chunk (1 under argmax), the selection
    rule (best of the candidates by TorchSaber reward, the codes' argmax, or ``skill``: the candidate at the
    exemplars' skill quantile, ``JobMaker.skill``) and whose exemplars (the player's own drawn at random; the
    player's own on the maps most like the target, ``similar``; an elite player's — then the row's player is
    that elite player — or, flagged apart from the pairs' own rows, a population agent's or an expert reference
    player's own: psp.agents)."""

    n_ref: int = 5
    n_traj: int = 32
    selection: str = "best"
    exemplars: str = "own"

    def __post_init__(self):
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, not {self.selection!r}")
        if self.exemplars not in EXEMPLAR_KINDS:
            raise ValueError(f"exemplars must be one of {EXEMPLAR_KINDS}, not {self.exemplars!r}")
        if self.n_ref < 0 or self.n_traj < 1:
            raise ValueError("n_ref must be ≥ 0 and n_traj ≥ 1")
        if self.selection == "argmax" and self.n_traj != 1:
            raise ValueError("an argmax variant has n_traj 1")

    def config(self, base: RolloutConfig = RolloutConfig()) -> RolloutConfig:
        return RolloutConfig(
            n_traj=self.n_traj,
            argmax=self.selection == "argmax",
            context_frames=base.context_frames,
            lambdas=base.lambdas,
        )


def job_seed(seed: int, player_id: str, map_id: str, variant: Variant) -> int:
    """A job's seed from the run's seed and its key alone (stable across processes and plans)."""
    key = f"{player_id}|{map_id}|{variant.n_ref}|{variant.n_traj}|{variant.selection}|{variant.exemplars}"
    return int(np.random.SeedSequence([int(seed), zlib.crc32(key.encode())]).generate_state(1)[0])


def plan(pairs: pd.DataFrame, variants: Iterable[Variant], seed: int) -> pd.DataFrame:
    """The job table of every pair (player_id, map_id) under every variant, map by map; unique keys."""
    frames = []
    for v in variants:
        f = (
            pairs[["player_id", "map_id"]]
            .astype(str)
            .assign(n_ref=v.n_ref, n_traj=v.n_traj, selection=v.selection, exemplars=v.exemplars)
        )
        frames.append(f)
    jobs = pd.concat(frames, ignore_index=True).drop_duplicates()
    jobs = jobs.sort_values(["map_id", "exemplars", "selection", "n_traj", "n_ref", "player_id"], kind="stable")
    jobs["seed"] = int(seed)
    jobs["job_seed"] = [
        job_seed(seed, r.player_id, r.map_id, Variant(r.n_ref, r.n_traj, r.selection, r.exemplars))
        for r in jobs.itertuples()
    ]
    return jobs.reset_index(drop=True)


def plan_digest(jobs: pd.DataFrame, extra: dict) -> str:
    """12 hex digits naming a plan and what it runs with (the model, the rollout settings)."""
    h = hashlib.sha256(jobs[JOB_COLUMNS].to_csv(index=False).encode())
    h.update(repr(sorted(extra.items())).encode())
    return h.hexdigest()[:12]


def elite_players(cache: PlayCache, share: float = 0.05, min_plays: int = 6) -> np.ndarray:
    """Player indices of the top ``share`` by mean score over their train plays (those with ≥ ``min_plays``)."""
    train = cache.plays_of("train")
    counts = np.bincount(cache.player[train], minlength=len(cache.player_ids))
    sums = np.bincount(cache.player[train], weights=cache.score[train], minlength=len(cache.player_ids))
    eligible = np.flatnonzero(counts >= min_plays)
    if not len(eligible):
        return eligible
    mean = sums[eligible] / counts[eligible]
    k = max(1, int(round(share * len(eligible))))
    return eligible[np.argsort(-mean, kind="stable")[:k]]


def map_profile(objects: ObjectTable) -> np.ndarray:
    """(M, 2) what a map asks of the hands, per map of the object table, standardised over the maps: log notes
    per second (over the span from first to last note) and log peak notes per second (the most notes in any
    ``PEAK_WINDOW_S`` window). Read from the map files' notes alone (never a play or a score), so a target
    map's profile says nothing of how anyone played it; the ``similar`` exemplar choice ranks maps by it."""
    notes = objects.notes
    out = np.zeros((objects.n_maps, 2))
    for m in range(objects.n_maps):
        t = notes.time[notes.off[m] : notes.off[m + 1]]
        if not len(t):
            continue
        span = max(float(t[-1] - t[0]), PEAK_WINDOW_S)
        peak = int((np.searchsorted(t, t + PEAK_WINDOW_S, side="left") - np.arange(len(t))).max())
        out[m] = np.log([len(t) / span, peak / PEAK_WINDOW_S])
    return (out - out.mean(0)) / np.maximum(out.std(0), 1e-9)


class JobMaker:
    """Turns job rows into rollout Jobs: the map, the player's height, exemplars drawn for the job's seed.

    Exemplars are segments of distinct plays of the row's player on maps other than the target map, from the
    cache's train and ref plays (a held-out player has only ref plays there, a training player train plays).
    Under skill-matched selection the exemplar plays also give the job its rank (``skill``). Rows flagged
    ``similar`` take the plays on the maps nearest the target by :func:`map_profile` instead of a random draw.
    """

    def __init__(
        self, cache: PlayCache, model: PlayerModel, beatmap: Callable[[str], object], heights: dict[str, float]
    ):
        self.cache, self.heights, self._load = cache, heights, beatmap
        self.sampler = ItemSampler(cache, model.cfg, "train", ("train", "ref"))
        self.player_index = {p: i for i, p in enumerate(cache.player_ids)}
        self.map_index = {m: i for i, m in enumerate(cache.map_ids)}
        self._maps: dict[str, object] = {}
        self._profile: np.ndarray | None = None  # map_profile, made on the first similar job

    def skill(self, plays: np.ndarray) -> float:
        """The mean within-map percentile (0–1, ties counted half) of the exemplar ``plays``' scores among all
        train and ref plays of their maps (``ItemSampler.play_percentile``): the rank a skill-matched rollout
        keeps among its candidates. It reads only the exemplar plays, never the target map, so it knows of the
        player what the exemplars show; with none it is the population's median, 0.5."""
        if not len(plays):
            return 0.5
        return float(np.mean(self.sampler.play_percentile[np.asarray(plays, np.int64)]))

    def beatmap(self, map_id: str):
        if map_id not in self._maps:
            self._maps[map_id] = self._load(map_id)
        return self._maps[map_id]

    def exemplars(
        self, player_id: str, map_id: str, n_ref: int, rng: np.random.Generator, choice: str = "random"
    ) -> tuple[Exemplars, np.ndarray]:
        """Up to ``n_ref`` exemplars (and the plays they come from) for ``player_id`` on target ``map_id``:
        ``choice`` random draws the plays uniformly from the pool; similar takes those nearest the target
        (:meth:`nearest`)."""
        p = self.player_index.get(player_id)
        pool = self.sampler.player_pool(p, self.map_index.get(map_id, -1)) if p is not None else np.zeros(0, np.int64)
        k = int(min(n_ref, len(pool)))
        if not k:
            plays = np.zeros(0, np.int64)
        elif choice == "similar":
            plays = np.sort(self.nearest(pool, map_id, k, rng))
        elif choice == "random":
            plays = np.sort(rng.choice(pool, size=k, replace=False))
        else:
            raise ValueError(f"exemplar choice must be random or similar, not {choice!r}")
        start = (rng.random(k) * self.sampler.n_starts[plays]).astype(np.int64)
        return self.exemplars_at(plays, start), plays

    def exemplars_at(self, plays: np.ndarray, start: np.ndarray) -> Exemplars:
        """The exemplar tensors of the cache ``plays`` cut at segment ``start`` (none: an empty game state)."""
        items = Items(plays.astype(np.int64), start)
        hist, chunk = self.sampler.motion(items)
        game = self.sampler.game(items) if len(plays) else GameState.from_arrays(_empty_game(self.sampler))
        return Exemplars(torch.from_numpy(hist), torch.from_numpy(chunk), game)

    def nearest(self, pool: np.ndarray, map_id: str, k: int, rng: np.random.Generator) -> np.ndarray:
        """The ``k`` plays of ``pool`` whose maps lie nearest ``map_id`` by :func:`map_profile` (Euclidean),
        ties broken by a draw of ``rng``; a target the cache has no objects of falls back to the random draw."""
        m = self.map_index.get(map_id)
        if m is None:
            return rng.choice(pool, size=k, replace=False)
        if self._profile is None:
            self._profile = map_profile(self.cache.objects)
        dist = np.linalg.norm(self._profile[self.cache.map[pool]] - self._profile[m], axis=1)
        order = np.lexsort((rng.random(len(pool)), dist))  # by distance, then the draw
        return pool[order[:k]]

    def job(self, row) -> tuple[Job, int]:
        """(Job, exemplars used) of a plan row."""
        if row.player_id not in self.heights:
            raise ModelError(f"player {row.player_id!r} has no height in the play source", field="player_id")
        ex, plays = self.row_exemplars(row)
        rank = self.skill(plays) if row.selection == "skill" else 1.0
        return Job(self.beatmap(row.map_id), float(self.heights[row.player_id]), ex, int(row.job_seed), rank), len(
            plays
        )

    def row_exemplars(self, row) -> tuple[Exemplars, np.ndarray]:
        """A plan row's exemplars and their plays, drawn for the row's job seed (random, or ``similar``)."""
        rng = np.random.default_rng([int(row.job_seed) % (2**63), EXEMPLAR_STREAM])
        choice = "similar" if row.exemplars == SIMILAR else "random"
        return self.exemplars(row.player_id, row.map_id, int(row.n_ref), rng, choice)


def _empty_game(sampler: ItemSampler) -> dict:
    return gather(sampler.cache.objects, np.zeros(0, np.int64), np.zeros(0), sampler.cfg)


def shard_path(out_dir: Path, k: int) -> Path:
    return Path(out_dir) / f"shard-{k:05d}.npz"


def _write_shard(path: Path, rows: dict, rollouts: list, keep_trajectories: bool) -> None:
    arrays = {key: np.asarray(v) for key, v in rows.items()}
    if keep_trajectories:
        kf = [r.keyframes.astype(np.float32) for r in rollouts]
        arrays["kf_off"] = np.concatenate([[0], np.cumsum([len(x) for x in kf])]).astype(np.int64)
        arrays["keyframes"] = np.concatenate(kf) if kf else np.zeros((0, 27), np.float32)
        arrays["start"] = np.stack([r.start.astype(np.float32) for r in rollouts])
        arrays["reward"] = np.concatenate([r.rewards for r in rollouts]).astype(np.float32)
    write_npz_atomic(path, arrays)


@dataclass(frozen=True)
class ShardContext:
    """What every shard of a plan reads: the model, the job maker and the rollout settings (the executor's
    context: forked to local workers, put once in Ray's object store)."""

    model: PlayerModel
    maker: JobMaker
    out_dir: Path
    base: RolloutConfig
    device: str
    keep_trajectories: bool


def shard_job(ctx: ShardContext, job: tuple[int, pd.DataFrame]) -> int:
    """Roll out shard ``k`` of the plan (its job rows ``part``) unless its file exists; returns its job count."""
    k, part = job
    path = shard_path(ctx.out_dir, k)
    if not path.exists():
        _run_shard(ctx.model, part, ctx.maker, path, ctx.base, ctx.device, ctx.keep_trajectories)
    return len(part)


def run_plan(
    model: PlayerModel,
    jobs: pd.DataFrame,
    maker: JobMaker,
    out_dir: str | Path,
    *,
    base: RolloutConfig = RolloutConfig(),
    shard_size: int = 48,
    device="cpu",
    keep_trajectories: bool = True,
    progress: Callable[[int, int, float], None] | None = None,
    timings: dict | None = None,
    backend: Backend = Backend(),
) -> pd.DataFrame:
    """Roll out every job of ``jobs`` (a :func:`plan`) into shards under ``out_dir``; returns all rows.

    Shards already on disk are kept (resume). ``progress(done_jobs, total_jobs, seconds_this_run)`` after each
    shard. Jobs of one shard with different variants run as separate batches (their settings differ).
    ``backend`` (generator.executor): one process by default; local workers or Ray run one shard a job, and
    write the same shards (a job's rows depend on its seed only). ``timings``: see ``rollout_many`` (summed
    over the shards run now, in this process only).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n_shards = (len(jobs) + shard_size - 1) // shard_size
    parts = [(k, jobs.iloc[k * shard_size : (k + 1) * shard_size]) for k in range(n_shards)]
    t_start = time.perf_counter()
    done = sum(len(part) for k, part in parts if shard_path(out_dir, k).exists())
    todo = [(k, part) for k, part in parts if not shard_path(out_dir, k).exists()]
    if progress is not None and done:
        progress(done, len(jobs), 0.0)
    if backend.kind == "local" and backend.workers == 1:
        with one_torch_thread():  # as a worker runs a shard, so the rows are the workers' bits
            for k, part in todo:
                _run_shard(model, part, maker, shard_path(out_dir, k), base, device, keep_trajectories, timings)
                done += len(part)
                if progress is not None:
                    progress(done, len(jobs), time.perf_counter() - t_start)
    else:
        ctx = ShardContext(model, maker, out_dir, base, str(device), keep_trajectories)

        def finished(i: int, n: int) -> None:
            nonlocal done
            done += n
            if progress is not None:
                progress(done, len(jobs), time.perf_counter() - t_start)

        run_jobs(shard_job, ctx, todo, backend, on_done=finished)
        remove_leftovers(out_dir)  # no writer is live now: temporaries are a killed worker's
    return read_rows(out_dir, jobs, shard_size)


def _run_shard(
    model,
    part: pd.DataFrame,
    maker: JobMaker,
    path: Path,
    base: RolloutConfig,
    device,
    keep_trajectories: bool,
    timings: dict | None = None,
) -> None:
    made = [maker.job(r) for r in part.itertuples()]
    scores = np.zeros(len(part))
    results: list = [None] * len(part)
    keys = part[["n_ref", "n_traj", "selection", "exemplars"]].itertuples(index=False)
    groups: dict[Variant, list[int]] = {}
    for i, key in enumerate(keys):
        groups.setdefault(Variant(int(key[0]), int(key[1]), key[2], key[3]), []).append(i)
    for variant, idx in groups.items():
        out = rollout_many(model, [made[i][0] for i in idx], variant.config(base), device=device, timings=timings)
        for i, r in zip(idx, out):
            scores[i], results[i] = r.score, r
    rows = {
        "job": part.index.to_numpy(np.int64),
        "score": scores,
        "n_exemplars": np.array([m[1] for m in made], np.int64),
    }
    _write_shard(path, rows, results, keep_trajectories)


def read_rows(out_dir: str | Path, jobs: pd.DataFrame, shard_size: int) -> pd.DataFrame:
    """The finished rows (ROW_COLUMNS + n_exemplars) of the shards present, in plan order."""
    got = []
    for k in range((len(jobs) + shard_size - 1) // shard_size):
        path = shard_path(Path(out_dir), k)
        if path.exists():
            with np.load(path) as z:
                got.append(pd.DataFrame({"job": z["job"], "score": z["score"], "n_exemplars": z["n_exemplars"]}))
    if not got:
        return pd.DataFrame(columns=ROW_COLUMNS + ["n_exemplars"])
    res = pd.concat(got, ignore_index=True)
    rows = jobs.loc[res["job"].to_numpy(), JOB_COLUMNS].reset_index(drop=True)
    rows["score"] = res["score"].to_numpy()
    rows["n_exemplars"] = res["n_exemplars"].to_numpy()
    rows["source"] = "K"
    return rows[ROW_COLUMNS + ["n_exemplars"]]


def plan_record(jobs: pd.DataFrame, base: RolloutConfig, shard_size: int, model_identity: dict) -> dict:
    """What a run directory records about itself (checked on resume)."""
    extra = {
        "model": model_identity,
        "context_frames": base.context_frames,
        "lambdas": asdict(base.lambdas),
        "shard_size": int(shard_size),
    }
    return {"digest": plan_digest(jobs, {k: repr(v) for k, v in extra.items()}), "jobs": int(len(jobs)), **extra}
