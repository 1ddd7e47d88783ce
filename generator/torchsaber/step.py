"""TorchSaber's one judgement step: poses on a scene → contacts, verdicts, ratings, swing score, bombs, walls.

:func:`judge` is the rule both the full simulation (``simulate.run_scene``, which adds the outcome
tables) and the candidate reward (``reward.window_reward``) apply, so the two cannot drift apart. It is
pure: everything it reads is in its arguments.

Map score: the mean per-note swing score over the counted colour notes, where a note's swing is its
share of the swing points its kind can earn — ``0.7·pre + 0.3·post`` for normal notes, ``0.7·pre + 0.3``
for arc heads (the game grants their post rating), ``pre`` for chain heads (no post rating) — and 0 for
bad cuts and misses. Chain links (fixed 20 points, no swing) are judged but left out of the mean.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from generator.errors import SimulationError
from generator.torchsaber import rating
from generator.torchsaber.cuts import Contacts, CutConfig, bomb_contacts, good_cuts, note_contacts
from generator.torchsaber.saber import aos, blades_aos, saber_blades
from generator.torchsaber.scene import Scene
from generator.torchsaber.walls import WallContacts, wall_contacts


@dataclass(frozen=True)
class SimConfig:
    """Everything tunable about a simulation (defaults: the game, as calibrated on the shared replays)."""

    cut: CutConfig = field(default_factory=CutConfig)
    wall_margin: float = 0.5  # m: the wall bonus saturates this far from a wall
    rate: float | None = None  # resample the recording to this rate first (None: its own frames)


@dataclass(frozen=True)
class Verdicts:
    """One judgement of C candidates' poses on J time rows: per note (J, C, N), per bomb (J, C, B), totals (J, C)."""

    contacts: Contacts  # first contacts (with CutPoints when judged with cut_points=True)
    good: torch.Tensor  # (J, C, N) bool: good cuts
    pre: torch.Tensor  # (J, C, N) before-cut rating in [0, 1], 0 unless good
    post: torch.Tensor  # (J, C, N) after-cut rating, 0 unless good
    swing: torch.Tensor  # (J, C, N) share of the kind's swing points, 0 unless good
    score: torch.Tensor  # (J, C) mean swing over the counted notes (0 when none counts)
    bomb_hit: torch.Tensor  # (J, C, B) bool: touched by a blade
    bomb_frame: torch.Tensor  # (J, C, B) long: frame of the first touch
    bombs: torch.Tensor  # (J, C) float: counted bombs hit
    walls: WallContacts  # the head against the walls, on the frames after the context


@torch.inference_mode()
def judge(
    scene: Scene,
    poses: torch.Tensor,
    times: torch.Tensor,
    config: SimConfig | None = None,
    *,
    note_mask: torch.Tensor | None = None,
    bomb_mask: torch.Tensor | None = None,
    context_frames: int = 0,
    cut_points: bool = False,
) -> Verdicts:
    """Judge poses (J, C, F, 3, 7) at frame times (J, F) float64 on ``scene`` with the game's rules (row j at
    row j's height in a scene of several heights, :func:`generator.torchsaber.scene.stack_rows`).

    ``note_mask`` (J, N) / ``bomb_mask`` (J, B) bool: which colour notes count in each row's ``score`` and
    which bombs in its ``bombs`` (default all); every object is judged either way.
    ``context_frames`` k: the first k frames of each row are motion already committed. They feed the
    contacts and the rating walks (a back-swing there raises the before-cut rating of a cut after them),
    while the walls are judged on frames k… only; which notes and bombs count is the masks' choice.
    ``cut_points``: also find where each cut is (``contacts.points``), which only outcome tables need."""
    cfg = config or SimConfig()
    poses = torch.as_tensor(poses, device=scene.device, dtype=torch.float32)
    times = torch.as_tensor(times, device=scene.device, dtype=torch.float64)
    _check_poses(poses, times)
    check_scene_rows(scene, poses.shape[0])
    k = check_context_frames(context_frames, times.shape[1])
    hs, ts, hd = saber_blades(poses)  # (3, 2, J, C, F), head (3, J, C, F)
    c = note_contacts(
        scene.notes, scene.colour, scene.dot, hs, ts, hd, times, cfg.cut, cut_points=cut_points, components_first=True
    )
    good = good_cuts(c, cfg.cut)  # (J, C, N)
    pre, post = _rate(hs, ts, hd, times, c, scene.colour, good)
    swing = note_swing(scene.swing_coef, pre, post, good)
    head = aos(hd)  # (J, C, F, 3) view
    b_hit, b_frame = bomb_contacts(scene.bombs, blades_aos(hs), blades_aos(ts), head, times, cfg.cut)
    walls = wall_contacts(scene.walls, head[:, :, k:] if k else head, times[:, k:] if k else times, cfg.wall_margin)
    all_bombs = torch.ones(len(scene.bombs), dtype=torch.bool, device=scene.device)
    return Verdicts(
        c,
        good,
        pre,
        post,
        swing,
        masked_mean(swing, _counted(scene.scoring_note, note_mask)),
        b_hit,
        b_frame,
        (b_hit & _counted(all_bombs, bomb_mask)).sum(-1).float(),
        walls,
    )


def _counted(base: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """The counted objects, (1 or J, 1, M) bool: ``base`` (M,) and, if given, the rows' ``mask`` (J, M)."""
    out = base.view(1, 1, -1)
    if mask is not None:
        mask = torch.as_tensor(mask, device=base.device)
        out = out & mask.reshape(mask.shape[0], 1, out.shape[-1])
    return out


def masked_mean(x: torch.Tensor, counted: torch.Tensor) -> torch.Tensor:
    """Mean (J, C) of ``x`` (J, C, M) over the ``counted`` objects (bool, broadcastable); 0 where none counts."""
    n = counted.sum(-1)
    return torch.where(n > 0, (x * counted).sum(-1) / n.clamp(min=1), torch.zeros(x.shape[:2], device=x.device))


def note_swing(coef: torch.Tensor, pre: torch.Tensor, post: torch.Tensor, good: torch.Tensor) -> torch.Tensor:
    """Each note's share (J, C, N) of the swing points its kind can earn, 0 unless ``good``;
    ``coef`` = Scene.swing_coef."""
    a, b, c = coef.to(pre.dtype)
    return torch.where(good, a * pre + b * post + c, 0.0)


def check_scene_rows(scene: Scene, rows: int) -> None:
    """A scene of several heights (``scene.stack_rows``) has one height per time row: ``rows`` of them."""
    if scene.rows is not None and scene.rows != rows:
        raise SimulationError(f"a scene of {scene.rows} rows' heights judges {scene.rows} time rows, not {rows}")


def check_context_frames(k: int, frames: int) -> int:
    """``k`` as an int, if it leaves at least one of ``frames`` frames after the context."""
    if not 0 <= int(k) < frames:
        raise SimulationError(f"context_frames must be in [0, {frames}), got {k}", field="context_frames")
    return int(k)


def _check_poses(poses: torch.Tensor, times: torch.Tensor) -> None:
    if poses.dim() != 5 or poses.shape[-2:] != (3, 7):
        raise SimulationError(f"poses must be (J, C, F, 3, 7), got {tuple(poses.shape)}", field="poses")
    if times.dim() != 2 or times.shape[0] != poses.shape[0] or times.shape[1] != poses.shape[2]:
        raise SimulationError(
            f"times must be (J, F) = {(poses.shape[0], poses.shape[2])}, got {tuple(times.shape)}", field="times"
        )
    if poses.shape[2] < 2:
        raise SimulationError("need at least 2 frames", field="poses")
    # one reduction instead of an elementwise pass: any NaN/±inf makes the sum non-finite (finite poses
    # would need |values| ~1e34 to overflow it)
    if not torch.isfinite(poses.sum()):
        raise SimulationError(
            "poses contain NaN or infinite values",
            field="poses",
            hint="drop or interpolate the broken frames before simulating",
        )
    if not torch.isfinite(times).all() or (times[:, 1:] < times[:, :-1]).any():
        raise SimulationError(
            "frame times must be finite and non-decreasing",
            field="times",
            hint="resample the recording (generator.replay.resample)",
        )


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

    frame = by_saber(contacts.frame).clamp(min=1)  # (2B, K)
    centre = by_saber(contacts.centre)  # (2B, K, 3)
    # head at the cut frames, rows (saber, job, candidate)
    hd = head.reshape(3, 1, B, F).expand(3, 2, B, F).reshape(3, 2 * B, F)
    hd = torch.gather(hd, 2, frame.unsqueeze(0).expand(3, -1, -1))
    t_rows = times[0] if J == 1 else times.repeat_interleave(C, dim=0).repeat(2, 1)  # (F,) or (2B, F)
    fwd = rating.note_forward_towards_head(centre, hd.movedim(0, -1)).movedim(-1, 0)
    tab = rating.frame_table(hilt.reshape(3, 2 * B, F), tip.reshape(3, 2 * B, F), t_rows, components_first=True)
    window = tab.window()  # frames a 0.4 s walk visits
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
        order[s * K : s * K + len(idx)] = idx
        back[idx] = s * K + np.arange(len(idx))
    return order, back, K
