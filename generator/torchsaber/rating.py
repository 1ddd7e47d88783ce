"""The game's swing ratings: before-cut (70 points at 100°) and after-cut (30 points at 60°).

Reproduces Beat Saber's ``SaberMovementData`` / ``SaberSwingRatingCounter`` (decompiled game, as
documented by SimSaber and mirrored by BeatLeader's rating patches) as pure batched torch functions.

The game keeps, per saber and per frame, the blade (bottom = hilt, top = tip) and two derived values:

* ``segment_angle[f]`` = angle between the blade directions of frames f-1 and f (degrees);
* ``segment_normal[f]`` = cross(tip[f] - hilt[f], mid[f-1] - hilt[f]) with mid = (tip + hilt) / 2,
  the normal of the plane the blade swept between the two frames.

A good cut is first *registered* on the collision frame ``c`` (the note's ``eventTime`` in a BSOR replay);
the cut plane normal is ``segment_normal[c]``. From frame ``c`` on (``c`` itself included) the counter
watches the blade tip cross the *note plane* (through the note centre, normal = cut normal × note
forward). On the first frame ``k`` whose tip lies on the other side than on frame ``k-1``
(:func:`note_plane_crossing`), the blade at the cut is interpolated: hilt = mean of hilts k-1 and k,
tip = where the tip path k-1 → k meets the note plane. Then

* before = [angle(blade[k-1], cut blade) + Σ_j segment_angle[j]·w(j)] / 100°, walking j = k-1, k-2, …
  back while the last included frame is < 0.4 s older than frame k and the angle between
  ``segment_normal[j]`` and ``segment_normal[k]`` is ≤ 90° (w fades from 1 at 75° to 0 at 90°);
* after = [angle(cut blade, blade[k]) + Σ_f segment_angle[f]·w(f)] / 60°, walking f = k+1, k+2, …
  forward while time[f] − time[k] ≤ 0.4 s and the angle between ``segment_normal[f]`` and the cut normal
  ``segment_normal[c]`` is ≤ 90°.

Both are clamped to [0, 1] by the game; a crossed cut's counter stops on the frame after its after-cut
rating reaches 1. ``clamp=False`` returns the unclamped sums: the before-cut one matches the unclamped
value BeatLeader records to a median 0.0003; BeatLeader's unclamped after-cut value follows another stop
rule and is not reproduced (the clamped values, which score, agree). If the tip never crosses the note plane before
the counter stops (0.4 s after ``c`` or a frame whose normal deviates more than 90° from the cut normal — e.g. the
note was hit after the tip had already passed its centre), the game keeps before = the walk from ``c`` with the
full first segment ``segment_angle[c]``, and after = segment_angle[c] + the forward walk from c+1 (``crossed=False``).

The note plane's forward axis is the note's, which the game turns toward the player's head while the
note flies in (:func:`note_forward_towards_head`); using +z instead costs ~0.2 points of MAE.

How the simulator calls this (per saber, all good cuts at once)::

    out = rate_cuts(hilt, tip, times, collision_frame, note_center, head=head_at_collision,
                    lead_time=note_time - cut_time, half_jump_duration=beatmap.jump_duration / 2)
    pre, post = out["pre"], out["post"]          # (B, K) in [0, 1], the game's 70/30 ratings

or, with the crossing found elsewhere, :func:`swing_ratings` (pass ``normal_frame`` = collision frame
and ``crossed``). The simulator itself builds one :class:`FrameTable` of both sabers' blades (components
first) and calls :func:`crossing_on` and :func:`rate_on` on it. Rate on the frames the game saw (a
replay's native frames): on the shared replays,
native frames give MAE 0.00–0.005 points and r = 0.9999 (king-for-a-day), while the same recordings
resampled to 60 Hz give MAE 0.05–0.5 and r 0.65–0.88.

Validated note by note against the game's recorded ratings in real BSOR replays
(``tests/test_torchsaber_rating.py``, ``benchmarks/swing_rating.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from generator.torchsaber.saber import saber_segment
from generator.torchsaber.vec import angle, cross, dot

BEFORE_CUT_FULL_DEG = 100.0  # kBeforeCutAngleFor1Rating
AFTER_CUT_FULL_DEG = 60.0  # kAfterCutAngleFor1Rating
MAX_SWING_DURATION = 0.4  # kMaxBeforeCutSwingDuration = kMaxAfterCutSwingDuration (s)
NORMAL_TOLERANCE_DEG = 75.0  # kToleranceNormalAngleDiff: full weight below
NORMAL_MAX_DEG = 90.0  # kMaxNormalAngleDiff: the walk stops above
_TIME_EPS = 6e-9  # the game compares float32 0.4f = 0.4000000059604645
_MAX_CHUNK_ELEMS = 1 << 22  # bound on B·K·W gathered per chunk (memory stays ~100 MB)
_DEG = 180.0 / math.pi  # radians → degrees
_FIRST_WALK = 10  # frames walked first; cuts whose walk could go on are walked over the full window
_FIRST_CROSS = 4  # frames searched first for the note-plane crossing (usually found at 0–2)
_STAGED_MIN_ELEMS = 1 << 16  # crossing search: below this many (cut × frame) tests one pass over the full
# window is cheaper than two staged passes (a reward window's few cuts)


def angle_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle in degrees between vectors (..., 3); 0 when either is zero (as Unity's Vector3.Angle).

    atan2(|a×b|, a·b) instead of acos(dot) keeps small angles exact in float32."""
    return angle(a.movedim(-1, 0), b.movedim(-1, 0))


def _normal_angle(a: torch.Tensor, a2: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """:func:`generator.torchsaber.vec.angle` of segment normals (3, ...), their squared lengths ``a2``
    known, by |a×b|² = |a|²|b|² − (a·b)². That loses precision for small angles, but a normal angle only
    counts through the 90° stop and the 75°–90° fade, where it is exact to float rounding; zero
    normals still give 0°."""
    d = dot(a, b)
    sin2 = (a2 * dot(b, b) - d * d).clamp(min=0.0)
    return torch.atan2(sin2.sqrt(), d) * _DEG


def blade_segments(hilt: torch.Tensor, tip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The game's per-frame movement data: segment angle (B, F) in degrees and segment normal (B, F, 3).

    Frame 0 has no predecessor: angle 0 and a zero normal (which compares as 0° to anything, as in the
    game). Normals are left unnormalised; only their directions are ever used."""
    seg, nrm = _blade_segments(hilt.movedim(-1, 0), tip.movedim(-1, 0))
    return seg, nrm.movedim(0, -1)


def _blade_segments(hilt: torch.Tensor, tip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`blade_segments` of (3, ..., F) blades: angle (..., F), normal (3, ..., F)."""
    d = tip - hilt
    seg = torch.zeros(hilt.shape[1:], dtype=hilt.dtype, device=hilt.device)
    nrm = torch.zeros_like(hilt)
    if hilt.shape[-1] > 1:
        seg[..., 1:] = angle(d[..., :-1], d[..., 1:])
        mid_prev = 0.5 * (tip[..., :-1] + hilt[..., :-1])
        nrm[..., 1:] = cross(d[..., 1:], mid_prev - hilt[..., 1:])
    return seg, nrm


def _normal_weight(nd: torch.Tensor) -> torch.Tensor:
    """SaberSwingRating.NormalRating: 1 up to 75°, linear to 0 at 90°."""
    return 1.0 - ((nd - NORMAL_TOLERANCE_DEG) / (NORMAL_MAX_DEG - NORMAL_TOLERANCE_DEG)).clamp(0.0, 1.0)


# rows of a FrameTable: every per-frame value the walks read (components first)
_HILT, _DIR, _TIP, _NRM = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
_SEG, _NN, _NB, _NA = 12, 13, 14, 15
_WALKED = slice(9, 14)  # what the walks read at every frame they visit: normal, angle, |normal|²


@dataclass(frozen=True)
class FrameTable:
    """Per-frame data of B blade trajectories of F frames, one column per (trajectory, frame).

    Rows: hilt, blade direction, tip, segment normal (:func:`blade_segments`), segment angle, the
    normal's squared length, and the two 0.4 s limits as frame counts — ``nb``: how many frames back from
    frame k stay < 0.4 s older than k, ``na``: how many frames after k stay ≤ 0.4 s later. The walks
    gather columns (one index_select per set of frames) and compare frame offsets with the limits instead
    of gathering times."""

    x: torch.Tensor  # (16, B·F)
    B: int
    F: int

    def at(self, frames: torch.Tensor, rows: slice = slice(None)) -> torch.Tensor:
        """``rows`` of the table at ``frames`` (B, ...) long, frame indices in [0, F) of each trajectory:
        (n_rows, B, ...)."""
        base = torch.arange(0, self.B * self.F, self.F, device=frames.device).view(-1, *([1] * (frames.dim() - 1)))
        x = self.x[rows]
        return x.index_select(1, (frames + base).reshape(-1)).view(x.shape[0], *frames.shape)

    def pair_base(self, K: int) -> torch.Tensor:
        """(B·K,) first column of each trajectory, for a flat list of K cuts per trajectory."""
        return torch.arange(0, self.B * self.F, self.F, device=self.x.device).repeat_interleave(K)

    def window(self) -> int:
        """Frames a walk can visit each way: the longest 0.4 s reach back or ahead of any frame, + 2."""
        return int(self.x[_NB : _NA + 1].max()) + 2


def frame_table(
    hilt: torch.Tensor, tip: torch.Tensor, times: torch.Tensor, *, components_first: bool = False
) -> FrameTable:
    """The :class:`FrameTable` of blades ``hilt``/``tip`` (B, F, 3), or (3, B, F) with ``components_first``,
    at ``times`` (F,) or (B, F).

    The 0.4 s limits are found once per distinct time row (times shared by every trajectory are
    searched once): frame f is within the before-walk of k when t_f > t_k − 0.4 s, within the
    after-walk when t_f ≤ t_k + 0.4 s (the game's float32 0.4f, see ``_TIME_EPS``)."""
    h, p = (hilt, tip) if components_first else (hilt.movedim(-1, 0), tip.movedim(-1, 0))
    _, B, F = h.shape
    t = torch.as_tensor(times, device=h.device)
    t = t.double() if not torch.is_floating_point(t) else t
    if t.shape != (F,) and t.shape != (B, F):
        raise ValueError(f"times must be (F,) or (B, F) with F={F}, got {tuple(t.shape)}")
    tr = t.reshape(-1, F).contiguous()
    lim = MAX_SWING_DURATION + _TIME_EPS
    ar = torch.arange(F, device=t.device)
    nb = ar - torch.searchsorted(tr, tr - lim, right=True)  # frames k-1, k-2, ... allowed
    na = torch.searchsorted(tr, tr + lim, right=True) - 1 - ar  # frames k+1, k+2, ... allowed
    lims = torch.stack([nb, na]).to(h.dtype).expand(2, B, F)
    seg, nrm = _blade_segments(h, p)
    x = torch.cat([h, p - h, p, nrm, seg.unsqueeze(0), (nrm * nrm).sum(0, keepdim=True), lims])
    return FrameTable(x.reshape(x.shape[0], B * F), B, F)


def swing_ratings(
    hilt: torch.Tensor,
    tip: torch.Tensor,
    times: torch.Tensor,
    cut_frame: torch.Tensor,
    cut_hilt: torch.Tensor,
    cut_tip: torch.Tensor,
    *,
    normal_frame: torch.Tensor | None = None,
    crossed: torch.Tensor | None = None,
    clamp: bool = True,
    window: int | None = None,
    frames: FrameTable | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Before-cut and after-cut ratings (B, K) of K cuts per trajectory, the game's rules.

    Args:
        hilt, tip: (B, F, 3) blade of the cutting saber at every frame (tip = hilt + 1 m along local +z).
            Feed the frames the game would have seen (a replay's native frames); at 60 Hz resampled
            input the walk visits fewer, longer segments — same angles, slightly different fades/limits.
        times: (F,) or (B, F) seconds, non-decreasing.
        cut_frame: (B, K) long, ``k`` = the first frame after the tip crossed the note plane
            (:func:`note_plane_crossing`); must be ≥ 1. Entries < 0 mark padding (rated 0).
        cut_hilt, cut_tip: (B, K, 3) the blade at the crossing (hilt = mean of hilts k-1, k; tip on the
            note plane).
        normal_frame: (B, K) long, the collision frame ``c`` whose segment normal is the cut normal the
            after-cut walk compares against (the game registers the cut on frame c ≤ k). Default: cut_frame.
        crossed: (B, K) bool, False where the tip never crossed the note plane (then pass
            cut_frame = normal_frame = c; cut_hilt/cut_tip are ignored; the game's fallback applies).
            Default: all True.
        clamp: clamp to [0, 1] as the game scores (False: the unclamped sums, see the module notes).
        window: frames to walk each way; default: all frames within 0.4 s, + 2 (FrameTable.window).
        frames: :func:`frame_table` of (hilt, tip, times) when the caller already has it.

    Returns:
        (pre, post): (B, K) float in [0, 1] (or ≥ 0 unclamped); 0 where cut_frame < 0.
    """
    if hilt.shape != tip.shape or hilt.dim() != 3 or hilt.shape[-1] != 3:
        raise ValueError(f"hilt/tip must both be (B, F, 3), got {tuple(hilt.shape)} / {tuple(tip.shape)}")
    B, F, _ = hilt.shape
    dev, dt = hilt.device, hilt.dtype
    cut_frame = torch.as_tensor(cut_frame, device=dev).long()
    if cut_frame.dim() != 2 or cut_frame.shape[0] != B:
        raise ValueError(f"cut_frame must be (B, K) with B={B}, got {tuple(cut_frame.shape)}")
    K = cut_frame.shape[1]
    cut_hilt = torch.as_tensor(cut_hilt, device=dev, dtype=dt)
    cut_tip = torch.as_tensor(cut_tip, device=dev, dtype=dt)
    if cut_hilt.shape != (B, K, 3) or cut_tip.shape != (B, K, 3):
        raise ValueError(f"cut_hilt/cut_tip must be (B, K, 3) = {(B, K, 3)}")
    tab = frames if frames is not None else frame_table(hilt, tip, times)
    W = int(window) if window is not None else tab.window()
    return rate_on(
        tab,
        cut_frame,
        cut_hilt.movedim(-1, 0),
        cut_tip.movedim(-1, 0),
        W,
        normal_frame=normal_frame,
        crossed=crossed,
        clamp=clamp,
    )


def rate_on(
    tab: FrameTable,
    cut_frame: torch.Tensor,
    cut_hilt: torch.Tensor,
    cut_tip: torch.Tensor,
    window: int,
    *,
    normal_frame: torch.Tensor | None = None,
    crossed: torch.Tensor | None = None,
    clamp: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`swing_ratings` on a :class:`FrameTable`, the cut blades components first (3, B, K).

    Two stages: every cut is walked ``_FIRST_WALK`` frames each way first; only the cuts whose walks
    could still change their rating after that are walked again over the whole window. A walk is
    finished when its run broke (a normal past 90° or the 0.4 s limit), when a crossed cut's
    after-rating reached 1 (the counter stops), or — for clamped ratings — when its sum already reached
    the full 100° / 60° (the terms are ≥ 0, so more cannot change the clamped value)."""
    B, F = tab.B, tab.F
    dev = tab.x.device
    K = cut_frame.shape[1]
    valid = (cut_frame >= 1) & (cut_frame < F)
    k = cut_frame.clamp(1, max(F - 1, 1))
    c = k if normal_frame is None else torch.as_tensor(normal_frame, device=dev).long().clamp(0, F - 1)
    crossed = torch.ones_like(valid) if crossed is None else torch.as_tensor(crossed, device=dev).bool()
    # a flat list of (trajectory, cut) pairs: column base of the trajectory, cut and collision frames
    P = B * K
    base = tab.pair_base(K)
    kf, cf, crf, vf = k.reshape(P), c.reshape(P), crossed.reshape(P), valid.reshape(P)
    cut_d = (cut_tip - cut_hilt).reshape(3, P)
    W_full = int(window)
    W = min(W_full, _FIRST_WALK)
    pre, post, open_ = _walks(tab, base, kf, cf, crf, cut_d, W, clamp)
    if W < W_full:
        sel = (open_ & vf).nonzero().squeeze(1)
        if sel.numel():
            p2, q2, _ = _walks(tab, base[sel], kf[sel], cf[sel], crf[sel], cut_d[:, sel], W_full, clamp)
            pre, post = pre.index_copy(0, sel, p2), post.index_copy(0, sel, q2)
    pre, post = pre.view(B, K), post.view(B, K)
    if clamp:
        pre, post = pre.clamp(0.0, 1.0), post.clamp(0.0, 1.0)
    zero = torch.zeros((), dtype=pre.dtype, device=pre.device)
    return torch.where(valid, pre, zero), torch.where(valid, post, zero)


def _walks(tab: FrameTable, base, k, c, crossed, cut_d, W: int, clamp: bool):
    """Both rating walks of flat cuts (P,) over W frames each way: (pre, post, open) with open = the
    walk could still change the (clamped, with ``clamp``) rating past these W frames.

    ``base`` (P,) the trajectory's first column in ``tab``, ``k``/``c`` (P,) cut and collision frames,
    ``crossed`` (P,), ``cut_d`` (3, P) the blade at the crossing."""
    F, dt = tab.F, tab.x.dtype
    P = k.shape[0]
    pre = torch.zeros(P, dtype=dt, device=k.device)
    post, open_ = torch.zeros_like(pre), torch.zeros(P, dtype=torch.bool, device=k.device)
    offs = torch.arange(W, device=k.device)
    step = max(1, _MAX_CHUNK_ELEMS // max(1, 2 * W))
    for s in range(0, P, step):  # chunks bound memory only; each chunk is one batch
        sl = slice(s, s + step)
        bs, kk, cr = base[sl], k[sl], crossed[sl]
        at_k = tab.x.index_select(1, bs + kk)  # (16, p)
        d_prev = tab.x[_DIR].index_select(1, bs + kk - 1)
        n_c = tab.x[_NRM].index_select(1, bs + c[sl])
        # both walks at once, on axis 1: [0] before — the partial segment k-1 → cut, then the segments
        # ending at k-1, k-2, ... (game order), compared with the normal at k; [1] after — the partial
        # segment cut → k (the whole segment c-1 → c when not crossed), then k+1, ..., compared with the
        # cut normal (at c)
        first = torch.where(
            cr.unsqueeze(-1),
            angle(cut_d[:, sl].unsqueeze(-1), torch.stack([d_prev, at_k[_DIR]], -1)),
            at_k[_SEG].unsqueeze(-1),
        )  # (p, 2)
        ko = kk.unsqueeze(-1)
        fr = torch.stack([ko - 1 - offs, ko + 1 + offs], 1).clamp(0, F - 1)  # (p, 2, W)
        walk = tab.x[_WALKED].index_select(1, (fr + bs.view(-1, 1, 1)).reshape(-1)).view(5, -1, 2, W)
        ref = torch.stack([at_k[_NRM], n_c], -1).unsqueeze(-1)  # (3, p, 2, 1)
        nd = _normal_angle(walk[:3], walk[4], ref)
        # before-term j (frame k-1-j ≥ 1) is visited while the last included frame (k-j) is < 0.4 s older
        # than k; after-term i (frame k+1+i) while it is ≤ 0.4 s later than k (so also < F)
        last = torch.stack([torch.minimum(at_k[_NB], (kk - 2).to(dt)), at_k[_NA] - 1], -1).unsqueeze(-1)
        run = torch.cumprod(((nd <= NORMAL_MAX_DEG) & (offs <= last)).to(dt), dim=-1)
        terms = run * walk[3] * _normal_weight(nd)  # walk[3]: segment angles
        first_a, terms_a = first[:, 1], terms[:, 1]
        sum_b = first[:, 0] + terms[:, 0].sum(-1)
        # once a crossed cut's after-rating reaches 1 the counter finishes on the next frame
        before_i = first_a.unsqueeze(-1) + torch.cumsum(terms_a, -1) - terms_a
        live = (~cr).unsqueeze(-1) | (before_i < AFTER_CUT_FULL_DEG)
        pre[sl] = sum_b / BEFORE_CUT_FULL_DEG
        post[sl] = (first_a + (terms_a * live).sum(-1)) / AFTER_CUT_FULL_DEG
        # still walking after the last term: the run not broken and (after-walk) the counter not stopped;
        # with clamping also the sum short of full (a margin: a sum within rounding of it is walked again)
        sum_a = first_a + terms_a.sum(-1)
        more_a = sum_a < AFTER_CUT_FULL_DEG + 1e-3
        more_b = (sum_b < BEFORE_CUT_FULL_DEG + 1e-3) if clamp else torch.ones_like(more_a)
        if not clamp:
            more_a = more_a | ~cr
        open_[sl] = ((run[:, 0, -1] > 0) & more_b) | ((run[:, 1, -1] > 0) & more_a)
    return pre, post, open_


def note_forward_towards_head(
    note_center: torch.Tensor,
    head: torch.Tensor,
    *,
    lead_time=None,
    half_jump_duration: float | torch.Tensor | None = None,
) -> torch.Tensor:
    """Unit forward axis (..., 3) of a note at the cut (the note plane contains it).

    The game turns each note toward the player's head during the first half of its jump (NoteJump,
    ``rotateTowardsPlayer``): the rotation is blended from the plain orientation (forward +z) to a
    look-rotation along head → note (the head's height pulled 80 % of the way to the note's) with weight
    u = 2·(fraction of the jump done), reaching 1 at the note's time and frozen after it. Hence

        forward = normalize((1 − u)·ẑ + u·b),  u = clamp(1 − lead_time / half_jump_duration, 0, 1),

    with lead_time = note time − cut time (> 0: cut early). For a late cut (lead_time < 0) pass
    ``note_center``/``head`` at the note's time (where the rotation froze). Without lead_time, u = 1.
    Fitted on the shared BSOR replays: with this rule the recorded ratings are matched to MAE ≤ 0.005
    points (0.03 with u = 1, 0.2 with a fixed +z forward)."""
    h = head.clone()
    h[..., 1] = head[..., 1] + 0.8 * (note_center[..., 1] - head[..., 1])
    v = note_center - h
    b = v / torch.linalg.vector_norm(v, dim=-1, keepdim=True).clamp_min(1e-9)
    if lead_time is None or half_jump_duration is None:
        return b
    lead = torch.as_tensor(lead_time, dtype=b.dtype, device=b.device)
    u = (1.0 - lead / torch.as_tensor(half_jump_duration, dtype=b.dtype, device=b.device)).clamp(0.0, 1.0)
    z = torch.zeros_like(b)
    z[..., 2] = 1.0
    f = (1.0 - u).unsqueeze(-1) * z + u.unsqueeze(-1) * b
    return f / torch.linalg.vector_norm(f, dim=-1, keepdim=True).clamp_min(1e-9)


def note_plane_crossing(
    hilt: torch.Tensor,
    tip: torch.Tensor,
    times: torch.Tensor,
    collision_frame: torch.Tensor,
    note_center: torch.Tensor,
    note_forward: torch.Tensor,
    *,
    window: int | None = None,
    frames: FrameTable | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Where the game interpolates the blade at a good cut: the first frame after the tip crossed the note plane.

    Args:
        hilt, tip: (B, F, 3) cutting saber; times (F,) or (B, F).
        collision_frame: (B, K) long, frame c on which the cut was registered (≥ 1).
        note_center: (B, K, 3) the note centre at the cut; note_forward: (B, K, 3) its forward axis
            (:func:`note_forward_towards_head`, or +z).
        frames: :func:`frame_table` of (hilt, tip, times) when the caller already has it.
    Returns:
        cut_frame (B, K) long, cut_hilt (B, K, 3), cut_tip (B, K, 3), crossed (B, K) bool — exactly the
        inputs :func:`swing_ratings` takes (with ``normal_frame=collision_frame``). Where the tip never
        crosses before the counter stops, cut_frame = c, the cut blade = the blade at c, crossed = False.
    """
    B, F, _ = hilt.shape
    c = torch.as_tensor(collision_frame, device=hilt.device).long()
    if c.dim() != 2 or c.shape[0] != B or note_center.shape != (*c.shape, 3) or note_forward.shape != note_center.shape:
        raise ValueError(f"collision_frame (B, K) and note_center / note_forward (B, K, 3) expected with B={B}")
    tab = frames if frames is not None else frame_table(hilt, tip, times)
    W = int(window) if window is not None else tab.window()
    k, ch, ct, crossed = crossing_on(
        tab, c, note_center.to(hilt.dtype).movedim(-1, 0), note_forward.to(hilt.dtype).movedim(-1, 0), W
    )
    return k, ch.movedim(0, -1), ct.movedim(0, -1), crossed


def crossing_on(
    tab: FrameTable, collision_frame: torch.Tensor, center: torch.Tensor, forward: torch.Tensor, window: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`note_plane_crossing` on a :class:`FrameTable`, vectors components first (3, B, K) in and out."""
    B, F, W = tab.B, tab.F, int(window)
    c = collision_frame.clamp(1, max(F - 1, 1))
    K = c.shape[1]
    at_c = tab.at(c)
    pn = cross(at_c[_NRM], forward)  # note plane normal (3, B, K)
    # flat (pair = row × cut) search; on big inputs a few frames first (the crossing is usually 0–2
    # frames after c), then the whole window only for the pairs still searching — the same tests
    P = B * K
    base = tab.pair_base(K)
    cf = c.reshape(P)
    cen_f, pn_f, n_c, na_c = center.reshape(3, P), pn.reshape(3, P), at_c[_NRM].reshape(3, P), at_c[_NA].reshape(P)
    first = min(W, _FIRST_CROSS) if P * W >= _STAGED_MIN_ELEMS else W
    k_f, crossed_f, open_f = _crossing_search(tab, base, cf, cen_f, pn_f, n_c, na_c, first)
    if W > first and bool(open_f.any()):
        sel = open_f.nonzero().squeeze(1)
        k2, x2, _ = _crossing_search(tab, base[sel], cf[sel], cen_f[:, sel], pn_f[:, sel], n_c[:, sel], na_c[sel], W)
        k_f = k_f.index_copy(0, sel, k2)
        crossed_f = crossed_f.index_copy(0, sel, x2)
    k, crossed = k_f.view(B, K), crossed_f.view(B, K)
    r0, r1 = tab.at(k - 1, slice(0, _TIP.stop)), tab.at(k, slice(0, _TIP.stop))
    h0, h1, p0, p1 = r0[_HILT], r1[_HILT], r0[_TIP], r1[_TIP]
    d0 = dot(p0 - center, pn)
    d1 = dot(p1 - center, pn)
    denom = d0 - d1
    ok = denom.abs() > 1e-12
    s = torch.where(ok, d0 / torch.where(ok, denom, torch.ones_like(denom)), torch.zeros_like(denom))
    cut_tip = torch.where(crossed, p0 + s * (p1 - p0), p1)
    cut_hilt = torch.where(crossed, 0.5 * (h0 + h1), h1)
    return k, cut_hilt, cut_tip, crossed


def _crossing_search(tab: FrameTable, base, cf, cen, pn, n_c, na_c, W: int):
    """The crossing walk of :func:`note_plane_crossing` over W frames for a flat list of pairs.

    ``base`` (P,) each pair's first column in ``tab`` (trajectory × F), ``cf`` (P,) its collision frame c;
    ``cen``/``pn``/``n_c`` (3, P) note centre, note-plane normal and cut-plane normal (the segment normal
    at c); ``na_c`` (P,) frames after c within 0.4 s. Returns (k (P,), crossed (P,), still (P,) bool:
    searching on past the W frames)."""
    P, F = cf.shape[0], tab.F
    ar = torch.arange(W + 1, device=cf.device)
    first_frame = ar[:-1] == 0
    step = max(1, _MAX_CHUNK_ELEMS // max(1, W))
    parts = []
    for s0 in range(0, max(P, 1), step):  # chunks bound memory only
        sl = slice(s0, s0 + step)
        cc = cf[sl]
        n = cc.shape[0]
        # frames c−1, c, …, c+W−1 (past the last frame the clamped columns repeat, but t_ok masks them)
        fr = (cc.unsqueeze(-1) - 1 + ar).clamp(0, F - 1)
        cols = (
            tab.x[_TIP.start : _NRM.stop].index_select(1, (base[sl].unsqueeze(-1) + fr).reshape(-1)).view(6, n, W + 1)
        )
        # the tip's side of the plane, once per frame: frame w's previous is entry w
        dist = dot(cols[:3] - cen[:, sl].unsqueeze(-1), pn[:, sl].unsqueeze(-1))
        cross = (dist[:, 1:] > 0) != (dist[:, :-1] > 0)  # Plane.SameSide is a strict > 0 test
        t_ok = ar[:-1] <= na_c[sl].unsqueeze(-1)  # frame c + w within 0.4 s of c (and < F)
        # angle ≤ 90° ⟺ dot ≥ 0 (zero normals compare as 0°, as in angle_deg): no angle needed here
        n_ok = (dot(cols[3:, :, 1:], n_c[:, sl].unsqueeze(-1)) >= 0) | first_frame
        # the walk goes on while a frame is within time, keeps its normal and does not cross; it ends at
        # the first frame that breaks one of these (max: the first maximal index), a cut if that frame
        # crossed within time
        stop, w = (~(t_ok & n_ok & ~cross)).to(torch.uint8).max(-1)
        stop = stop.bool()
        x = stop & torch.gather(cross & t_ok, 1, w.unsqueeze(-1)).squeeze(-1)
        parts.append((torch.where(x, cc + w, cc), x, ~stop))
    if len(parts) == 1:
        return parts[0]
    return tuple(torch.cat(p) for p in zip(*parts))


def rate_cuts(
    hilt: torch.Tensor,
    tip: torch.Tensor,
    times: torch.Tensor,
    collision_frame: torch.Tensor,
    note_center: torch.Tensor,
    *,
    head: torch.Tensor | None = None,
    lead_time=None,
    half_jump_duration=None,
    note_forward: torch.Tensor | None = None,
    clamp: bool = True,
) -> dict[str, torch.Tensor]:
    """One call from a registered good cut to its ratings: crossing search + the two walks.

    Args:
        hilt, tip: (B, F, 3) cutting saber; times (F,) or (B, F) seconds.
        collision_frame: (B, K) long, the frame on which the cut was registered (the saber first hit the
            note's good-cut box).
        note_center: (B, K, 3) note centre at that frame.
        head: (B, K, 3) head position at that frame, for the note's forward axis
            (:func:`note_forward_towards_head`, with ``lead_time`` (B, K) = note time − cut time and
            ``half_jump_duration`` seconds = Beatmap.jump_duration / 2 for the exact blend; for a late
            cut the rule wants the head and note at the note's time, see that function); or give
            ``note_forward`` (B, K, 3) directly; neither → +z.
    Returns:
        dict with ``pre``, ``post`` (B, K), ``cut_frame``, ``crossed``, ``cut_hilt``, ``cut_tip``.
    """
    if note_forward is None:
        if head is not None:
            note_forward = note_forward_towards_head(
                note_center, head, lead_time=lead_time, half_jump_duration=half_jump_duration
            )
        else:
            note_forward = torch.zeros_like(note_center)
            note_forward[..., 2] = 1.0
    k, ch, ct, crossed = note_plane_crossing(hilt, tip, times, collision_frame, note_center, note_forward)
    pre, post = swing_ratings(hilt, tip, times, k, ch, ct, normal_frame=collision_frame, crossed=crossed, clamp=clamp)
    return {"pre": pre, "post": post, "cut_frame": k, "crossed": crossed, "cut_hilt": ch, "cut_tip": ct}


# --------------------------------------------------------------------------- replay calibration helpers


def recorded_note_centers(events) -> np.ndarray:
    """Note centres (E, 3) at the cut from a BSOR recording's good/bad-cut events (NaN elsewhere).

    The game stores cutPoint = the note centre projected on the cut plane and cutDistanceToCenter =
    the distance, along cutNormal; of the two candidates centre = cutPoint ± d·cutNormal the one on the
    note's lane (x = 0.6·(lineIndex − 1.5)) is exact (residual 0 on every shared replay). Used only to
    calibrate and validate ratings on replays; the simulator places notes itself."""
    ex = events.extra
    cp = np.asarray(ex["cut_point"], np.float64)
    cn = np.asarray(ex["cut_normal"], np.float64)
    dd = np.asarray(events.cut_distance, np.float64)[:, None]
    xe = 0.6 * (np.asarray(ex["line_index"], np.float64) - 1.5)
    a, b = cp - dd * cn, cp + dd * cn
    out = np.where((np.abs(a[:, 0] - xe) <= np.abs(b[:, 0] - xe))[:, None], a, b)
    out[~np.asarray(ex["has_cut"], bool)] = np.nan
    return out


def recorded_cut_frames(times: np.ndarray, event_times: np.ndarray) -> np.ndarray:
    """The frames (into ``times``) on which the game registered events at ``event_times``: the first frame
    at or after each event time (BSOR stores both from the same game frame), at least 1."""
    t = np.asarray(times, np.float64)
    return np.clip(np.searchsorted(t, np.asarray(event_times, np.float64) - 1e-7), 1, t.shape[0] - 1)


def note_speed_from_cuts(events) -> tuple[float, float]:
    """(z at the note's time, note speed m/s) fitted to the recorded note centres' z against the cut's lead.

    A note moves toward the player at the note jump speed, so centre z = z0 + njs·(note time − cut time)
    (residual 2–12 cm on the shared replays). The recording does not carry the NJS; this recovers it."""
    g = (events.event_type == 0) & np.asarray(events.extra["has_cut"], bool)
    z = recorded_note_centers(events)[g, 2]
    lead = (events.spawn_time - events.event_time)[g]
    if g.sum() < 3 or np.ptp(lead) < 1e-3:
        return math.nan, math.nan
    (z0, njs), *_ = np.linalg.lstsq(np.c_[np.ones_like(lead), lead], z, rcond=None)
    return float(z0), float(njs)


def recorded_cut_ratings(
    recording,
    *,
    clamp: bool = True,
    device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float64,
    njs: float | None = None,
    bottom: float = 0.0,
) -> dict[str, np.ndarray]:
    """Rate every recorded good cut of a BSOR ``Recording`` on its native frames, for validation.

    The collision frame is the first frame at or after the event's time (BSOR stores both from the same
    game frame); the note centre comes from :func:`recorded_note_centers`; the note forward from
    :func:`note_forward_towards_head` with the recording's jump distance and the note speed ``njs``
    (fitted by :func:`note_speed_from_cuts` when not given). Returns arrays over the good cuts:
    ``index`` (into recording.events), ``pre``, ``post`` (ours), ``rec_pre``, ``rec_post`` (the game's,
    clamped to [0, 1] when ``clamp``), ``crossed``, ``lag`` (cut frame − collision frame).
    ``bottom``: where the blade's bottom sits, as a fraction of the hilt → tip segment (0: at the controller,
    as the game's; other values only to check that, docs/TORCHSABER-RULES.md)."""
    ev = recording.events
    good = np.flatnonzero((ev.event_type == 0) & np.asarray(ev.extra["has_cut"], bool))
    times = np.asarray(recording.times, np.float64)
    centers = recorded_note_centers(ev)
    if njs is None:
        njs = note_speed_from_cuts(ev)[1]
    jd = float(recording.metadata.get("jump_distance", math.nan) or math.nan)
    hjd = jd / (2.0 * njs) if np.isfinite(jd) and np.isfinite(njs) and njs > 0 else None
    out = {key: [] for key in ("index", "pre", "post", "rec_pre", "rec_post", "crossed", "lag")}
    tt = torch.as_tensor(times, device=device, dtype=dtype)
    for s in (0, 1):
        sel = good[np.asarray(ev.extra["saber_type"])[good] == s]
        if sel.size == 0:
            continue
        pose = torch.as_tensor(np.asarray(recording.poses[:, 1 + s], np.float64), device=device, dtype=dtype)
        hilt, tip = saber_segment(pose)
        hilt, tip = (hilt + bottom * (tip - hilt))[None], tip[None]
        cf = recorded_cut_frames(times, ev.event_time[sel])
        lead = ev.spawn_time[sel] - ev.event_time[sel]
        # the note's rotation froze at its own time: for late cuts use the note and head back then
        ff = np.where(lead < 0, recorded_cut_frames(times, ev.spawn_time[sel]), cf)
        c_then = centers[sel].copy()
        if hjd is not None:
            c_then[:, 2] += njs * np.maximum(-lead, 0.0)
        head = torch.as_tensor(np.asarray(recording.poses[ff, 0, :3], np.float64), device=device, dtype=dtype)[None]
        fwd = note_forward_towards_head(
            torch.as_tensor(c_then, device=device, dtype=dtype)[None],
            head,
            lead_time=None if hjd is None else torch.as_tensor(lead)[None],
            half_jump_duration=hjd,
        )
        c = torch.as_tensor(cf, device=device)[None]
        center = torch.as_tensor(centers[sel], device=device, dtype=dtype)[None]
        got = rate_cuts(hilt, tip, tt, c, center, note_forward=fwd, clamp=clamp)
        pre, post, k, crossed = got["pre"], got["post"], got["cut_frame"], got["crossed"]
        rb = np.asarray(ev.extra["before_raw"], np.float64)[sel]
        ra = np.asarray(ev.extra["after_raw"], np.float64)[sel]
        out["index"].append(sel)
        out["pre"].append(pre[0].cpu().numpy())
        out["post"].append(post[0].cpu().numpy())
        out["rec_pre"].append(np.clip(rb, 0, 1) if clamp else rb)
        out["rec_post"].append(np.clip(ra, 0, 1) if clamp else ra)
        out["crossed"].append(crossed[0].cpu().numpy())
        out["lag"].append((k - c)[0].cpu().numpy())
    res = {key: (np.concatenate(v) if v else np.zeros(0)) for key, v in out.items()}
    order = np.argsort(res["index"], kind="stable")
    return {key: v[order] for key, v in res.items()}


def swing_agreement(res: dict[str, np.ndarray]) -> dict[str, float]:
    """MAE (points of 100) and Pearson r of 0.7·pre + 0.3·post against the recorded ratings."""
    ours = 70.0 * res["pre"] + 30.0 * res["post"]
    rec = 70.0 * res["rec_pre"] + 30.0 * res["rec_post"]
    n = int(ours.shape[0])
    mae = float(np.abs(ours - rec).mean()) if n else math.nan
    r = float(np.corrcoef(ours, rec)[0, 1]) if n > 2 and ours.std() > 0 and rec.std() > 0 else math.nan
    return {
        "n": n,
        "mae": mae,
        "r": r,
        "max_abs": float(np.abs(ours - rec).max()) if n else math.nan,
        "rec_std": float(rec.std()) if n else math.nan,
    }
