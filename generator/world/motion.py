"""The human motion model: (players, map, random draws) → 60 Hz 3-point trajectories.

Per hand, every colour note becomes one planned swing: the blade turns about a fixed axis from the
back-swing (``−θb``) through the note (``0``, blade pointing at the note when it arrives) to the
follow-through (``+θf``) along the note's cut direction, on one minimum-jerk profile, while the hand
moves along the cut direction in proportion. Between swings a minimum-jerk recovery turns the blade
from one follow-through into the next back-swing (a parity reversal when the map flows, a reset when
it does not); long gaps pass through an idle rest pose. The player's traits shape everything:

* timing errors (``timing_sd``, worse for the weak hand, with fatigue, and when the map's reaction
  time is shorter than the player needs) shift each swing in time; the note then sits elsewhere
  along its jump (NJS × error), which is what makes imprecise players miss on fast maps;
* aim errors (``spatial_sd``) and direction errors (``dir_sd``, larger on angled cuts);
* the wrist leads the arm: at the cut the hilt is still ``HILT_LAG`` back along the cut direction, so
  TorchSaber's first contact comes late enough in the swing that measured back-swings look like real
  play (benchmarks/world_motion.py);
* amplitude: the preferred back-swing/follow-through shrink when the gap is too short for the
  player's swing rate (``swing_rate``): slow swingers lose swing points on streams;
* capacity misses: when the hand travel needed between two notes of a hand exceeds what the
  player's ``hand_speed`` allows, or a crossover / short reaction time overwhelms them, or the note
  belongs to a pattern family (stream, jump, angled "tech") the player has not practised, the swing
  "whiffs" (passes beside the note) with a probability from a logistic capacity model;
* reach: notes beyond arm + blade from the shoulder are often missed (short players, outer top notes);
  this is the player's trait (``reach``), a miss probability;
* the body: whatever the plan asks, each frame's controller stays within the physics body's straight arm
  from a shoulder that moves with the head, and the blade within the wrist's range of the arm
  (:func:`within_body`; the arm, shoulder, grip and wrist range are ``generator.physics.body``'s: Winter
  2009, AAOS);
* bomb resets: players who notice the bomb after a note stop the follow-through short;
* the head sways, follows the hands a little, steps aside from dodge walls and crouches under
  crouch walls (late or not at all when wall awareness fails).

All of it is vectorised over plays (C) and notes; frames are evaluated with one gather per
keyframe segment — no per-frame or per-note Python loops. Everything is float64 numpy and a pure
function of its inputs, so a trajectory regenerated from the stored draws is bit-identical.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generator.beatmap.types import Beatmap
from generator.physics.body import EYE, GRIP, HEADSET_FORWARD, SHOULDER, SHOULDER_WIDTH, WRIST, arm_length
from generator.torchsaber.placement import LANE_WIDTH, LAYER_END_Y, Z_ARRIVE
from generator.torchsaber.saber import BLADE_LENGTH

RATE = 60.0
N_NOTE_DRAWS = 6     # per note: timing z, aim x z, aim y z, direction z, miss uniform, amplitude z
N_PLAY_DRAWS = 4     # per play: 2 sway phases, bomb-reset awareness, 1 spare
LAYER_Y = LAYER_END_Y      # the layers' heights and the lane width are placement's (one home)
# The depth the world's players aim at: placement's note z at its song time, before the pull toward the head
# (Z_ARRIVE = 0.900, fitted on the note-motion recordings: docs/TORCHSABER-RULES.md).
NOTE_Z_AT_TIME = Z_ARRIVE
HEAD_Z = -0.32
# the hand lags the blade: at the cut the hilt is still this far back along the cut direction (the wrist
# has turned ahead of the arm). Without it TorchSaber's first contact with the note's box comes early in
# the swing and the measured back-swing is ~50° short of real play (benchmarks/world_motion.py).
HILT_LAG = 0.25     # m
# The arm the hands stay within: the physics body's (generator/physics/body.py: Winter 2009 segment fractions,
# shoulder 0.118 H below the eyes, 0.1295 H to the side, HEADSET_FORWARD behind the headset; the straight arm
# reaches arm_length(H) = 0.386 H). Real replays keep reach p50 at 0.25–0.32 H (0.65–0.83 of the arm) and p90 at
# 0.35–0.38 H (benchmarks/physics.py --geometry): the pull toward the shoulder starts at REACH_KNEE of the arm, so
# the bulk of the motion is untouched, and approaches the straight arm smoothly.
REACH_KNEE = 0.85
# The wrist's range: the blade sits |GRIP[1]| = 50° from the hand's long axis (the grip fitted on real replays,
# body.py) and the wrist flexes at most 80° (AAOS, body.WRIST["flex"]): with the hand along the arm no body puts
# the blade more than WRIST_REACH = 130° from the shoulder → controller direction. Real players stay well inside
# it: the blade-to-arm angle's p90 is 72–108° in the 4 BSOR replays (benchmarks/physics.py --geometry), so the
# blade turns toward the arm from BLADE_KNEE (their lowest p90) and stays below BLADE_MAX (inside their p90
# range; a cap at the body's 130° left world Easy tracked 0.6 cm worse on 10 plays, benchmarks/RESULTS.md).
WRIST_REACH = np.deg2rad(abs(GRIP[1]) + max(WRIST["flex"].range))
BLADE_KNEE, BLADE_MAX = np.deg2rad(70.0), np.deg2rad(100.0)
assert BLADE_MAX <= WRIST_REACH
# how much the hand's x axis decides which side of the arm a capped blade goes to: nothing below BLADE_KNEE,
# rising to twice the blade's own side's weight at a blade pointing straight back along the arm (where that side
# is undefined and, left alone, whips the capped blade round the arm). Judgement, checked on recordings: with it
# the controllers' rotation rate p99.9 on world Easy is 3 394 °/s (real replays 2 056–2 446; without it 9 677)
SIDE_BLEND = 2.0
DOWN = {1, 6, 7}
UP = {0, 4, 5}
_DIR = np.array([[0, 1], [0, -1], [-1, 0], [1, 0], [-1, 1], [1, 1], [-1, -1], [1, -1], [0, -1]], dtype=np.float64)
_DIR /= np.linalg.norm(_DIR, axis=1, keepdims=True)
_TAU = np.linspace(0.0, 1.0, 4001)


def minjerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk position profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1]."""
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


_S = minjerk(_TAU)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _rodrigues(v, axis, ang):
    """Rotate vectors v (..., 3) about unit axes (..., 3) by angles (...)."""
    c, s = np.cos(ang)[..., None], np.sin(ang)[..., None]
    return v * c + np.cross(axis, v) * s + axis * (axis * v).sum(-1, keepdims=True) * (1.0 - c)


def _mat_to_quat(x, y, z):
    """Quaternions (..., 4) xyzw of rotation matrices with columns x, y, z (..., 3)."""
    m00, m11, m22 = x[..., 0], y[..., 1], z[..., 2]
    tr = m00 + m11 + m22
    q = np.empty(x.shape[:-1] + (4,))
    # four branches (Shepperd), chosen per element for stability
    s0 = np.sqrt(np.maximum(1.0 + tr, 1e-12)) * 2
    s1 = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-12)) * 2
    s2 = np.sqrt(np.maximum(1.0 + m11 - m00 - m22, 1e-12)) * 2
    s3 = np.sqrt(np.maximum(1.0 + m22 - m00 - m11, 1e-12)) * 2
    m21, m12 = y[..., 2], z[..., 1]     # m_ij = row i of column j
    m02, m20 = z[..., 0], x[..., 2]
    m10, m01 = x[..., 1], y[..., 0]
    cands = np.stack([
        np.stack([(m21 - m12) / s0, (m02 - m20) / s0, (m10 - m01) / s0, 0.25 * s0], -1),
        np.stack([0.25 * s1, (m01 + m10) / s1, (m02 + m20) / s1, (m21 - m12) / s1], -1),
        np.stack([(m01 + m10) / s2, 0.25 * s2, (m12 + m21) / s2, (m02 - m20) / s2], -1),
        np.stack([(m02 + m20) / s3, (m12 + m21) / s3, 0.25 * s3, (m10 - m01) / s3], -1),
    ], 0)
    which = np.argmax(np.stack([tr, m00, m11, m22], 0), axis=0)
    q = np.take_along_axis(cands, which[None, ..., None], axis=0)[0]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def height_offset(height: np.ndarray) -> np.ndarray:
    return np.clip((np.asarray(height, dtype=np.float64) - 1.8) * 0.5, -0.2, 0.6)


@dataclass(frozen=True)
class HandGeom:
    """One hand's notes of one map, with the per-note features the players react to. Arrays (n,)."""

    index: np.ndarray      # positions in the map's note order
    time: np.ndarray
    x: np.ndarray          # m
    y0: np.ndarray         # m for a 1.8 m player (add height_offset)
    cut: np.ndarray        # (n, 2) unit cut direction in the xy plane (dots resolved by parity)
    gap_prev: np.ndarray   # s to the previous note of this hand (inf for the first)
    gap_next: np.ndarray
    travel: np.ndarray     # m between this and the previous note's position
    cross: np.ndarray      # bool: on the other hand's side
    angled: np.ndarray     # bool: diagonal, horizontal or angle offset
    load: np.ndarray       # recent density (notes/s, both hands, 8 s EMA): fatigue driver
    long_gap: np.ndarray   # bool: gap to the next note long enough to rest
    bomb_after: np.ndarray  # bool: a bomb near this lane before the hand's next note (a reset cue)


@dataclass(frozen=True)
class MapGeom:
    beatmap: Beatmap
    hands: tuple[HandGeom, HandGeom]
    reaction_time: float   # s a note is visible before its time (half jump)
    duration: float        # s of trajectory
    n_notes: int


def map_geometry(beatmap: Beatmap) -> MapGeom:
    """Per-hand note geometry and features of ``beatmap`` (shared by every player of the map)."""
    n = beatmap.notes
    t_all = np.asarray(n.time, dtype=np.float64)
    # density load: notes per second over the past 8 s, EMA-like via a causal exponential kernel
    if len(t_all):
        dtm = t_all[:, None] - t_all[None, :]
        load = (np.where(dtm >= 0, np.exp(-dtm / 4.0), 0.0).sum(1)) / 4.0
    else:
        load = np.zeros(0)
    hands = []
    for h in (0, 1):
        idx = np.nonzero((np.asarray(n.color) == h) & (np.asarray(n.kind) != 2))[0]
        t = t_all[idx]
        d = np.asarray(n.direction, dtype=np.int64)[idx]
        x = (np.asarray(n.pos_x, dtype=np.float64)[idx] - 1.5) * LANE_WIDTH
        py = np.asarray(n.pos_y, dtype=np.float64)[idx]
        lo = np.clip(np.floor(py), 0, 1).astype(int)
        ys = np.asarray(LAYER_Y)
        y0 = ys[lo] + (py - lo) * (ys[lo + 1] - ys[lo])
        # dots take the direction parity asks for: opposite of the previous swing's vertical sense
        cut = _DIR[np.clip(d, 0, 8)].copy()
        dots = np.nonzero(d == 8)[0]
        if len(dots):
            fam = np.where(np.isin(d, list(DOWN)), -1.0, np.where(np.isin(d, list(UP)), 1.0, 0.0))
            for i in dots:  # resolved sequentially: a run of dots alternates (few per map)
                prev = fam[i - 1] if i > 0 else 1.0
                fam[i] = -prev if prev != 0 else -1.0
                cut[i] = (0.0, fam[i])
        ang = np.deg2rad(np.asarray(n.angle, dtype=np.float64)[idx])
        c, s = np.cos(ang), np.sin(ang)
        cut = np.stack([c * cut[:, 0] - s * cut[:, 1], s * cut[:, 0] + c * cut[:, 1]], -1)
        gp = np.diff(t, prepend=-np.inf)
        gn = np.diff(t, append=np.inf)
        pos = np.stack([x, y0], -1)
        travel = np.r_[0.0, np.linalg.norm(np.diff(pos, axis=0), axis=1)] if len(t) else np.zeros(0)
        cross = (x > 0.05) if h == 0 else (x < -0.05)
        angled = (~np.isin(d, (0, 1, 8))) | (np.abs(ang) > 1e-6)
        bt, bx = np.asarray(beatmap.bombs.time, dtype=np.float64), np.asarray(beatmap.bombs.x, dtype=np.float64)
        lane = np.asarray(n.pos_x, dtype=np.float64)[idx]
        dtb = bt[None, :] - t[:, None]                                  # (n, B)
        bomb_after = ((dtb > 0) & (dtb < np.minimum(gn, 0.8)[:, None])
                      & (np.abs(bx[None, :] - lane[:, None]) <= 1.0)).any(1) if len(bt) else np.zeros(len(t), bool)
        hands.append(HandGeom(idx, t, x, y0, cut, gp, gn, travel, cross, angled, load[idx], gn > 1.4, bomb_after))
    end = max(float(beatmap.song_duration), float(t_all.max()) + 1.0 if len(t_all) else 2.0)
    return MapGeom(beatmap, (hands[0], hands[1]), float(beatmap.jump_duration) / 2.0, end, int(len(t_all)))


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def plan_hand(g: HandGeom, hand: int, P: dict, nd: np.ndarray, reaction_time: float,
              bomb_draw: np.ndarray | None = None) -> dict:
    """Keyframes of one hand for C plays: times (C,K), positions, blade directions, swing axes and
    segment rotations. ``P`` player traits (C,), ``nd`` note draws for this hand's notes (C, n, 6),
    ``bomb_draw`` (C,) uniforms: the play notices bomb resets when below its bomb awareness."""
    C, n = nd.shape[0], len(g.time)
    col = lambda k: P[k][:, None]                                       # (C, 1)
    weak = 1.0 + col("weakness") * (col("weak_hand") == hand)           # (C, 1)
    fat = 1.0 + col("fatigue_rate") * np.maximum(0.0, g.load[None, :] - 3.0)   # (C, n)
    k = weak * fat
    short_rt = np.maximum(0.0, (col("reaction_need") - reaction_time) / col("reaction_need"))  # (C, 1)
    side = -1.0 if hand == 0 else 1.0
    hoff = height_offset(P["height"])[:, None]                          # (C, 1)
    note = np.stack([np.broadcast_to(g.x, (C, n)), g.y0[None, :] + hoff,
                     np.broadcast_to(NOTE_Z_AT_TIME + HEAD_Z, (C, n))], -1)   # (C, n, 3)
    # -- capacity: hand travel speed needed vs available; crossovers; reaction time
    v_need = g.travel[None, :] / np.maximum(np.minimum(g.gap_prev, 10.0)[None, :], 1e-3)  # (C, n)
    ratio = v_need / (col("hand_speed") / k)
    # pattern demands against the player's capacities: steep (near-deterministic) thresholds
    stream_rate = 1.0 / np.maximum(np.minimum(g.gap_prev, g.gap_next), 1e-3)[None, :]   # notes/s, this hand
    vertical = np.degrees(np.arccos(np.clip(np.abs(g.cut[:, 1]), 0.0, 1.0)))            # 0 up/down … 90 sideways
    turn = np.r_[0.0, np.degrees(np.arccos(np.clip(-(g.cut[1:] * g.cut[:-1]).sum(-1), -1.0, 1.0)))] \
        if len(g.time) else np.zeros(0)                                                # 0 = clean reversal
    pressure = np.clip(0.45 / np.maximum(np.minimum(g.gap_prev, 10.0), 1e-3), 0.3, 2.0)        # time to think
    tech = ((vertical + 0.5 * turn) * pressure)[None, :]
    p_stream = _sigmoid(12.0 * (stream_rate / (col("stream_cap") / k) - 1.0))
    p_jump = _sigmoid(12.0 * (ratio - 1.0))
    p_tech = _sigmoid(12.0 * (tech / col("tech_cap") - 1.0))
    # reach: notes farther from the shoulder than arm + usable blade are hard to get to
    shoulder = np.stack([side * 0.18 + P["lean_x"], 0.82 * P["height"], np.full(C, -0.3)], -1)[:, None, :]
    far = np.maximum(0.0, np.linalg.norm(note - shoulder, axis=-1) / (col("reach") + 0.45) - 1.0)
    p_base = _sigmoid(-5.8 + 3.0 * g.cross[None, :] * (1.0 - col("cross_skill")) + 6.0 * short_rt ** 2
                      + 1.5 * (k - 1.0) + 25.0 * far)
    p_miss = 1.0 - (1.0 - p_base) * (1.0 - p_stream) * (1.0 - p_jump) * (1.0 - p_tech)
    miss = nd[..., 4] < p_miss                                 # (C, n)
    # -- timing and aim
    t_sd = col("timing_sd") * k * (1.0 + 2.0 * short_rt) * (1.0 + np.maximum(0.0, ratio - 0.8))
    t_cut = g.time[None, :] + col("anticipation") + t_sd * nd[..., 0]    # (C, n)
    # errors never reorder a hand's swings: keep cuts ≥ 50 ms apart (vectorised running max)
    step = 0.05 * np.arange(n)
    t_cut = np.maximum.accumulate(t_cut - step, axis=1) + step
    gap_p = np.diff(t_cut, axis=1, prepend=-np.inf)
    gap_n = np.diff(t_cut, axis=1, append=np.inf)
    s_sd = col("spatial_sd") * k
    err = np.stack([s_sd * nd[..., 1], s_sd * nd[..., 2], np.zeros((C, n))], -1)   # (C, n, 3)
    d_sd = np.deg2rad(col("dir_sd")) * k * np.where(g.angled, 1.6, 1.0)[None, :] * \
        np.where(g.cross, 1.5, 1.0)[None, :]
    ang = d_sd * nd[..., 3]
    cc, ss = np.cos(ang), np.sin(ang)
    cut = np.stack([cc * g.cut[None, :, 0] - ss * g.cut[None, :, 1],
                    ss * g.cut[None, :, 0] + cc * g.cut[None, :, 1], np.zeros((C, n))], -1)  # (C, n, 3)
    # hilt at the cut: between shoulder and note, at the body's depth
    h = P["height"][:, None]
    hilt = np.stack([0.58 * note[..., 0] + col("lean_x") + 0.04 * side,
                     0.28 * h + 0.62 * note[..., 1] + col("posture_y"),
                     np.broadcast_to(0.0, (C, n))], -1) + err            # (C, n, 3)
    hilt = hilt - cut * HILT_LAG                                        # the hand lags the wrist
    aim = note + err
    u0 = _unit(aim - hilt)                                              # (C, n, 3) blade at the cut
    a = _unit(np.cross(u0, cut))
    ref = np.array([1.0, 0.35, 0.05])
    a = np.where(((a * ref).sum(-1) < 0)[..., None], -a, a)             # canonical sign (x axis of the hand)
    # (after canonicalising, rotating by +φ about a moves the tip along `cut` iff (a×u0)·cut > 0)
    dirn = np.sign((np.cross(a, u0) * cut).sum(-1))
    dirn = np.where(dirn == 0, 1.0, dirn)                               # (C, n)
    # a whiff: the whole swing passes beside the note (outward, 0.6 m along the swing axis)
    off = 0.6 * a * (np.sign((a[..., 0:1]) * side + 1e-9))
    hilt = hilt + miss[..., None] * off
    u0 = np.where(miss[..., None], _unit(aim + off - hilt), u0)
    # -- amplitude: preferred, shrunk to what the swing rate allows in the available time
    tb = np.deg2rad(col("backswing")) * np.exp(0.08 * nd[..., 5])       # (C, n)
    tf = np.deg2rad(col("followthrough")) * np.exp(0.08 * nd[..., 5])
    # bomb resets: a player who notices the bomb stops the follow-through short (and resets up);
    # one who does not swings on through where the bomb will be
    aware = (np.zeros(C) if bomb_draw is None else np.asarray(bomb_draw)) < P["bomb_awareness"]  # (C,)
    tf = np.where(g.bomb_after[None, :] & aware[:, None], 0.55 * tf, tf)
    # in flowing pairs the follow-through of one swing is the back-swing of the next: share the extreme
    flow = -(cut[:, 1:, :2] * cut[:, :-1, :2]).sum(-1)                  # (C, n-1) in [-1, 1]
    f = np.clip((flow - 0.3) / 0.5, 0.0, 1.0)
    m = 0.5 * (tf[:, :-1] + tb[:, 1:])
    tf = np.concatenate([tf[:, :-1] + f * (m - tf[:, :-1]), tf[:, -1:]], 1)
    tb = np.concatenate([tb[:, :1], tb[:, 1:] + f * (m - tb[:, 1:])], 1)
    total = tb + tf
    omega = np.deg2rad(col("swing_rate")) / k                           # rad/s peak
    d_pref = 1.875 * total / (0.8 * omega)
    tau_c = np.interp(tb / total, _S, _TAU)                             # where on the profile the cut falls
    # each gap is shared between the follow-through before it, the recovery and the back-swing after
    # it; a flowing pair (reversed cut direction) needs little recovery, a reset or a turn needs more
    share = 0.45 * (0.3 + 0.7 * (1.0 + flow) / 2.0)
    share_p = np.concatenate([np.full((C, 1), 0.45), share], 1)
    share_n = np.concatenate([share, np.full((C, 1), 0.45)], 1)
    D = np.minimum(d_pref, np.minimum(share_p * np.minimum(gap_p, 20.0) / tau_c,
                                      share_n * np.minimum(gap_n, 20.0) / (1.0 - tau_c)))
    scale = np.minimum(1.0, omega * D / (1.875 * total))
    tb, tf = tb * scale, tf * scale
    total = tb + tf
    t_back = t_cut - tau_c * D
    t_follow = t_back + D
    gain = col("arm_gain")
    p_back = hilt - cut * (gain * tb)[..., None]
    p_follow = hilt + cut * (gain * tf)[..., None]
    u_back = _rodrigues(u0, a, -dirn * tb)
    u_follow = _rodrigues(u0, a, dirn * tf)
    wc = tb / total
    bulge = np.zeros((C, n, 3))
    bulge[..., 2] = 0.18 / np.maximum(4.0 * wc * (1.0 - wc), 0.3)        # hand reaches forward at the cut
    p_back[..., 2] -= 0.18
    p_follow[..., 2] -= 0.18
    # -- rest pose for idle gaps and the start/end
    rest_p = np.stack([P["lean_x"] + side * 0.24, 0.55 * P["height"] + P["posture_y"],
                       np.full(C, -0.28)], -1)                          # (C, 3)
    rest_u = _unit(np.array([side * 0.15, -0.45, 0.88]))
    # -- assemble keyframes: [rest0] + per note [back, follow, (restA, restB if long gap)] + [rest_end]
    slots = 4
    KT = np.empty((C, n, slots)); KP = np.empty((C, n, slots, 3)); KU = np.empty((C, n, slots, 3))
    KX = np.empty((C, n, slots, 3))
    KT[..., 0], KT[..., 1] = t_back, t_follow
    KT[..., 2] = t_follow + 0.4
    nxt_back = np.concatenate([t_back[:, 1:], np.full((C, 1), np.inf)], 1)
    KT[..., 3] = np.minimum(nxt_back - 0.4, t_follow + 1e3)
    KP[..., 0, :], KP[..., 1, :] = p_back, p_follow
    KP[..., 2, :] = KP[..., 3, :] = rest_p[:, None, :]
    KU[..., 0, :], KU[..., 1, :] = u_back, u_follow
    KU[..., 2, :] = KU[..., 3, :] = rest_u
    KX[..., 0, :] = KX[..., 1, :] = a
    KX[..., 2, :] = KX[..., 3, :] = np.array([1.0, 0.0, 0.0])
    keep = np.ones((n, slots), bool)
    keep[:, 2:] = g.long_gap[:, None]
    keep = keep.reshape(-1)
    swing_seg = np.zeros((n, slots), bool)
    swing_seg[:, 0] = True                                              # back → follow is a swing
    swing_seg = swing_seg.reshape(-1)[keep]
    end_t = 1e6
    T = np.concatenate([np.full((C, 1), -1e3), KT.reshape(C, -1)[:, keep], np.full((C, 1), end_t)], 1)
    Pk = np.concatenate([rest_p[:, None], KP.reshape(C, -1, 3)[:, keep], rest_p[:, None]], 1)
    U = np.concatenate([np.broadcast_to(rest_u, (C, 1, 3)), KU.reshape(C, -1, 3)[:, keep],
                        np.broadcast_to(rest_u, (C, 1, 3))], 1)
    X = np.concatenate([np.broadcast_to([1.0, 0, 0], (C, 1, 3)), KX.reshape(C, -1, 3)[:, keep],
                        np.broadcast_to([1.0, 0, 0], (C, 1, 3))], 1)
    is_swing = np.concatenate([[False], swing_seg, [False]])[:-1]       # (K-1,) segment k: keyframe k → k+1
    if n:
        T[:, 0] = T[:, 1] - 0.8                                         # leave the rest pose 0.8 s ahead
    T = np.maximum.accumulate(T, axis=1)                                # timing errors never reorder keyframes
    # keyframe orientations: hand frame x = swing axis (or rest x), z = blade
    X = _unit(X - (X * U).sum(-1, keepdims=True) * U)
    Q = _mat_to_quat(X, np.cross(U, X), U)                              # (C, K, 4)
    K = T.shape[1]
    axis = np.zeros((C, K - 1, 3))
    rot = np.zeros((C, K - 1))
    sw = np.nonzero(is_swing)[0]                                        # one swing segment per note, in order
    sw_axis = a * dirn[..., None]                                       # (C, n, 3)
    axis[:, sw] = sw_axis
    rot[:, sw] = total
    # a swing ends exactly where its rotation takes it (amplitudes may exceed 180°)
    Q[:, sw + 1] = _qmul(_qaxis(sw_axis, total), Q[:, sw])
    # other segments: the shortest rotation between their keyframes; signs chained so frames stay continuous
    r = _qmul(Q[:, 1:], _qconj(Q[:, :-1]))                              # (C, K-1, 4)
    d = np.where(r[..., 3] < 0, -1.0, 1.0)
    d[:, sw] = 1.0
    r = r * d[..., None]
    rv = np.linalg.norm(r[..., :3], axis=-1)
    other = np.ones(K - 1, bool)
    other[sw] = False
    axis[:, other] = np.where((rv > 1e-9)[..., None], r[..., :3] / np.maximum(rv, 1e-12)[..., None],
                              np.array([1.0, 0.0, 0.0]))[:, other]
    rot[:, other] = (2.0 * np.arctan2(rv, r[..., 3]))[:, other]
    sign = np.concatenate([np.ones((C, 1)), np.cumprod(d, axis=1)], 1)
    Q = Q * sign[..., None]
    bul = np.zeros((C, K - 1, 3))
    bul[:, sw] = bulge
    seg = np.concatenate([T[:, :-1, None], np.maximum(T[:, 1:] - T[:, :-1], 1e-6)[..., None],
                          Pk[:, :-1], Pk[:, 1:] - Pk[:, :-1], bul, Q[:, :-1], axis, rot[..., None]], -1)
    return {"T": T, "seg": seg, "miss": miss, "scale": scale, "cut_time": t_cut}


def _qmul(a, b):
    """Hamilton product of quaternions (..., 4) xyzw."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], -1)


def _qconj(q):
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _qaxis(axis, ang):
    h = 0.5 * np.asarray(ang)[..., None]
    return np.concatenate([axis * np.sin(h), np.cos(h)], -1)


def eval_hand(kf: dict, times: np.ndarray) -> np.ndarray:
    """Poses (C, F, 7) of one hand at ``times`` (F,) from its keyframe segments (one gather)."""
    T = kf["T"]
    C, K = T.shape
    off = np.arange(C)[:, None] * 4e6                                   # per-row searchsorted, rows kept apart
    seg = np.searchsorted((T + off).ravel(), (times[None, :] + off).ravel(), side="right").reshape(C, -1)
    seg = np.clip(seg - np.arange(C)[:, None] * K - 1, 0, K - 2)        # (C, F)
    S = kf["seg"][np.arange(C)[:, None], seg]                           # (C, F, 20)
    tau = np.clip((times[None, :] - S[..., 0]) / S[..., 1], 0.0, 1.0)
    w = minjerk(tau)                                                    # (C, F)
    p = S[..., 2:5] + w[..., None] * S[..., 5:8] + (4.0 * w * (1.0 - w))[..., None] * S[..., 8:11]
    q = _qmul(_qaxis(S[..., 15:18], w * S[..., 18]), S[..., 11:15])
    return np.concatenate([p, q], -1)


def _smooth_box(t, start, end, ramp):
    """1 inside [start, end], minimum-jerk ramps of ``ramp`` s outside; broadcasting."""
    up = minjerk(np.clip((t - (start - ramp)) / ramp, 0.0, 1.0))
    down = minjerk(np.clip(((end + ramp) - t) / ramp, 0.0, 1.0))
    return up * down


def eval_head(geom: MapGeom, P: dict, pdraw: np.ndarray, wdraw: np.ndarray, hands_x: np.ndarray,
              times: np.ndarray) -> np.ndarray:
    """Head poses (C, F, 7): sway, a little hand following, dodging and crouching under walls."""
    C = pdraw.shape[0]
    t = times[None, :]
    amp, fr = P["sway_amp"][:, None], P["sway_freq"][:, None]
    ph1, ph2 = 2 * np.pi * pdraw[:, 0:1], 2 * np.pi * pdraw[:, 1:2]
    x = P["lean_x"][:, None] + amp * np.sin(2 * np.pi * fr * t + ph1) + 0.12 * hands_x
    y = (0.935 * P["height"])[:, None] + 0.3 * amp * np.sin(2 * np.pi * 1.7 * fr * t + ph2)
    z = HEAD_Z + 0.5 * amp * np.sin(2 * np.pi * 0.7 * fr * t + ph2 + 1.0) + np.zeros_like(x)
    w = geom.beatmap.walls
    if len(w):
        wt, wd = np.asarray(w.time), np.asarray(w.duration)
        wx, wy, ww, wh = (np.asarray(v) for v in (w.x, w.y, w.w, w.h))
        left_edge = (wx - 2) * LANE_WIDTH
        right_edge = left_edge + ww * LANE_WIDTH
        covers_head = (left_edge < 0.25) & (right_edge > -0.25)
        full = covers_head & (wy <= 1) & (wy + wh >= 3)
        crouch = (wy >= 2) & (left_edge < 0.25) & (right_edge > -0.25)
        dodge_x = np.where(full, np.where((left_edge + right_edge) / 2 < 0, 0.55, -0.55), 0.0)  # (W,)
        dodge_y = np.where(crouch, -0.5, 0.0)
        aware = wdraw < P["wall_awareness"][:, None]                    # (C, W) reacts in time
        lead = np.where(aware, 0.25, -0.1)                              # late players get caught
        box = _smooth_box(t[:, None, :], (wt[None, :] - lead)[..., None], (wt + wd)[None, :, None] + 0.05, 0.2)
        x = x + (box * dodge_x[None, :, None]).sum(1)
        y = y + (box * dodge_y[None, :, None] * (P["height"] / 1.8)[:, None, None]).sum(1)
    yaw = 0.6 * (x - P["lean_x"][:, None])
    pitch = np.full_like(x, 0.12)
    cy, sy, cp, sp = np.cos(yaw / 2), np.sin(yaw / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    q = np.stack([cy * sp, sy * cp, -sy * sp, cy * cp], -1)             # yaw about y then pitch about x
    return np.concatenate([np.stack([x, y, z], -1), q], -1)


def frame_times(geom: MapGeom) -> np.ndarray:
    return np.arange(int(np.ceil(geom.duration * RATE)) + 1, dtype=np.float64) / RATE


def generate(geom: MapGeom, P: dict, note_draws: np.ndarray, play_draws: np.ndarray,
             wall_draws: np.ndarray, every: int = 1) -> tuple[np.ndarray, np.ndarray, dict]:
    """Poses (C, F, 3, 7) and times (F,) for C plays of one map, plus per-hand plan diagnostics.

    ``note_draws`` (C, N, 6) in the map's note order, ``play_draws`` (C, 4), ``wall_draws`` (C, W).
    ``every`` > 1 is for callers that read the hands only at frames 0, every, 2·every, … (the training cache's
    keyframes): the body limits, most of the cost, run there alone and the hands of the other frames are NaN,
    so nothing can read them by mistake; the head is complete at every frame. The frames computed are the
    same numbers as with ``every`` = 1 (the body limits are per frame).
    """
    times = frame_times(geom)
    C = note_draws.shape[0]
    out = np.empty((C, len(times), 3, 7))
    info = {}
    hx = []
    for h, g in enumerate(geom.hands):
        kf = plan_hand(g, h, P, note_draws[:, g.index], geom.reaction_time, play_draws[:, 2])
        pose = eval_hand(kf, times)
        out[:, :, 1 + h] = pose
        hx.append(pose[..., 0])
        info[h] = kf
    out[:, :, 0] = eval_head(geom, P, play_draws, wall_draws, (hx[0] + hx[1]) / 2.0, times)
    kept = slice(None, None, every)
    hands = within_body(out[:, kept, 1:], out[:, kept, 0], np.asarray(P["height"], dtype=np.float64))
    if every > 1:
        out[:, :, 1:] = np.nan
    out[:, kept, 1:] = hands
    return out, times, info


def _soft_cap(x: np.ndarray, knee: float | np.ndarray, cap: float | np.ndarray) -> np.ndarray:
    """x below ``knee`` unchanged; above it, a tanh approach to ``cap`` (continuous in value and slope)."""
    w = np.maximum(cap - knee, 1e-9)
    return np.where(x > knee, knee + w * np.tanh((x - knee) / w), x)


def _blade_of(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The controller frame's x axis and blade (+z) of quaternions (..., 4) xyzw."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    ax = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)
    az = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], -1)
    return ax, az


def within_body(hands: np.ndarray, head: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Controller poses (C, F, 2, 7) kept where the physics body's arm and wrist can put them.

    The shoulders move with the headset (``head`` (C, F, 7); the body's proportions at each play's ``height``
    (C,), head rotation ignored as benchmarks/physics.py --geometry does). Per frame and hand: the controller is
    pulled toward its shoulder so it stays within the straight arm (soft from ``REACH_KNEE``), the blade turns
    about the moved hilt to point where the motion's tip was (the note the swing was aimed at stays in reach
    of the blade, so a reach miss stays the player's trait; whether it is hit is TorchSaber's verdict), then
    toward the arm to at most ``BLADE_MAX`` from it (soft from ``BLADE_KNEE``); the hand's roll turns with
    the blade. Vectorised over all frames.
    """
    H = np.broadcast_to(height[:, None, None], (len(height), 1, 2))   # (C, 1, 2): per play, both hands
    side = np.array([-1.0, 1.0])
    shoulder = head[:, :, None, :3] + np.stack([side * SHOULDER_WIDTH / 2 * H, -(EYE - SHOULDER) * H,
                                                np.full_like(H, -HEADSET_FORWARD)], -1)     # (C, F, 2, 3)
    pos, q = hands[..., :3], hands[..., 3:]
    x_old, u = _blade_of(q)
    u_old = u
    tip = pos + BLADE_LENGTH * u
    arm = pos - shoulder
    r = np.linalg.norm(arm, axis=-1, keepdims=True)
    reach = arm_length(1.0) * H[..., None]                           # (C, 1, 2, 1)
    r_new = _soft_cap(r, REACH_KNEE * reach, reach)
    pos = shoulder + arm * (r_new / np.maximum(r, 1e-9))
    u = _unit(tip - pos)
    d = _unit(pos - shoulder)                                          # the arm's direction
    cos = np.clip((u * d).sum(-1, keepdims=True), -1.0, 1.0)
    ang = np.arccos(cos)
    # the blade's side of the arm; a blade pointing back along the arm has no side, so the hand's x axis (the
    # swing axis, continuous in time) takes over as the blade nears it (nothing changes below the knee):
    # without it the capped blade whips round the arm
    side_x = x_old - (x_old * d).sum(-1, keepdims=True) * d
    blend = SIDE_BLEND * np.clip((ang - BLADE_KNEE) / (np.pi - BLADE_KNEE), 0.0, 1.0)
    away = _unit(u - cos * d + blend * side_x)
    ang = _soft_cap(ang, BLADE_KNEE, BLADE_MAX)
    u = np.cos(ang) * d + np.sin(ang) * away
    # the hand keeps the motion's roll about the blade: its x axis turns with the blade (the least rotation)
    k = np.cross(u_old, u)
    turn = np.arctan2(np.linalg.norm(k, axis=-1), (u_old * u).sum(-1))
    x_new = _rodrigues(x_old, _unit(k + 1e-12 * x_old), turn)
    x_new = _unit(x_new - (x_new * u).sum(-1, keepdims=True) * u)
    quat = _mat_to_quat(x_new, np.cross(u, x_new), u)
    # one sign per trajectory's chain of frames (the branch choice of _mat_to_quat may flip it)
    flip = np.where((quat[:, 1:] * quat[:, :-1]).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    quat = quat * np.concatenate([np.ones_like(flip[:, :1]), np.cumprod(flip, axis=1)], 1)
    return np.concatenate([pos, quat], -1)
