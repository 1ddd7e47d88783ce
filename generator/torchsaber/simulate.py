"""TorchSaber's entry points: score 3-point motion on a map, many candidates at once.

``prepare_scene`` (scene.py) turns a Beatmap into per-object geometry once (per player height and jump
distance); ``run_scene`` judges poses (J, C, F, 3, 7) at frame times (J, F) with the one step
(:func:`generator.torchsaber.step.judge`) and adds the outcome tables (verdicts, cut times and distances,
hit times); ``simulate_batch`` / ``simulate`` wrap that into :class:`SimResult` objects. The map score is
the step's (its module notes: mean swing share over colour notes, chain links left out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from generator.beatmap.types import Beatmap
from generator.errors import SimulationError
from generator.replay import resample
from generator.replay.types import Recording
from generator.torchsaber import scoring
from generator.torchsaber.scene import Scene, default_device, prepare_scene
from generator.torchsaber.step import SimConfig, judge
from generator.torchsaber.types import OUTCOME_BAD, OUTCOME_GOOD, OUTCOME_MISS, SimResult


@dataclass
class BatchResult:
    """Batched outcomes, (J, C, ...) tensors on the scene's device."""

    outcome: torch.Tensor  # (J, C, N) long OUTCOME_*
    pre: torch.Tensor  # (J, C, N) float, 0 unless good
    post: torch.Tensor
    swing: torch.Tensor  # (J, C, N) share of the kind's swing points, 0 unless good
    cut_time: torch.Tensor  # (J, C, N) float64, NaN for misses
    cut_distance: torch.Tensor  # (J, C, N) float, NaN for misses
    bomb_hit: torch.Tensor  # (J, C, B) bool
    bomb_time: torch.Tensor  # (J, C, B) float64 (NaN if not hit)
    wall_hit: torch.Tensor  # (J, C, W) bool
    wall_time: torch.Tensor  # (J, C, W) float64 (NaN if not hit)
    wall_frames: torch.Tensor  # (J, C) long
    wall_bonus: torch.Tensor  # (J, C) float in [−1, 0]
    score: torch.Tensor  # (J, C) mean swing over counted colour notes
    cut_frame: torch.Tensor  # (J, C, N) long: frame on which the cut registers (−1 for misses)


@torch.inference_mode()
def run_scene(
    scene: Scene,
    poses: torch.Tensor,
    times: torch.Tensor,
    config: SimConfig | None = None,
    note_mask: torch.Tensor | None = None,
) -> BatchResult:
    """Score poses (J, C, F, 3, 7) at frame times (J, F) float64 on ``scene``: :func:`judge` and the
    outcome tables.

    ``note_mask`` (J, N) bool limits which colour notes count in each row's map score (the reward's
    window); all notes are still simulated.
    """
    times = torch.as_tensor(times, device=scene.device, dtype=torch.float64)
    v = judge(scene, poses, times, config, note_mask=note_mask, cut_points=True)
    c, F = v.contacts, times.shape[1]
    outcome = torch.where(~c.cut, OUTCOME_MISS, torch.where(v.good, OUTCOME_GOOD, OUTCOME_BAD))  # (J, C, N)
    cut_time = torch.where(c.cut, _time_in_sweep(times, c.frame, c.points.alpha), float("nan"))
    cut_distance = torch.where(c.cut, c.points.distance, float("nan"))
    jj = torch.arange(times.shape[0], device=scene.device).view(-1, 1, 1)
    b_time = torch.where(v.bomb_hit, times[jj, v.bomb_frame.clamp(max=F - 1)], float("nan"))
    cut_frame = torch.where(c.cut, c.frame, torch.full_like(c.frame, -1))
    w = v.walls
    return BatchResult(
        outcome,
        v.pre,
        v.post,
        v.swing,
        cut_time,
        cut_distance,
        v.bomb_hit,
        b_time,
        w.hit,
        w.hit_time,
        w.frames_inside,
        w.bonus,
        v.score,
        cut_frame,
    )


def _time_in_sweep(times: torch.Tensor, frame: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Song time (J, C, N) float64 a fraction ``alpha`` into the sweep ending at ``frame`` (J, C, N) of each
    row of ``times`` (J, F)."""
    jj = torch.arange(times.shape[0], device=times.device).view(-1, 1, 1)
    fr = frame.clamp(max=times.shape[1] - 1)
    t_prev, t_next = times[jj, (fr - 1).clamp(min=0)], times[jj, fr]
    return t_prev + alpha.double() * (t_next - t_prev)


def mirror_poses(poses: np.ndarray | torch.Tensor):
    """Reflect 3-point poses (..., 3, 7) across x = 0 and swap the hands (the player's left-handed twin).

    Scoring a left-handed recording's mirrored poses on the unmirrored map equals the game's
    left-handed mode (which mirrors the map instead), and keeps the outcome table in map order."""
    p = poses.clone() if torch.is_tensor(poses) else np.array(poses, copy=True)
    p[..., 0] = -p[..., 0]
    p[..., 4] = -p[..., 4]  # quaternion y
    p[..., 5] = -p[..., 5]  # quaternion z
    left = p[..., 1, :].clone() if torch.is_tensor(p) else p[..., 1, :].copy()
    p[..., 1, :] = p[..., 2, :]
    p[..., 2, :] = left
    return p


def to_results(scene: Scene, res: BatchResult, j: int = 0) -> list[SimResult]:
    """SimResult per candidate of row ``j`` (with the game score estimate). Each table is moved to numpy once for
    all candidates (a candidate's arrays are its rows) and the game scores come from one ``game_scores`` call."""

    def num(t: torch.Tensor, double: bool = False) -> np.ndarray:
        return (t[j].double() if double else t[j]).cpu().numpy()

    oc = num(res.outcome).astype(np.int64)
    pre, post, cd = num(res.pre, True), num(res.post, True), num(res.cut_distance, True)
    ct, bt, wt = num(res.cut_time), num(res.bomb_time), num(res.wall_time)
    order_time = np.where(np.isfinite(ct), ct, scene.beatmap.notes.time)
    gs = scoring.game_scores(
        oc,
        pre,
        post,
        np.nan_to_num(cd, nan=0.3),
        scene.kind,
        order_time,
        [b[np.isfinite(b)] for b in bt],
        [w[np.isfinite(w)] for w in wt],
    )
    swing, bomb_hit, wall_hit = num(res.swing, True), num(res.bomb_hit), num(res.wall_hit)
    cut_frame = num(res.cut_frame)
    wall_frames, score, wall_bonus = num(res.wall_frames), num(res.score), num(res.wall_bonus)
    return [
        SimResult(
            outcome=oc[c],
            pre=pre[c],
            post=post[c],
            swing=swing[c],
            cut_time=ct[c],
            cut_distance=cd[c],
            bomb_hit=bomb_hit[c],
            wall_hit=wall_hit[c],
            wall_frames=int(wall_frames[c]),
            score=float(score[c]),
            game_score_estimate=int(gs[c]),
            extra={"wall_bonus": float(wall_bonus[c]), "cut_frame": cut_frame[c]},
        )
        for c in range(oc.shape[0])
    ]


def simulate_batch(
    beatmap: Beatmap,
    poses,
    times,
    height: float,
    *,
    jump_distance: float | None = None,
    left_handed: bool = False,
    device=None,
    config: SimConfig | None = None,
) -> list[SimResult]:
    """Score C candidates' poses (C, F, 3, 7) sharing frame times (F,) on one map; one SimResult each."""
    dev = torch.device(device) if device is not None else default_device()
    p = torch.as_tensor(np.asarray(poses) if not torch.is_tensor(poses) else poses, dtype=torch.float32)
    if p.dim() == 3:
        p = p.unsqueeze(0)
    if p.dim() != 4:
        raise SimulationError(f"poses must be (C, F, 3, 7), got {tuple(p.shape)}", field="poses")
    if left_handed:
        p = mirror_poses(p)
    t = torch.as_tensor(
        np.asarray(times, dtype=np.float64) if not torch.is_tensor(times) else times, dtype=torch.float64
    )
    if t.dim() != 1:
        raise SimulationError(f"times must be (F,), got {tuple(t.shape)}", field="times")
    scene = prepare_scene(beatmap, height, jump_distance, dev)
    res = run_scene(scene, p.unsqueeze(0).to(dev), t.unsqueeze(0).to(dev), config)
    return to_results(scene, res)


def simulate_heights(beatmap: Beatmap, poses, times, heights, *, device=None) -> list[SimResult]:
    """SimResults (one per play, in order) of C plays (C, F, 3, 7) of ``beatmap`` by players of ``heights`` (C,):
    :func:`simulate_batch` once per distinct height (it scores candidates of one height at once), at the map's
    jump distance."""
    heights = np.asarray(heights, dtype=np.float64)
    out: list = [None] * len(heights)
    for h in np.unique(heights):
        idx = np.nonzero(heights == h)[0]
        res = simulate_batch(
            beatmap, poses[idx], times, float(h), jump_distance=float(beatmap.jump_distance), device=device
        )
        for i, r in zip(idx, res):
            out[i] = r
    return out


def simulate(beatmap: Beatmap, recording: Recording, *, device=None, config: SimConfig | None = None) -> SimResult:
    """Score one recording on its map (the recording's own frames unless ``config.rate`` is set).

    The recorded jump distance (``metadata['jump_distance']``, BSOR ``info.jumpDistance``) places the
    notes when present, else the map's; the recorded height sets the grid offset; left-handed
    recordings are mirrored."""
    cfg = config or SimConfig()
    rec = recording
    if cfg.rate:
        rec = resample(rec, float(cfg.rate))
    if len(beatmap.notes) == 0 and len(beatmap.bombs) == 0 and len(beatmap.walls) == 0:
        raise SimulationError("the map has no notes, bombs or walls to simulate", file=beatmap.source)
    jd = rec.metadata.get("jump_distance") if rec.metadata else None
    try:
        jd = float(jd) if jd is not None else None
    except (TypeError, ValueError):
        jd = None
    height = float(rec.height) if rec.height is not None and math.isfinite(rec.height) else float("nan")
    poses = np.asarray(rec.poses, dtype=np.float32)
    if poses.ndim != 3 or poses.shape[1:] != (3, 7):
        raise SimulationError(f"poses must be (F, 3, 7), got {poses.shape}", file=rec.source or None, field="poses")
    try:
        res = simulate_batch(
            beatmap,
            poses[None],
            rec.times,
            height,
            jump_distance=jd,
            left_handed=bool(rec.left_handed),
            device=device,
            config=cfg,
        )[0]
    except SimulationError as e:
        if e.file is None and rec.source:
            raise SimulationError(e.problem, file=rec.source, field=e.field, hint=e.hint) from None
        raise
    extra = dict(res.extra)
    extra.update(
        {
            "recorded_score": rec.recorded_score,
            "frames": int(rec.n_frames),
            "rate": float(rec.rate),
            "jump_distance": jd if jd is not None else float(beatmap.jump_distance),
            "height": height,
        }
    )
    return SimResult(**{**res.__dict__, "extra": extra})
