"""TorchSaber's entry points: score 3-point motion on a map, many candidates at once.

``prepare_scene`` turns a Beatmap into per-object geometry once (per player height and jump distance);
``run_scene`` scores poses (J, C, F, 3, 7) at frame times (J, F) and returns batched tensors;
``simulate_batch`` / ``simulate`` wrap that into :class:`SimResult` objects.

Map score (the paper's TorchSaber score): the mean per-note swing score over colour notes, where a
note's swing is its share of the swing points its kind can earn — ``0.7·pre + 0.3·post`` for normal
notes, ``0.7·pre + 0.3`` for arc heads (the game grants their post rating), ``pre`` for chain heads
(no post rating) — and 0 for bad cuts and misses. Chain links (fixed 20 points, no swing) are
simulated and counted in the outcomes and the game score estimate, but left out of the mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from generator.beatmap.types import KIND_ARC_HEAD, KIND_CHAIN_HEAD, KIND_CHAIN_LINK, Beatmap
from generator.errors import SimulationError
from generator.replay.types import Recording
from generator.torchsaber import rating, scoring
from generator.torchsaber.cuts import CutConfig, bomb_contacts, note_contacts
from generator.torchsaber.placement import (WallBoxes, Tracks, bomb_tracks, note_tracks, wall_boxes)
from generator.torchsaber.saber import aos, blades_aos, saber_blades
from generator.torchsaber.types import OUTCOME_BAD, OUTCOME_GOOD, OUTCOME_MISS, SimResult
from generator.torchsaber.walls import wall_contacts


@dataclass(frozen=True)
class SimConfig:
    """Everything tunable about a simulation (defaults: the game, as calibrated on the shared replays)."""

    cut: CutConfig = field(default_factory=CutConfig)
    wall_margin: float = 0.5      # m: the wall bonus saturates this far from a wall
    rate: float | None = None     # resample the recording to this rate first (None: its own frames)


def default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


@dataclass(frozen=True)
class Scene:
    """A map's objects ready to simulate for one player height and jump distance, on one device."""

    beatmap: Beatmap
    height: float
    notes: Tracks
    colour: torch.Tensor      # (N,) long
    dot: torch.Tensor         # (N,) bool: takes any swing direction (dots, chain links)
    kind: np.ndarray          # (N,) int64 KIND_*
    scoring_note: torch.Tensor  # (N,) bool: counted in the map score (not chain links)
    bombs: Tracks
    walls: WallBoxes
    device: torch.device
    swing_coef: torch.Tensor  # (3, N) a, b, c: a note's swing share is a·pre + b·post + c (note_swing)
    time_sorted: bool = True  # notes and bombs in time order (the Beatmap contract; windows slice them)


def prepare_scene(beatmap: Beatmap, height: float, jump_distance: float | None = None, device=None) -> Scene:
    """Per-object geometry of ``beatmap`` (computed once per map × player)."""
    dev = torch.device(device) if device is not None else default_device()
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise SimulationError("CUDA was requested but is not available", field="device", hint="use device='cpu'")
    n = beatmap.notes
    kind = np.asarray(n.kind, dtype=np.int64)
    return Scene(
        beatmap=beatmap, height=float(height),
        notes=note_tracks(beatmap, height, jump_distance, dev),
        colour=torch.as_tensor(np.asarray(n.color, dtype=np.int64).clip(0, 1), device=dev),
        # dots, unknown directions and chain links (the game scores a link cut by the right saber in
        # any direction) take any swing direction
        dot=torch.as_tensor((np.asarray(n.direction) == 8) | (np.asarray(n.direction) < 0)
                            | (np.asarray(n.direction) > 8) | (kind == KIND_CHAIN_LINK), device=dev),
        kind=kind,
        scoring_note=torch.as_tensor(kind != KIND_CHAIN_LINK, device=dev),
        bombs=bomb_tracks(beatmap, height, jump_distance, dev),
        walls=wall_boxes(beatmap, height, dev),
        device=dev,
        swing_coef=torch.as_tensor(swing_coefficients(kind), dtype=torch.float32, device=dev),
        time_sorted=bool(np.all(np.diff(np.asarray(n.time, np.float64)) >= 0)
                         and np.all(np.diff(np.asarray(beatmap.bombs.time, np.float64)) >= 0)))


@dataclass
class BatchResult:
    """Batched outcomes, (J, C, ...) tensors on the scene's device."""

    outcome: torch.Tensor       # (J, C, N) long OUTCOME_*
    pre: torch.Tensor           # (J, C, N) float, 0 unless good
    post: torch.Tensor
    swing: torch.Tensor         # (J, C, N) share of the kind's swing points, 0 unless good
    cut_time: torch.Tensor      # (J, C, N) float64, NaN for misses
    cut_distance: torch.Tensor  # (J, C, N) float, NaN for misses
    bomb_hit: torch.Tensor      # (J, C, B) bool
    bomb_time: torch.Tensor     # (J, C, B) float64 (NaN if not hit)
    wall_hit: torch.Tensor      # (J, C, W) bool
    wall_time: torch.Tensor     # (J, C, W) float64 (NaN if not hit)
    wall_frames: torch.Tensor   # (J, C) long
    wall_bonus: torch.Tensor    # (J, C) float in [−1, 0]
    score: torch.Tensor         # (J, C) mean swing over counted colour notes
    cut_frame: torch.Tensor     # (J, C, N) long: frame on which the cut registers (−1 for misses)


def _check_poses(poses: torch.Tensor, times: torch.Tensor) -> None:
    if poses.dim() != 5 or poses.shape[-2:] != (3, 7):
        raise SimulationError(f"poses must be (J, C, F, 3, 7), got {tuple(poses.shape)}", field="poses")
    if times.dim() != 2 or times.shape[0] != poses.shape[0] or times.shape[1] != poses.shape[2]:
        raise SimulationError(f"times must be (J, F) = {(poses.shape[0], poses.shape[2])}, got {tuple(times.shape)}",
                              field="times")
    if poses.shape[2] < 2:
        raise SimulationError("need at least 2 frames", field="poses")
    # one reduction instead of an elementwise pass: any NaN/±inf makes the sum non-finite (finite poses
    # would need |values| ~1e34 to overflow it)
    if not torch.isfinite(poses.sum()):
        raise SimulationError("poses contain NaN or infinite values", field="poses",
                              hint="drop or interpolate the broken frames before simulating")
    if not torch.isfinite(times).all() or (times[:, 1:] < times[:, :-1]).any():
        raise SimulationError("frame times must be finite and non-decreasing", field="times",
                              hint="resample the recording (generator.replay.resample)")


def _rate(hilt, tip, head, times, contacts, colour, good):
    """Before/after-cut ratings (J, C, N) of the good cuts with the game's rules (rating.py).

    ``hilt``/``tip`` (3, 2, J, C, F) and ``head`` (3, J, C, F) components first (saber_blades). Both
    sabers go through one call: rows (saber, job, candidate), columns the notes of that saber's colour
    (padded to the longer list and masked)."""
    J, C, F = hilt.shape[2:]
    N = colour.shape[0]
    if N == 0 or not bool(good.any()):
        pre = torch.zeros(J, C, N, dtype=hilt.dtype, device=hilt.device)
        return pre, torch.zeros_like(pre)
    B = J * C
    order, back, K = _saber_columns(colour.cpu().numpy())
    order, back = torch.as_tensor(order, device=hilt.device), torch.as_tensor(back, device=hilt.device)

    def by_saber(x):  # (J, C, N, ...) → (2B, K, ...): each saber's notes on its rows
        x = x.reshape(B, N, *x.shape[3:]).index_select(1, order)
        return x.view(B, 2, K, *x.shape[2:]).transpose(0, 1).reshape(2 * B, K, *x.shape[2:])

    frame = by_saber(contacts.frame).clamp(min=1)                         # (2B, K)
    centre = by_saber(contacts.centre)                                    # (2B, K, 3)
    # head at the cut frames, rows (saber, job, candidate)
    hd = head.reshape(3, 1, B, F).expand(3, 2, B, F).reshape(3, 2 * B, F)
    hd = torch.gather(hd, 2, frame.unsqueeze(0).expand(3, -1, -1))
    t_rows = times[0] if J == 1 else times.repeat_interleave(C, dim=0).repeat(2, 1)  # (F,) or (2B, F)
    fwd = rating.note_forward_towards_head(centre, hd.movedim(0, -1)).movedim(-1, 0)
    tab = rating.frame_table(hilt.reshape(3, 2 * B, F), tip.reshape(3, 2 * B, F), t_rows, components_first=True)
    window = tab.window()                                                # frames a 0.4 s walk visits
    k, ch, ct, crossed = rating.crossing_on(tab, frame, centre.movedim(-1, 0), fwd, window)
    p_, q_ = rating.rate_on(tab, k, ch, ct, window, normal_frame=frame, crossed=crossed)

    def by_note(x):  # (2B, K) → (J, C, N), 0 unless good
        x = x.view(2, B, K).transpose(0, 1).reshape(B, 2 * K).index_select(1, back).view(J, C, N)
        return torch.where(good, x.to(hilt.dtype), 0.0)

    return by_note(p_), by_note(q_)


def _saber_columns(colour: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Where each note goes in the per-saber layout: ``order`` (2K,) the notes of colour 0 then of colour 1,
    each list padded to K with note 0 (rated, then dropped), and ``back`` (N,) each note's column in it."""
    sel = [np.flatnonzero(colour == s) for s in (0, 1)]
    K = max(len(sel[0]), len(sel[1]))
    order = np.zeros(2 * K, np.int64)
    back = np.empty(len(colour), np.int64)
    for s, idx in enumerate(sel):
        order[s * K:s * K + len(idx)] = idx
        back[idx] = s * K + np.arange(len(idx))
    return order, back, K


def swing_coefficients(kind: np.ndarray) -> np.ndarray:
    """(3, N) a, b, c with each note's share of its kind's swing points = a·pre + b·post + c (module
    notes): normal notes 0.7, 0.3, 0; arc heads 0.7, 0, 0.3; chain heads 1, 0, 0; chain links 0, 0, 1."""
    k = np.asarray(kind)
    link, head, arc = k == KIND_CHAIN_LINK, k == KIND_CHAIN_HEAD, k == KIND_ARC_HEAD
    return np.stack([np.where(link, 0.0, np.where(head, 1.0, 0.7)),
                     np.where(link | head | arc, 0.0, 0.3),
                     np.where(link, 1.0, np.where(arc, 0.3, 0.0))])


def note_swing(coef: torch.Tensor, pre: torch.Tensor, post: torch.Tensor, good: torch.Tensor) -> torch.Tensor:
    """Each note's share (J, C, N) of the swing points its kind can earn, 0 unless ``good``;
    ``coef`` = Scene.swing_coef."""
    a, b, c = coef.to(pre.dtype)
    return torch.where(good, a * pre + b * post + c, 0.0)


@torch.inference_mode()
def run_scene(scene: Scene, poses: torch.Tensor, times: torch.Tensor, config: SimConfig | None = None,
              note_mask: torch.Tensor | None = None) -> BatchResult:
    """Score poses (J, C, F, 3, 7) at frame times (J, F) float64 on ``scene``.

    ``note_mask`` (J, N) bool limits which colour notes count in each row's map score (the reward's
    window); all notes are still simulated.
    """
    cfg = config or SimConfig()
    dev = scene.device
    poses = torch.as_tensor(poses, device=dev, dtype=torch.float32)
    times = torch.as_tensor(times, device=dev, dtype=torch.float64)
    _check_poses(poses, times)
    J, C, F = poses.shape[:3]
    hs, ts, hd = saber_blades(poses)                          # (3, 2, J, C, F), head (3, J, C, F)
    hilt, tip, head = blades_aos(hs), blades_aos(ts), aos(hd)   # (J, C, F, 2, 3) views
    c = note_contacts(scene.notes, scene.colour, scene.dot, hs, ts, hd, times, cfg.cut, components_first=True)
    good = c.right & (c.dir_dev <= cfg.cut.direction_tolerance) & (c.speed >= cfg.cut.min_speed)
    outcome = torch.where(~c.cut, torch.full_like(c.frame, OUTCOME_MISS),
                          torch.where(good, torch.full_like(c.frame, OUTCOME_GOOD), torch.full_like(c.frame, OUTCOME_BAD)))
    pre, post = _rate(hs, ts, hd, times, c, scene.colour, good)
    swing = note_swing(scene.swing_coef, pre, post, good)
    jj = torch.arange(J, device=dev).view(J, 1, 1)
    fr = c.frame.clamp(max=F - 1)
    t_prev = times[jj, (fr - 1).clamp(min=0)]
    t_next = times[jj, fr]
    cut_time = t_prev + c.alpha.double() * (t_next - t_prev)
    nan64 = torch.full_like(cut_time, float("nan"))
    cut_time = torch.where(c.cut, cut_time, nan64)
    cut_distance = torch.where(c.cut, c.distance, torch.full_like(c.distance, float("nan")))
    b_hit, b_frame = bomb_contacts(scene.bombs, hilt, tip, head, times, cfg.cut)
    jb = torch.arange(J, device=dev).view(J, 1, 1)
    b_time = torch.where(b_hit, times[jb, b_frame.clamp(max=F - 1)], torch.full(b_hit.shape, float("nan"),
                                                                                dtype=torch.float64, device=dev))
    wc = wall_contacts(scene.walls, head, times, cfg.wall_margin)
    counted = scene.scoring_note.view(1, 1, -1).expand(J, C, -1)
    if note_mask is not None:
        counted = counted & torch.as_tensor(note_mask, device=dev).view(J, 1, -1)
    n = counted.sum(-1)
    score = torch.where(n > 0, (swing * counted).sum(-1) / n.clamp(min=1), torch.zeros(J, C, device=dev))
    cut_frame = torch.where(c.cut, c.frame, torch.full_like(c.frame, -1))
    return BatchResult(outcome, pre, post, swing, cut_time, cut_distance, b_hit, b_time,
                       wc.hit, wc.hit_time, wc.frames_inside, wc.bonus, score, cut_frame)


def mirror_poses(poses: np.ndarray | torch.Tensor):
    """Reflect 3-point poses (..., 3, 7) across x = 0 and swap the hands (the player's left-handed twin).

    Scoring a left-handed recording's mirrored poses on the unmirrored map equals the game's
    left-handed mode (which mirrors the map instead), and keeps the outcome table in map order."""
    p = poses.clone() if torch.is_tensor(poses) else np.array(poses, copy=True)
    p[..., 0] = -p[..., 0]
    p[..., 4] = -p[..., 4]          # quaternion y
    p[..., 5] = -p[..., 5]          # quaternion z
    left = p[..., 1, :].clone() if torch.is_tensor(p) else p[..., 1, :].copy()
    p[..., 1, :] = p[..., 2, :]
    p[..., 2, :] = left
    return p


def to_results(scene: Scene, res: BatchResult, j: int = 0) -> list[SimResult]:
    """SimResult per candidate of row ``j`` (with the game score estimate)."""
    out = []
    kind = scene.kind
    note_time = scene.beatmap.notes.time
    for c in range(res.outcome.shape[1]):
        oc = res.outcome[j, c].cpu().numpy().astype(np.int64)
        pre = res.pre[j, c].double().cpu().numpy()
        post = res.post[j, c].double().cpu().numpy()
        ct = res.cut_time[j, c].cpu().numpy()
        cd = res.cut_distance[j, c].double().cpu().numpy()
        bt = res.bomb_time[j, c].cpu().numpy()
        wt = res.wall_time[j, c].cpu().numpy()
        order_time = np.where(np.isfinite(ct), ct, note_time)
        gs = scoring.game_score(oc, pre, post, np.nan_to_num(cd, nan=0.3), kind, order_time,
                                bt[np.isfinite(bt)], wt[np.isfinite(wt)])
        out.append(SimResult(
            outcome=oc, pre=pre, post=post, swing=res.swing[j, c].double().cpu().numpy(), cut_time=ct,
            cut_distance=cd, bomb_hit=res.bomb_hit[j, c].cpu().numpy(), wall_hit=res.wall_hit[j, c].cpu().numpy(),
            wall_frames=int(res.wall_frames[j, c]), score=float(res.score[j, c]), game_score_estimate=int(gs),
            extra={"wall_bonus": float(res.wall_bonus[j, c]), "cut_frame": res.cut_frame[j, c].cpu().numpy()}))
    return out


def simulate_batch(beatmap: Beatmap, poses, times, height: float, *, jump_distance: float | None = None,
                   left_handed: bool = False, device=None, config: SimConfig | None = None) -> list[SimResult]:
    """Score C candidates' poses (C, F, 3, 7) sharing frame times (F,) on one map; one SimResult each."""
    dev = torch.device(device) if device is not None else default_device()
    p = torch.as_tensor(np.asarray(poses) if not torch.is_tensor(poses) else poses, dtype=torch.float32)
    if p.dim() == 3:
        p = p.unsqueeze(0)
    if p.dim() != 4:
        raise SimulationError(f"poses must be (C, F, 3, 7), got {tuple(p.shape)}", field="poses")
    if left_handed:
        p = mirror_poses(p)
    t = torch.as_tensor(np.asarray(times, dtype=np.float64) if not torch.is_tensor(times) else times,
                        dtype=torch.float64)
    if t.dim() != 1:
        raise SimulationError(f"times must be (F,), got {tuple(t.shape)}", field="times")
    scene = prepare_scene(beatmap, height, jump_distance, dev)
    res = run_scene(scene, p.unsqueeze(0).to(dev), t.unsqueeze(0).to(dev), config)
    return to_results(scene, res)


def simulate(beatmap: Beatmap, recording: Recording, *, device=None, config: SimConfig | None = None) -> SimResult:
    """Score one recording on its map (the recording's own frames unless ``config.rate`` is set).

    The recorded jump distance (``metadata['jump_distance']``, BSOR ``info.jumpDistance``) places the
    notes when present, else the map's; the recorded height sets the grid offset; left-handed
    recordings are mirrored."""
    cfg = config or SimConfig()
    rec = recording
    if cfg.rate:
        from generator.replay import resample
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
        res = simulate_batch(beatmap, poses[None], rec.times, height, jump_distance=jd,
                             left_handed=bool(rec.left_handed), device=device, config=cfg)[0]
    except SimulationError as e:
        if e.file is None and rec.source:
            raise SimulationError(e.problem, file=rec.source, field=e.field, hint=e.hint) from None
        raise
    extra = dict(res.extra)
    extra.update({"recorded_score": rec.recorded_score, "frames": int(rec.n_frames), "rate": float(rec.rate),
                  "jump_distance": jd if jd is not None else float(beatmap.jump_distance), "height": height})
    return SimResult(**{**res.__dict__, "extra": extra})
