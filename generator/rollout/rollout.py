"""Autoregressive rollouts of the player model over whole maps, TorchSaber picking the best candidate per chunk.

Many jobs (a player on a map each) step together: at chunk c every unfinished job's game state is gathered
in one call, the game encoder runs once over all of them, ``n_traj`` candidate chunks per job are drawn from
its code logits (Gumbel-max, each job from its own generator so a job's draws do not depend on its batch) and
decoded in one call. Candidates become 60 Hz frames with ``interpolate.chunk_frames`` (the path the output uses
too) and are scored with ``torchsaber.window_reward`` — r_TS − λ_bomb·r_bomb + λ_obs·r_obs, λ = 10 as the
paper — with the last ``context_frames`` committed frames in front (the before-cut rating walks up to 0.4 s
back); the jobs of one map share one reward call, whatever their heights (each row judged on its own height's
scene: ``torchsaber.scene.stack_rows``). Each job keeps its best candidate (or,
under skill-matched selection, the one at its rank among them: ``Job.rank``) and continues from it. The chosen
trajectory is rescored by ``simulate_batch`` for the job's score, its whole verdict kept (``Rollout.result``).

A job's style tokens are computed once, from its exemplars alone, before the first chunk.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch

from generator.beatmap.types import Beatmap
from generator.model.batch import GameState
from generator.model.ccm import PlayerModel, gumbel_max, gumbel_noise, scatter_style
from generator.model.gamestate import gather, object_table
from generator.replay.normalise import TARGET_HEIGHT, denormalise_poses
from generator.torchsaber import Lambdas, prepare_scene, simulate_batch, window_reward
from generator.torchsaber.scene import stack_rows
from generator.torchsaber.types import SimResult

from .interpolate import chunk_frames, keyframe_poses

RATE = 60.0
SEED_STREAM = 15  # the rollout's stream in a job's SeedSequence (other streams: exemplar draws)


@dataclass(frozen=True)
class RolloutConfig:
    n_traj: int = 32  # candidates per chunk (paper: 32)
    argmax: bool = False  # the most likely code per channel instead of sampling (one candidate)
    context_frames: int = 24  # committed frames before each scored window (0.4 s)
    lambdas: Lambdas = field(default_factory=lambda: Lambdas(bomb=10.0, obstacle=10.0))

    @property
    def candidates(self) -> int:
        return 1 if self.argmax else int(self.n_traj)


@dataclass(frozen=True)
class Exemplars:
    """A player's style exemplars in raw keyframe features: history (E, H, 27), chunk (E, T, 27), game state."""

    history: torch.Tensor
    chunk: torch.Tensor
    game: GameState

    @property
    def count(self) -> int:
        return int(self.history.shape[0])


@dataclass(frozen=True)
class Job:
    """One rollout: ``beatmap`` played by a player of ``height`` (m) in the style of ``exemplars``.

    ``rank`` is where among its candidates, ordered by window reward, the job keeps one each chunk: 1 the best
    (the paper's TorchSaber selection), q < 1 the candidate at quantile q (skill-matched selection: see
    ``generator.rollout.grid.JobMaker.skill``)."""

    beatmap: Beatmap
    height: float
    exemplars: Exemplars
    seed: int = 0
    rank: float = 1.0

    def __post_init__(self):
        if not 0.0 <= self.rank <= 1.0:
            raise ValueError(f"a job's rank must lie in [0, 1], not {self.rank!r}")


@dataclass(frozen=True)
class Rollout:
    times: np.ndarray  # (F,) song seconds, frames 0, 1/60, …
    poses: np.ndarray  # (F, 3, 7) in the game's frame for the player's height
    keyframes: np.ndarray  # (K, 27) chosen keyframe features (normalised frame)
    start: np.ndarray  # (27,) the pose held before the song (keyframe −1); keyframes → poses from it
    rewards: np.ndarray  # (n_chunks,) window reward of the chosen candidate
    score: float  # TorchSaber's score of the whole trajectory (simulate)
    scored: np.ndarray | None  # (n_chunks, k + T·stride, 3, 7) the windows as scored (keep_windows only)
    result: SimResult | None = None  # TorchSaber's whole verdict of the trajectory (per note, bombs, walls)


def _frame(poses_norm: np.ndarray, height: float) -> np.ndarray:
    """Normalised-frame poses → the game's frame for a player of ``height`` standing at the centre."""
    return denormalise_poses(poses_norm, {"y_scale": TARGET_HEIGHT / float(height), "x_offset": 0.0, "z_offset": 0.0})


def _start_features(model: PlayerModel, ex: Exemplars) -> np.ndarray:
    """(27,) the pose the player holds before the song: the exemplars' first keyframe, averaged (else the
    training mean)."""
    if ex.count:
        return ex.history[:, 0].mean(0).numpy()
    return model.feat_mean.detach().cpu().numpy()


def n_chunks(model: PlayerModel, beatmap: Beatmap) -> int:
    """Chunks a rollout of ``beatmap`` takes: until half a second after the song ends."""
    return int(np.ceil((beatmap.song_duration + 0.5) * RATE / (model.cfg.chunk * model.cfg.stride)))


def job_generator(seed: int, device) -> torch.Generator:
    g = torch.Generator(device=device)
    g.manual_seed(int(np.random.SeedSequence([int(seed), SEED_STREAM]).generate_state(1)[0]))
    return g


class _State:
    """One job's committed motion while it rolls out."""

    def __init__(self, model: PlayerModel, job: Job, context: int):
        H = model.cfg.history
        self.start = _start_features(model, job.exemplars)
        self.hist = np.repeat(self.start[None], H, 0)  # (H, 27)
        self.prev = keyframe_poses(self.start[None])[0]  # (3, 7) at frame −stride
        self.lead = max(context, 1)
        self.committed = [np.repeat(self.prev[None], self.lead, 0)]  # frames up to −stride
        self.tail = self.committed[0]  # the last ≥ k committed frames
        self.keyframes, self.rewards, self.windows = [], [], []
        self.n_chunks = n_chunks(model, job.beatmap)

    def commit(
        self, feats: np.ndarray, cand: np.ndarray, new: np.ndarray, window: np.ndarray | None, reward: float, H: int
    ) -> None:
        self.committed.append(new)
        self.tail = np.concatenate([self.tail, new])[-max(len(new), self.lead) :]
        self.hist, self.prev = feats[-H:], cand[-1]
        self.keyframes.append(feats)
        self.rewards.append(reward)
        if window is not None:
            self.windows.append(window)


def _style_slots(model: PlayerModel, jobs: list[Job], device) -> tuple[torch.Tensor, torch.Tensor]:
    """Each job's style slots (J, max_ref, d) and mask (J, max_ref), each job's exemplars encoded alone."""
    slots, masks = [], []
    for job in jobs:
        ex = job.exemplars
        tokens = model.style(ex.history.to(device), ex.chunk.to(device), ex.game.to(device))
        s, m = scatter_style(
            tokens,
            torch.zeros(ex.count, dtype=torch.int64, device=device),
            torch.tensor([ex.count], device=device),
            1,
            model.cfg.max_ref,
        )
        slots.append(s)
        masks.append(m)
    return torch.cat(slots), torch.cat(masks)


def _candidates(
    model: PlayerModel, logits: torch.Tensor, history: torch.Tensor, style, gens: list, cfg: RolloutConfig
) -> torch.Tensor:
    """Decoded candidate chunks (A, n, T, 27) of A jobs; job a's Gumbel draws come from ``gens[a]`` only."""
    A, n = logits.shape[0], cfg.candidates
    if cfg.argmax:
        codes = gumbel_max(logits, argmax=True)[:, None]  # (A, 1, C, D)
    else:
        noise = torch.stack([gumbel_noise(logits[a].expand(n, *logits.shape[1:]), gens[a]) for a in range(A)])
        codes = gumbel_max(logits[:, None] + noise, argmax=True)  # (A, n, C, D)
    hist_n = history.repeat_interleave(n, dim=0)
    style_n = tuple(x.repeat_interleave(n, dim=0) for x in style)
    chunk = model.decode(codes.flatten(0, 1), hist_n, style_n)  # (A·n, T, 27)
    return chunk.view(A, n, *chunk.shape[1:])


@torch.inference_mode()
def rollout_many(
    model: PlayerModel,
    jobs: list[Job],
    cfg: RolloutConfig = RolloutConfig(),
    device="cpu",
    keep_windows: bool = False,
    on_step: Callable[[int, int], None] | None = None,
    timings: dict | None = None,
) -> list[Rollout]:
    """Roll out every job together (see the module docstring); results in job order.

    ``on_step(chunk, active_jobs)`` is called after each chunk step (progress). ``keep_windows`` keeps every
    scored window (context + chosen chunk) in the result, for tests of the scoring path. ``timings``, when
    given, accumulates seconds under "model" (style, game encoder, decode), "torchsaber" (window rewards and
    the final simulate), "steps" (chunk steps × jobs) and "candidates" (candidate chunks scored).
    """
    if not jobs:
        return []
    mc = model.cfg
    T, S, H, k = mc.chunk, mc.stride, mc.history, int(cfg.context_frames)
    table, map_row = _object_tables(jobs)
    scenes: dict[tuple, object] = {}  # (map row, height) and (map row, heights): see _scene
    states = [_State(model, j, k) for j in jobs]
    gens = [job_generator(j.seed, device) for j in jobs]
    clock = _Clock(timings)
    with clock("model"):
        style_all = _style_slots(model, jobs, device)
    for c in range(max(s.n_chunks for s in states)):
        act = np.array([i for i, s in enumerate(states) if s.n_chunks > c])
        t0 = c * T * S / RATE
        maps, row_of = np.unique(map_row[act], return_inverse=True)  # a map's game state, gathered once for its jobs
        game = GameState.from_arrays(gather(table, maps, np.full(len(maps), t0), mc))
        game = game.index(torch.from_numpy(row_of.reshape(-1))).to(device)
        history = torch.from_numpy(np.stack([states[i].hist for i in act]).astype(np.float32)).to(device)
        ix = torch.from_numpy(act).to(device)
        style = (style_all[0][ix], style_all[1][ix])
        with clock("model"):
            logits = model.game_encoder(model.normalise(history), game, style)  # (A, C, D)
            feats = _candidates(model, logits, history, style, [gens[i] for i in act], cfg).cpu().numpy()
        cand = keyframe_poses(feats)  # (A, n, T, 3, 7)
        prev = np.stack([states[i].prev for i in act])[:, None, None]  # (A, 1, 1, 3, 7)
        new = chunk_frames(prev, cand, S)  # (A, n, T·S, 3, 7)
        first = c * T * S - (S - 1) - k
        times = (first + np.arange(k + T * S)) / RATE  # (k + T·S,)
        groups: dict[int, list[int]] = {}
        for a, i in enumerate(act):
            groups.setdefault(int(map_row[i]), []).append(a)
        for m, rows in groups.items():
            row_jobs = [jobs[act[a]] for a in rows]
            scene, heights = _scene(scenes, m, row_jobs, device), [j.height for j in row_jobs]
            tails = [states[act[a]].tail for a in rows]
            window, r = _window_rewards(scene, heights, tails, new[rows], times, k, cfg, clock)
            for g_, a in enumerate(rows):
                keep = pick(r[g_], jobs[act[a]].rank)
                states[act[a]].commit(
                    feats[a, keep],
                    cand[a, keep],
                    new[a, keep],
                    window[g_, keep] if keep_windows else None,
                    float(r[g_, keep]),
                    H,
                )
        clock.count(len(act), len(act) * cfg.candidates)
        if on_step is not None:
            on_step(c, len(act))
    with clock("torchsaber"):
        return _finish(model, jobs, states, device)


def _object_tables(jobs: list[Job]):
    """One object table over the jobs' distinct beatmaps (by object) and each job's row in it."""
    table_row: dict[int, int] = {}  # beatmap object → table row
    for j in jobs:
        table_row.setdefault(id(j.beatmap), len(table_row))
    table = object_table(list({id(j.beatmap): j.beatmap for j in jobs}.values()))
    return table, np.array([table_row[id(j.beatmap)] for j in jobs])


def _scene(cache: dict, m: int, jobs: list[Job], device):
    """The TorchSaber scene of map row ``m`` whose row g is ``jobs[g]``'s height (``stack_rows``: one reward
    call for every height), prepared once per (map, height) and stacked once per (map, heights) in ``cache``."""
    heights = tuple(float(j.height) for j in jobs)
    if (m, heights) not in cache:
        for h in set(heights):
            if (m, h) not in cache:
                cache[(m, h)] = prepare_scene(jobs[0].beatmap, h, device=device)
        cache[(m, heights)] = (
            stack_rows([cache[(m, h)] for h in heights]) if len(set(heights)) > 1 else cache[(m, heights[0])]
        )
    return cache[(m, heights)]


def _window_rewards(scene, heights, tails, new: np.ndarray, times: np.ndarray, k: int, cfg, clock):
    """Each candidate chunk of the G jobs of one map after its job's last ``k`` frames, in the world frame of
    its player's height (``heights[g]``, row g of ``scene``), and TorchSaber's window reward of each, every
    height in one call: ((G, n, k + T·S, 3, 7), (G, n))."""
    ctx = np.stack([tail[len(tail) - k :] for tail in tails])  # (G, k, 3, 7)
    ctx = np.broadcast_to(ctx[:, None], (len(tails), new.shape[1], k, 3, 7))
    norm = np.concatenate([ctx, new], 2)  # (G, n, k + T·S, 3, 7) normalised frame
    window = np.stack([_frame(w, h) for w, h in zip(norm, heights)])
    with clock("torchsaber"):
        r = (
            window_reward(
                scene,
                torch.from_numpy(window),
                torch.from_numpy(np.tile(times, (len(tails), 1))),
                cfg.lambdas,
                context_frames=k,
            )
            .cpu()
            .numpy()
        )  # (G, n)
    return window, r


def pick(rewards: np.ndarray, rank: float) -> int:
    """The candidate kept: the best (first of equals) at rank 1, else the one at quantile ``rank`` of the
    candidates ordered by reward (stable, so equal rewards keep their draw order)."""
    if rank >= 1.0:
        return int(np.argmax(rewards))
    order = np.argsort(rewards, kind="stable")
    return int(order[int(round(rank * (len(rewards) - 1)))])


class _Clock:
    """Seconds per part of a rollout, added into a caller's dict (nothing when it is None)."""

    def __init__(self, into: dict | None):
        self.into = into

    @contextmanager
    def __call__(self, part: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            if self.into is not None:
                self.into[part] = self.into.get(part, 0.0) + time.perf_counter() - t0

    def count(self, steps: int, candidates: int) -> None:
        if self.into is not None:
            self.into["steps"] = self.into.get("steps", 0) + steps
            self.into["candidates"] = self.into.get("candidates", 0) + candidates


def _finish(model: PlayerModel, jobs: list[Job], states: list[_State], device) -> list[Rollout]:
    """Emitted trajectories (from frame 0) and TorchSaber's verdict of each, jobs of one map and height together."""
    S = model.cfg.stride
    poses = [_frame(np.concatenate(s.committed)[s.lead + S - 1 :], j.height) for j, s in zip(jobs, states)]
    results: list = [None] * len(jobs)
    groups: dict[tuple[int, float], list[int]] = {}
    for i, j in enumerate(jobs):
        groups.setdefault((id(j.beatmap), float(j.height)), []).append(i)
    for (_, h), rows in groups.items():
        bm = jobs[rows[0]].beatmap
        times = np.arange(len(poses[rows[0]])) / RATE
        res = simulate_batch(
            bm, np.stack([poses[i] for i in rows]), times, h, jump_distance=float(bm.jump_distance), device=device
        )
        for i, r in zip(rows, res):
            results[i] = r
    return [
        Rollout(
            times=np.arange(len(p)) / RATE,
            poses=p,
            keyframes=np.concatenate(s.keyframes),
            start=s.start,
            rewards=np.array(s.rewards),
            score=float(res.score),
            scored=np.stack(s.windows) if s.windows else None,
            result=res,
        )
        for p, s, res in zip(poses, states, results)
    ]


def emitted_poses(start: np.ndarray, keyframes: np.ndarray, chunk: int, stride: int, height: float) -> np.ndarray:
    """The 60 Hz trajectory (F, 3, 7) a rollout emitted, remade from its start pose (27,) and chosen keyframes
    (K, 27) by the same interpolation path (what ``psp generate`` keeps in its shards)."""
    prev = keyframe_poses(np.asarray(start, np.float64)[None])[0]
    parts = []
    for c in range(len(keyframes) // chunk):
        cand = keyframe_poses(np.asarray(keyframes[c * chunk : (c + 1) * chunk]))
        parts.append(chunk_frames(prev, cand, stride))
        prev = cand[-1]
    return _frame(np.concatenate(parts)[stride - 1 :], height)


def rollout(
    model: PlayerModel,
    beatmap: Beatmap,
    height: float,
    exemplars: Exemplars,
    cfg: RolloutConfig = RolloutConfig(),
    seed: int = 0,
    device="cpu",
    keep_windows: bool = True,
) -> Rollout:
    """One job alone (see :func:`rollout_many`); keeps its scored windows by default."""
    return rollout_many(model, [Job(beatmap, float(height), exemplars, int(seed))], cfg, device, keep_windows)[0]
