"""Autoregressive rollout of the player model over a whole map, TorchSaber picking the best candidate per chunk.

One job (one player on one map) at a time. Each step samples ``n_traj`` candidate chunks from the game encoder's
codes, turns them into 60 Hz frames with ``interpolate.chunk_frames`` (the path the output uses too), scores
each window with ``torchsaber.window_reward`` — r_TS − λ_bomb·r_bomb + λ_obs·r_obs, λ = 10 as the paper — with
the last ``context_frames`` committed frames in front (the before-cut rating walks up to 0.4 s back), keeps
the best and continues from it. Stepping many jobs together is the next step of the rollout issue.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from generator.beatmap.types import Beatmap
from generator.model.batch import Batch, GameState
from generator.model.ccm import PlayerModel
from generator.model.gamestate import gather, object_table
from generator.replay.normalise import TARGET_HEIGHT, denormalise_poses
from generator.torchsaber import Lambdas, prepare_scene, simulate_batch, window_reward

from .interpolate import chunk_frames, keyframe_poses

RATE = 60.0


@dataclass(frozen=True)
class RolloutConfig:
    n_traj: int = 32                 # candidates per chunk (paper: 32)
    argmax: bool = False             # the most likely code per channel instead of sampling
    context_frames: int = 24         # committed frames before each scored window (0.4 s)
    lambdas: Lambdas = field(default_factory=lambda: Lambdas(bomb=10.0, obstacle=10.0))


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
class Rollout:
    times: np.ndarray          # (F,) song seconds, frames 0, 1/60, …
    poses: np.ndarray          # (F, 3, 7) in the game's frame for the player's height
    keyframes: np.ndarray      # (K, 27) chosen keyframe features (normalised frame)
    rewards: np.ndarray        # (n_chunks,) window reward of the chosen candidate
    score: float               # TorchSaber's score of the whole trajectory (simulate)
    scored: np.ndarray         # (n_chunks, k + T·stride, 3, 7) the windows as scored (context + chosen chunk)


def _frame(poses_norm: np.ndarray, height: float) -> np.ndarray:
    """Normalised-frame poses → the game's frame for a player of ``height`` standing at the centre."""
    return denormalise_poses(poses_norm, {"y_scale": TARGET_HEIGHT / float(height), "x_offset": 0.0, "z_offset": 0.0})


def _start_features(model: PlayerModel, ex: Exemplars) -> torch.Tensor:
    """(27,) the pose the player holds before the song: the exemplars' first keyframe, averaged (else the
    training mean)."""
    if ex.count:
        return ex.history[:, 0].mean(0)
    return model.feat_mean.detach().cpu()


@torch.no_grad()
def rollout(model: PlayerModel, beatmap: Beatmap, height: float, exemplars: Exemplars,
            cfg: RolloutConfig = RolloutConfig(), seed: int = 0, device="cpu") -> Rollout:
    """Play ``beatmap`` as the exemplars' player (see the module docstring)."""
    mc = model.cfg
    T, S, H, k = mc.chunk, mc.stride, mc.history, int(cfg.context_frames)
    table = object_table([beatmap])
    scene = prepare_scene(beatmap, float(height), device=device)
    n_chunks = int(np.ceil((beatmap.song_duration + 0.5) * RATE / (T * S)))
    g = torch.Generator(device=device)
    g.manual_seed(int(np.random.SeedSequence([int(seed), 15]).generate_state(1)[0]))
    start = _start_features(model, exemplars).numpy()
    hist = np.repeat(start[None], H, 0)                                  # (H, 27)
    prev = keyframe_poses(start[None])[0]                                # (3, 7) at frame −stride
    lead = max(k, 1)
    committed = np.repeat(prev[None], lead, 0)                           # (lead, 3, 7) frames up to −stride
    E = exemplars.count
    chosen_kf, rewards, scored = [], [], []
    for c in range(n_chunks):
        t0 = c * T * S / RATE
        game = GameState.from_arrays(gather(table, np.zeros(1, np.int64), np.array([t0]), mc))
        batch = Batch(history=torch.from_numpy(hist[None].astype(np.float32)), game=game,
                      ex_history=exemplars.history, ex_chunk=exemplars.chunk, ex_game=exemplars.game,
                      ex_item=torch.zeros(E, dtype=torch.int64), n_ref=torch.tensor([E])).to(device)
        feats = model.sample(batch, cfg.n_traj, generator=g, argmax=cfg.argmax)[0].cpu().numpy()  # (n, T, 27)
        cand = keyframe_poses(feats)                                     # (n, T, 3, 7)
        new = chunk_frames(prev, cand, S)                                # (n, T·S, 3, 7) frames 64c−3 … 64c+60
        ctx = np.broadcast_to(committed[-k:] if k else committed[:0], (cfg.n_traj, k, 3, 7))
        window = _frame(np.concatenate([ctx, new], 1), height)           # (n, k + T·S, 3, 7)
        first = c * T * S - (S - 1) - k
        times = (first + np.arange(k + T * S)) / RATE                    # (k + T·S,)
        r = window_reward(scene, torch.from_numpy(window[None]), torch.from_numpy(times[None]), cfg.lambdas,
                          context_frames=k)[0].cpu().numpy()             # (n,)
        best = int(np.argmax(r))
        scored.append(window[best])
        committed = np.concatenate([committed, new[best]])
        hist = feats[best, -H:]
        prev = cand[best, -1]
        chosen_kf.append(feats[best])
        rewards.append(float(r[best]))
    frames = committed[lead + S - 1:]                                    # from frame 0 on
    poses = _frame(frames, height)
    times = np.arange(len(poses)) / RATE
    res = simulate_batch(beatmap, poses[None], times, float(height), jump_distance=float(beatmap.jump_distance),
                         device=device)[0]
    return Rollout(times=times, poses=poses, keyframes=np.concatenate(chosen_kf), rewards=np.array(rewards),
                   score=float(res.score), scored=np.stack(scored))
