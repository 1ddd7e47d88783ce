"""The human motion model: (players, map, random draws) → 60 Hz 3-point trajectories.

Per hand, every colour note becomes one planned swing (notes that come together, a stack or a slider, one swing
whose cut sweeps through them all: ``GROUP_GAP``): the blade turns about a fixed axis from the
back-swing (``−θb``) through the cut (``0``, blade pointing at the note where it is then) to the
follow-through (``+θf``) along the note's cut direction, while the hand turns with it about the shoulder by
a share of that angle (the arm carries the turn, the wrist the rest). Between swings a recovery leads from
one follow-through into the next back-swing (a parity reversal when the map flows, a reset when it does
not); long gaps pass through an idle rest pose. Every keyframe and every cut is then solved to the joint
angles of the physics body's arm, within their ranges (``generator.physics.arm``), and each frame is that
arm's forward kinematics at angles interpolated on one minimum-jerk profile per segment, passing through the
cut's: so each frame is a pose the body can take, from a shoulder that moves with the head. The player's
traits shape everything:

* timing: players cut a little before the note's time (``anticipation``; real cuts come 21–41 ms early,
  benchmarks/world_arm.py) and timing errors (``timing_sd``, worse for the weak hand, with fatigue,
  and when the map's reaction time is shorter than the player needs) shift each swing; the note then sits
  elsewhere along its jump (NJS × error), which is what makes imprecise players miss on fast maps;
* aim errors (``spatial_sd``) and direction errors (``dir_sd``, larger on angled cuts);
* the hand at the cut: where real players' hands are at theirs, relative to the shoulder (``CUT_HAND``);
* amplitude: the preferred back-swing/follow-through shrink when the gap is too short for the
  player's swing rate (``swing_rate``): slow swingers lose swing points on streams;
* capacity misses: when the hand travel needed between two notes of a hand exceeds what the
  player's ``hand_speed`` allows, or a crossover / short reaction time overwhelms them, or the note
  belongs to a pattern family (stream, jump, angled "tech") the player has not practised, the swing
  "whiffs" (passes beside the note) with a probability from a logistic capacity model;
* reach: notes beyond arm + blade from the shoulder are often missed (short players, outer top notes);
  this is the player's trait (``reach``), a miss probability;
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

from generator.beatmap.types import DIRECTION_ANGLE, Beatmap, ColorNotes
from generator.physics import arm
from generator.physics.body import EYE, HEADSET_FORWARD, SHOULDER, SHOULDER_WIDTH, arm_length
from generator.replay.features import matrix_to_quat
from generator.torchsaber.placement import HEIGHT_REF, LANE_WIDTH, LAYER_END_Y, Z_ARRIVE, height_offset

RATE = 60.0
N_NOTE_DRAWS = 6  # per note: timing z, aim x z, aim y z, direction z, miss uniform, amplitude z
N_PLAY_DRAWS = 4  # per play: 2 sway phases, bomb-reset awareness, 1 spare
LAYER_Y = LAYER_END_Y  # the layers' heights and the lane width are placement's (one home)
# The note's depth at its song time, before the pull toward the head (placement's Z_ARRIVE = 0.900, fitted on the
# note-motion recordings: docs/TORCHSABER-RULES.md); the players aim where it is at their cut, NJS × the lead farther.
NOTE_Z_AT_TIME = Z_ARRIVE
HEAD_Z = -0.32
EYE_Y = 0.935  # the headset's height over the player's (eval_head)
# The hand's place at the cut relative to the body's shoulder, in player heights H (note x, y in m): a linear fit
# on the 4 BSOR replays' good cuts (benchmarks/world_arm.py: R² 0.86–0.88 across, 0.78–0.84 up; the
# cut direction moves the hand ≤ 0.024 H, so there is no lag along it), the two hands averaged and mirrored.
CUT_HAND = {"inward": 0.086, "x_per_x": 0.168, "y": -0.341, "y_per_y": 0.163, "z": 0.235}
# The share of the blade's turn that the hand's turn about the shoulder carries, at the mean arm_gain trait: in
# real Easy/Normal swings the shoulder → hand direction turns 0.54–0.64 as fast as the blade (0.34–0.37 in the
# ExpertPlus replay; benchmarks/world_arm.py); the world's Easy/Normal plays come out at 0.57–0.59 with this.
ARM_SHARE = 0.55
# How firmly a swing's extremes keep the cut's posture (per rad, against the task's metres; arm.solve). Judgement,
# checked on joint speeds (benchmarks/world_arm.py, the tracker's IK on both): the right arm's p99 on world
# Easy/Normal plays 364–716 °/s, on the real Easy/Normal replays 306–884; with no pull the angles the world
# interpolates reached 500–1 300.
SWING_PULL = 0.3
# The hilt at the cut stays within the straight arm (body.arm_length, 0.386 H from the shoulder): pulled in softly
# from REACH_KNEE of it toward REACH_MAX. Real replays keep reach p50 at 0.25–0.32 H and p90 at 0.35–0.38 H
# (benchmarks/physics.py --geometry), so the bulk of real-like motion is untouched.
REACH_KNEE, REACH_MAX = 0.85, 0.97
# Dodging walls (eval_head): a full-height wall over the head's lanes moves the head DODGE_X aside, a wall over
# the top layers makes it crouch CROUCH_Y (scaled by the player's height over 1.8 m). Judgement; the shared
# replays' maps hold no wall over the head, so no recording times them. What times them is a bound: no body
# drops faster than gravity (the virtual legs only push up) nor, standing, pushes sideways with much more than
# its weight, so a dodge's peak acceleration is at most 1 g. A minimum-jerk move of d in T peaks at
# MINJERK_PEAK · d / T², so a 0.55 m dodge takes ≥ 0.57 s and a 0.5 m crouch ≥ 0.54 s.
DODGE_X, CROUCH_Y = 0.55, 0.5
DODGE_ACC = 9.81  # m/s², the 1 g above
MINJERK_PEAK = 10.0 / np.sqrt(3.0)  # max |s''| of minjerk(τ) = 10τ³ − 15τ⁴ + 6τ⁵, at τ = 1/2 ± √3/6
# An aware player is fully aside DODGE_READY s before the wall's time; a late one starts moving DODGE_LATE s
# before it, too late to clear it.
DODGE_READY, DODGE_LATE = 0.25, 0.1
# Notes of one hand closer in time than GROUP_GAP are cut by one sweep of the blade (a stack, tower, slider or window):
# the game lets one swing cut any number of notes, each rated on that swing's angles (rating.py). The real replays'
# same-colour gaps fall in two bands with none between: ≤ 0.033 s (462 of the 3 633 in the 5 BSOR replays, stacks
# and sliders of king-for-a-day and jungle-fury ExpertPlus: both notes good and cut 0–78 ms apart, one sweep) and
# ≥ 0.103 s (streams: each its own swing). 0.07 s splits the empty band. The world's procedural maps keep a hand's
# notes ≥ 0.14 s apart (mapgen's min_hand_gap), so no world note joins another.
GROUP_GAP = 0.07
# A group's sweep turns from its arrow toward the line through its notes by at most SWEEP_TURN: the game counts an
# arrow's cut right within 60° of it (cuts.py direction_tolerance); half that is the turn, the other half is left
# for the player's direction error (judgement within the rule). An all-dot group sweeps along its line (a dot
# takes any direction). Notes less than SPAN_MIN from their group's centre make no line (1 cm: judgement, far
# below the 0.5–0.6 m between lanes and layers).
SWEEP_TURN = np.deg2rad(30.0)
SPAN_MIN = 0.01
DOWN = {1, 6, 7}
UP = {0, 4, 5}
# each cut direction's unit vector in the xy plane, from the one angle table: (sin θ, −cos θ) rounded to the
# lattice (0, ±1) before normalising, so the diagonals are exactly (±1, ±1)/√2 and every zero is +0
_DIR = np.rint(np.stack([np.sin(np.deg2rad(DIRECTION_ANGLE)), -np.cos(np.deg2rad(DIRECTION_ANGLE))], -1)) + 0.0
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


@dataclass(frozen=True)
class HandGeom:
    """One hand's swings of one map, with the features the players react to. Arrays (n,). A swing cuts one note,
    or a group of notes closer than GROUP_GAP (a stack, tower, slider or window): then its time and place are the
    group's centre and its cut sweeps along the group (:func:`_swings`)."""

    index: np.ndarray  # each swing's first note's position in the map's note order (its draws are that note's)
    time: np.ndarray
    x: np.ndarray  # m
    y0: np.ndarray  # m for a 1.8 m player (add height_offset)
    cut: np.ndarray  # (n, 2) unit cut direction in the xy plane (dots resolved by parity)
    gap_prev: np.ndarray  # s to the previous swing of this hand (inf for the first)
    gap_next: np.ndarray
    travel: np.ndarray  # m between this and the previous swing's place
    cross: np.ndarray  # bool: on the other hand's side
    angled: np.ndarray  # bool: diagonal, horizontal or angle offset
    load: np.ndarray  # recent density (notes/s, both hands, 8 s EMA): fatigue driver
    long_gap: np.ndarray  # bool: gap to the next swing long enough to rest
    bomb_after: np.ndarray  # bool: a bomb near this lane before the hand's next swing (a reset cue)


@dataclass(frozen=True)
class MapGeom:
    beatmap: Beatmap
    hands: tuple[HandGeom, HandGeom]
    reaction_time: float  # s a note is visible before its time (half jump)
    duration: float  # s of trajectory
    n_notes: int


def map_geometry(beatmap: Beatmap) -> MapGeom:
    """Per-hand swing geometry and features of ``beatmap`` (shared by every player of the map)."""
    n = beatmap.notes
    t_all = np.asarray(n.time, dtype=np.float64)
    # density load: notes per second over the past 8 s, EMA-like via a causal exponential kernel
    if len(t_all):
        dtm = t_all[:, None] - t_all[None, :]
        load = (np.where(dtm >= 0, np.exp(-dtm / 4.0), 0.0).sum(1)) / 4.0
    else:
        load = np.zeros(0)
    hands = tuple(_hand_geometry(beatmap, h, load) for h in (0, 1))
    end = max(float(beatmap.song_duration), float(t_all.max()) + 1.0 if len(t_all) else 2.0)
    return MapGeom(beatmap, hands, float(beatmap.jump_duration) / 2.0, end, int(len(t_all)))


def _hand_geometry(beatmap: Beatmap, h: int, load: np.ndarray) -> HandGeom:
    """One hand's swings of ``beatmap`` with their features: one swing per note, or per group of notes closer than
    GROUP_GAP (:func:`_swings`); ``load`` (N,) the density at every note."""
    n = beatmap.notes
    sw = _swings(n, np.nonzero((np.asarray(n.color) == h) & (np.asarray(n.kind) != 2))[0])
    idx, t, x, y0, d, ang = sw["index"], sw["time"], sw["x"], sw["y0"], sw["direction"], sw["angle"]
    # dots take the direction parity asks for: opposite of the previous swing's vertical sense
    cut = _DIR[np.clip(d, 0, 8)].copy()
    dots = np.nonzero(d == 8)[0]
    if len(dots):
        fam = np.where(np.isin(d, list(DOWN)), -1.0, np.where(np.isin(d, list(UP)), 1.0, 0.0))
        for i in dots:  # resolved sequentially: a run of dots alternates (few per map)
            prev = fam[i - 1] if i > 0 else 1.0
            fam[i] = -prev if prev != 0 else -1.0
            cut[i] = (0.0, fam[i])
    cut = _sweep(_turn(cut, ang), sw["line"], sw["span"] > SPAN_MIN, d == 8)
    gp = np.diff(t, prepend=-np.inf)
    gn = np.diff(t, append=np.inf)
    pos = np.stack([x, y0], -1)
    travel = np.r_[0.0, np.linalg.norm(np.diff(pos, axis=0), axis=1)] if len(t) else np.zeros(0)
    cross = (x > 0.05) if h == 0 else (x < -0.05)
    angled = (~np.isin(d, (0, 1, 8))) | (np.abs(ang) > 1e-6)
    bt, bx = np.asarray(beatmap.bombs.time, dtype=np.float64), np.asarray(beatmap.bombs.x, dtype=np.float64)
    dtb = bt[None, :] - t[:, None]  # (n, B)
    bomb_after = (
        ((dtb > 0) & (dtb < np.minimum(gn, 0.8)[:, None]) & (np.abs(bx[None, :] - sw["lane"][:, None]) <= 1.0)).any(1)
        if len(bt)
        else np.zeros(len(t), bool)
    )
    return HandGeom(idx, t, x, y0, cut, gp, gn, travel, cross, angled, load[idx], gn > 1.4, bomb_after)


def _swings(n: ColorNotes, idx: np.ndarray) -> dict:
    """The swings of one hand's notes ``idx`` (time order): each note whose gap to the hand's previous note is
    GROUP_GAP or more starts a swing, the closer ones join it. Per swing (arrays (S,)): its first note's ``index``;
    the group's mean ``time``, place (``x`` m, ``y0`` m for a 1.8 m player) and ``lane``; the ``direction`` and
    ``angle`` offset of its first arrow (a dot, 8, if it has none); the ``line`` through its notes (S, 2: their
    places' principal axis, unit) and the ``span`` of the notes along it from their centre (m; 0 for a lone note).
    Map order within a group does not matter: a stack's notes share one time."""
    t = np.asarray(n.time, dtype=np.float64)[idx]
    lane = np.asarray(n.pos_x, dtype=np.float64)[idx]
    x = (lane - 1.5) * LANE_WIDTH
    py = np.asarray(n.pos_y, dtype=np.float64)[idx]
    lo = np.clip(np.floor(py), 0, 1).astype(int)
    ys = np.asarray(LAYER_Y)
    y0 = ys[lo] + (py - lo) * (ys[lo + 1] - ys[lo])
    d = np.asarray(n.direction, dtype=np.int64)[idx]
    ang = np.deg2rad(np.asarray(n.angle, dtype=np.float64)[idx])
    starts = np.flatnonzero(np.diff(t, prepend=-np.inf) >= GROUP_GAP)
    if len(starts) == len(t):  # no note joins another: the notes are the swings, as they are
        z = np.zeros(len(t))
        return {
            "index": idx,
            "time": t,
            "x": x,
            "y0": y0,
            "lane": lane,
            "direction": d,
            "angle": ang,
            "line": np.stack([z + 1.0, z], -1),
            "span": z,
        }
    size = np.diff(np.r_[starts, len(t)])

    def mean(v):
        return np.add.reduceat(v, starts) / size

    mx, my = mean(x), mean(y0)
    cxx, cyy, cxy = mean(x * x) - mx * mx, mean(y0 * y0) - my * my, mean(x * y0) - mx * my
    phi = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)  # the principal axis of the notes' places
    along = x * np.repeat(np.cos(phi), size) + y0 * np.repeat(np.sin(phi), size)
    # the first arrow of each swing (its first note when the swing is all dots)
    order = np.where(d != 8, np.arange(len(t)), len(t))
    first = np.minimum.reduceat(order, starts)
    pick = np.where(first < len(t), first, starts)
    return {
        "index": idx[starts],
        "time": mean(t),
        "x": mx,
        "y0": my,
        "lane": mean(lane),
        "direction": d[pick],
        "angle": ang[pick],
        "line": np.stack([np.cos(phi), np.sin(phi)], -1),
        "span": 0.5 * (np.maximum.reduceat(along, starts) - np.minimum.reduceat(along, starts)),
    }


def _sweep(cut: np.ndarray, line: np.ndarray, spread: np.ndarray, dot: np.ndarray) -> np.ndarray:
    """Each swing's cut direction (S, 2): where its notes ``spread`` along a ``line``, the sweep turns from the
    arrow toward it (by at most SWEEP_TURN; an all-dot group's all the way), so one blade sweep passes them all.
    The other swings keep ``cut`` as it is."""
    if not spread.any():  # no group (every world map): nothing turns
        return cut
    v = np.where(((line * cut).sum(-1) < 0)[:, None], -line, line)
    turn = np.arctan2(cut[:, 0] * v[:, 1] - cut[:, 1] * v[:, 0], (cut * v).sum(-1))  # from cut to the line
    turn = np.clip(turn, -np.where(dot, np.pi, SWEEP_TURN), np.where(dot, np.pi, SWEEP_TURN))
    return np.where(spread[:, None], _turn(cut, turn), cut)


def _turn(v: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """xy directions ``v`` (S, 2) turned by ``ang`` (S,) rad, counter-clockwise."""
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], -1)


def _soft_cap(x: np.ndarray, knee, cap) -> np.ndarray:
    """x below ``knee`` unchanged; above it, a tanh approach to ``cap`` (continuous in value and slope)."""
    w = np.maximum(cap - knee, 1e-9)
    return np.where(x > knee, knee + w * np.tanh((x - knee) / w), x)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def plan_hand(
    g: HandGeom,
    hand: int,
    P: dict,
    nd: np.ndarray,
    reaction_time: float,
    bomb_draw: np.ndarray | None = None,
    njs: float = 0.0,
) -> dict:
    """Keyframes of one hand for C plays: times (C,K), positions, blade directions, swing axes and
    segment rotations. ``P`` player traits (C,), ``nd`` note draws for this hand's notes (C, n, 6),
    ``bomb_draw`` (C,) uniforms: the play notices bomb resets when below its bomb awareness.

    The steps, in order: the load the player feels (:func:`_demand`), capacity misses (:func:`_misses`), timing
    and aim (:func:`_timing`), the hilt and blade at each cut (:func:`_cut_pose`), amplitudes (:func:`_amplitude`),
    the keyframes (:func:`_keyframes`) and the arm's joint angles at them (:func:`plan_hands`)."""
    return plan_hands([(g, hand, P, nd, reaction_time, bomb_draw, njs)])[0]


def plan_hands(jobs) -> list[dict]:
    """:func:`plan_hand` of several jobs ``(g, hand, P, nd, reaction_time, bomb_draw, njs)`` — the hands of many
    maps — with the arm's solves batched: per side, one call for every job's cuts and rest keyframes, then one for
    every job's swing extremes from their cuts' postures. ``arm.solve`` works element by element, so each job gets
    the bits it gets alone (tests/test_world.py checks it); fewer, larger calls cost less per pose."""
    pre = [_hand_targets(*job) for job in jobs]
    q1 = _solve_many([(p["side"], p["h"], p["pos1"], p["blade1"], None) for p in pre], 0.0)
    for p, q in zip(pre, q1):
        p["q_cut"], p["q_rest"] = q[:, : p["n"]], q[:, p["n"] :]  # (C, n, 7) at the cuts
    # each swing's extremes start from its cut's posture and stay near it: a swing moves the joints it needs
    q2 = _solve_many(
        [(p["side"], p["h"], p["pos2"], p["blade2"], np.concatenate([p["q_cut"], p["q_cut"]], 1)) for p in pre],
        SWING_PULL,
    )
    return [_hand_plan(p, q) for p, q in zip(pre, q2)]


def _hand_targets(
    g: HandGeom,
    hand: int,
    P: dict,
    nd: np.ndarray,
    reaction_time: float,
    bomb_draw: np.ndarray | None = None,
    njs: float = 0.0,
) -> dict:
    """Everything of one hand's plan up to the arm: keyframes, the cuts, and the arm's two batches of targets
    (hilts ``pos1``/``pos2`` from the shoulder, blades ``blade1``/``blade2``: the cuts and rest keyframes, then the
    back-swings and follow-throughs)."""
    side = -1.0 if hand == 0 else 1.0
    d = _demand(g, hand, P, nd.shape[0], reaction_time)
    miss, ratio = _misses(g, P, nd, d, side)
    t_cut, err, cut = _timing(g, P, nd, d, ratio)
    hilt, u0, pivot, a, dirn = _cut_pose(g, P, d["note"], err, cut, miss, t_cut, side, njs)
    amp = _amplitude(P, nd, g, cut, t_cut, d["k"], bomb_draw)
    share = ARM_SHARE * d["col"]("arm_gain") / 0.10  # the arm carries a share of the blade's turn (ARM_SHARE)
    tb, tf = amp["tb"], amp["tf"]
    ends = {
        "p_back": pivot + _rodrigues(hilt - pivot, a, -dirn * share * tb),
        "p_follow": pivot + _rodrigues(hilt - pivot, a, dirn * share * tf),
        "u_back": _rodrigues(u0, a, -dirn * tb),
        "u_follow": _rodrigues(u0, a, dirn * tf),
    }
    T, Pk, U, swing_seg = _keyframes(g, P, amp["t_back"], amp["t_follow"], ends, side)
    K = T.shape[1]
    sw = np.nonzero(np.concatenate([[False], swing_seg, [False]])[:-1])[0]  # one swing segment per note
    rest = np.setdiff1d(np.arange(K), np.concatenate([sw, sw + 1]))
    shoulder = pivot  # the shoulder (C, 1, 3) at rest
    return {
        "side": side,
        "h": P["height"][:, None],
        "shoulder": shoulder,
        "n": hilt.shape[1],
        "T": T,
        "sw": sw,
        "rest": rest,
        "wc": tb / amp["total"],
        "miss": miss,
        "scale": amp["scale"],
        "cut_time": t_cut,
        "pos1": np.concatenate([hilt - shoulder, Pk[:, rest] - shoulder], 1),
        "blade1": np.concatenate([u0, U[:, rest]], 1),
        "pos2": np.concatenate([ends["p_back"] - shoulder, ends["p_follow"] - shoulder], 1),
        "blade2": np.concatenate([ends["u_back"], ends["u_follow"]], 1),
    }


def _solve_many(items: list, pull: float) -> list[np.ndarray]:
    """``arm.solve`` of many target sets ``(side, h (C, 1), pos (C, m, 3), blade (C, m, 3), start (C, m, 7) or
    None)``, one call per side over all of them flattened; joint angles (C, m, 7) per set."""
    out: list = [None] * len(items)
    for side in (-1.0, 1.0):
        idx = [i for i, it in enumerate(items) if it[0] == side]
        sizes = [items[i][2].shape[0] * items[i][2].shape[1] for i in idx]
        if not idx:
            continue
        if sum(sizes) == 0:
            for i in idx:
                out[i] = np.zeros(items[i][2].shape[:2] + (7,))
            continue
        pos = np.concatenate([items[i][2].reshape(-1, 3) for i in idx])
        blade = np.concatenate([items[i][3].reshape(-1, 3) for i in idx])
        h = np.concatenate([np.broadcast_to(items[i][1], items[i][2].shape[:2]).reshape(-1) for i in idx])
        start = None if items[idx[0]][4] is None else np.concatenate([items[i][4].reshape(-1, 7) for i in idx])
        q = _solve_distinct(pos, blade, side, h, start, pull)
        for i, lo, hi in zip(idx, np.cumsum([0] + sizes[:-1]), np.cumsum(sizes)):
            out[i] = q[lo:hi].reshape(items[i][2].shape[:2] + (7,))
    return out


def _solve_distinct(pos, blade, side: float, h, start, pull: float) -> np.ndarray:
    """``arm.solve`` of flat targets (M, 3), (M, 3), heights (M,) and starts (M, 7) or None, solving each distinct
    target once (bit for bit: a play's rest keyframes all ask for its one rest pose, a sixth of the cuts' and rests'
    targets on tiny's maps). ``arm.solve`` works target by target, so a target's angles do not depend on the others."""
    cols = [pos, blade, h[:, None]] + ([] if start is None else [start])
    rows = np.ascontiguousarray(np.concatenate(cols, 1))
    _, first, again = np.unique(
        rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel(),
        return_index=True,
        return_inverse=True,
    )
    q = arm.solve(pos[first], blade[first], side, h[first], start=None if start is None else start[first], pull=pull)
    return q[again.reshape(-1)]


def _hand_plan(p: dict, q_ends: np.ndarray) -> dict:
    """A hand's plan from its targets and solved joint angles: the segments (C, K-1, 21: start, chord, bend toward
    the cut) and the hand's x at their ends (C, K-1, 2)."""
    T, sw, n, q_cut = p["T"], p["sw"], p["n"], p["q_cut"]
    C, K = T.shape
    QK = np.empty((C, K, 7))
    QK[:, p["rest"]] = p["q_rest"]
    QK[:, sw], QK[:, sw + 1] = q_ends[:, :n], q_ends[:, n:]
    # a swing passes through its cut: the joint-space chord bends (4w(1 − w), as the profile w runs 0 → 1) so that
    # it is at q_cut where the blade's profile reaches the cut
    wc = p["wc"][..., None]
    via = np.zeros((C, K - 1, 7))
    via[:, sw] = (q_cut - QK[:, sw] - wc * (QK[:, sw + 1] - QK[:, sw])) / np.maximum(4.0 * wc * (1.0 - wc), 0.3)
    seg = np.concatenate([QK[:, :-1], QK[:, 1:] - QK[:, :-1], via], -1)
    x = p["shoulder"][..., 0] + arm.forward(QK, p["side"], p["h"], np.zeros(3))[0][..., 0]  # (C, K)
    return {
        "T": T,
        "seg": seg,
        "x": np.stack([x[:, :-1], x[:, 1:]], -1),
        "miss": p["miss"],
        "scale": p["scale"],
        "cut_time": p["cut_time"],
    }


def _demand(g: HandGeom, hand: int, P: dict, C: int, reaction_time: float) -> dict:
    """What weighs on the hand at each note: weak hand × fatigue (``k``, (C, n)), the share of the reaction time
    the player lacks (``short_rt``, (C, 1)), the notes' places for the player's height (``note``, (C, n, 3)) and
    ``col`` (a trait as a (C, 1) column)."""
    n = len(g.time)

    def col(key: str) -> np.ndarray:  # a trait as a (C, 1) column
        return P[key][:, None]

    weak = 1.0 + col("weakness") * (col("weak_hand") == hand)  # (C, 1)
    fat = 1.0 + col("fatigue_rate") * np.maximum(0.0, g.load[None, :] - 3.0)  # (C, n)
    short_rt = np.maximum(0.0, (col("reaction_need") - reaction_time) / col("reaction_need"))  # (C, 1)
    hoff = height_offset(P["height"])[:, None]  # (C, 1)
    note = np.stack(
        [np.broadcast_to(g.x, (C, n)), g.y0[None, :] + hoff, np.broadcast_to(NOTE_Z_AT_TIME + HEAD_Z, (C, n))], -1
    )  # (C, n, 3)
    return {"col": col, "k": weak * fat, "short_rt": short_rt, "note": note}


def _misses(g: HandGeom, P: dict, nd: np.ndarray, d: dict, side: float) -> tuple[np.ndarray, np.ndarray]:
    """Capacity misses (C, n) bool and the travel speed needed over the speed available (C, n)."""
    C, col, k, short_rt = nd.shape[0], d["col"], d["k"], d["short_rt"]
    # -- capacity: hand travel speed needed vs available; crossovers; reaction time
    v_need = g.travel[None, :] / np.maximum(np.minimum(g.gap_prev, 10.0)[None, :], 1e-3)  # (C, n)
    ratio = v_need / (col("hand_speed") / k)
    # pattern demands against the player's capacities: steep (near-deterministic) thresholds
    stream_rate = 1.0 / np.maximum(np.minimum(g.gap_prev, g.gap_next), 1e-3)[None, :]  # notes/s, this hand
    vertical = np.degrees(np.arccos(np.clip(np.abs(g.cut[:, 1]), 0.0, 1.0)))  # 0 up/down … 90 sideways
    turn = (
        np.r_[0.0, np.degrees(np.arccos(np.clip(-(g.cut[1:] * g.cut[:-1]).sum(-1), -1.0, 1.0)))]
        if len(g.time)
        else np.zeros(0)
    )  # 0 = clean reversal
    pressure = np.clip(0.45 / np.maximum(np.minimum(g.gap_prev, 10.0), 1e-3), 0.3, 2.0)  # time to think
    tech = ((vertical + 0.5 * turn) * pressure)[None, :]
    p_stream = _sigmoid(12.0 * (stream_rate / (col("stream_cap") / k) - 1.0))
    p_jump = _sigmoid(12.0 * (ratio - 1.0))
    p_tech = _sigmoid(12.0 * (tech / col("tech_cap") - 1.0))
    # reach: notes farther from the shoulder than arm + usable blade are hard to get to
    shoulder = np.stack([side * 0.18 + P["lean_x"], 0.82 * P["height"], np.full(C, -0.3)], -1)[:, None, :]
    far = np.maximum(0.0, np.linalg.norm(d["note"] - shoulder, axis=-1) / (col("reach") + 0.45) - 1.0)
    p_base = _sigmoid(
        -5.8 + 3.0 * g.cross[None, :] * (1.0 - col("cross_skill")) + 6.0 * short_rt**2 + 1.5 * (k - 1.0) + 25.0 * far
    )
    p_miss = 1.0 - (1.0 - p_base) * (1.0 - p_stream) * (1.0 - p_jump) * (1.0 - p_tech)
    return nd[..., 4] < p_miss, ratio


def _timing(g: HandGeom, P: dict, nd: np.ndarray, d: dict, ratio: np.ndarray):
    """Cut times (C, n), aim errors (C, n, 3) and the cut directions with their errors (C, n, 3)."""
    C, n, col, k = nd.shape[0], len(g.time), d["col"], d["k"]
    t_sd = col("timing_sd") * k * (1.0 + 2.0 * d["short_rt"]) * (1.0 + np.maximum(0.0, ratio - 0.8))
    t_cut = g.time[None, :] + col("anticipation") + t_sd * nd[..., 0]
    # errors never reorder a hand's swings: keep cuts ≥ 50 ms apart (vectorised running max)
    step = 0.05 * np.arange(n)
    t_cut = np.maximum.accumulate(t_cut - step, axis=1) + step
    s_sd = col("spatial_sd") * k
    err = np.stack([s_sd * nd[..., 1], s_sd * nd[..., 2], np.zeros((C, n))], -1)  # (C, n, 3)
    d_sd = np.deg2rad(col("dir_sd")) * k * np.where(g.angled, 1.6, 1.0)[None, :] * np.where(g.cross, 1.5, 1.0)[None, :]
    ang = d_sd * nd[..., 3]
    cc, ss = np.cos(ang), np.sin(ang)
    cut = np.stack(
        [
            cc * g.cut[None, :, 0] - ss * g.cut[None, :, 1],
            ss * g.cut[None, :, 0] + cc * g.cut[None, :, 1],
            np.zeros((C, n)),
        ],
        -1,
    )  # (C, n, 3)
    return t_cut, err, cut


def _cut_pose(g: HandGeom, P: dict, note, err, cut, miss, t_cut, side: float, njs: float):
    """At each cut: the hilt (C, n, 3) and blade (C, n, 3), the shoulder at rest (C, 1, 3), the swing axis
    (C, n, 3) and the sense (C, n) in which turning about it moves the tip along the cut."""
    C, n = t_cut.shape

    def col(key: str) -> np.ndarray:  # a trait as a (C, 1) column
        return P[key][:, None]

    # hilt at the cut: where real players' hands are at theirs, relative to the body's shoulder in player heights
    h = P["height"][:, None]
    c = CUT_HAND
    hilt = (
        np.stack(
            [
                col("lean_x") + side * (SHOULDER_WIDTH / 2 - c["inward"]) * h + c["x_per_x"] * h * note[..., 0],
                (EYE_Y - (EYE - SHOULDER) + c["y"]) * h + c["y_per_y"] * h * note[..., 1] + col("posture_y"),
                np.broadcast_to(HEAD_Z - HEADSET_FORWARD, (C, n)) + c["z"] * h,
            ],
            -1,
        )
        + err
    )  # (C, n, 3)
    # within the arm's reach (soft from REACH_KNEE of the straight arm): the blade then aims from there
    pivot = rest_shoulder(P, side)[:, None, :]  # (C, 1, 3)
    reach = np.linalg.norm(hilt - pivot, axis=-1, keepdims=True)
    arm_len = arm_length(1.0) * h[..., None]
    hilt = pivot + (hilt - pivot) * _soft_cap(reach, REACH_KNEE * arm_len, REACH_MAX * arm_len) / reach
    aim = note + err
    aim[..., 2] += njs * (g.time[None, :] - t_cut)  # where the note is at the cut
    u0 = _unit(aim - hilt)  # (C, n, 3) blade at the cut
    a = _unit(np.cross(u0, cut))
    ref = np.array([1.0, 0.35, 0.05])
    a = np.where(((a * ref).sum(-1) < 0)[..., None], -a, a)  # canonical sign (x axis of the hand)
    # (after canonicalising, rotating by +φ about a moves the tip along `cut` iff (a×u0)·cut > 0)
    dirn = np.sign((np.cross(a, u0) * cut).sum(-1))
    dirn = np.where(dirn == 0, 1.0, dirn)  # (C, n)
    # a whiff: the whole swing passes beside the note (outward, 0.6 m along the swing axis)
    off = 0.6 * a * (np.sign((a[..., 0:1]) * side + 1e-9))
    hilt = hilt + miss[..., None] * off
    u0 = np.where(miss[..., None], _unit(aim + off - hilt), u0)
    return hilt, u0, pivot, a, dirn


def _amplitude(P: dict, nd: np.ndarray, g: HandGeom, cut, t_cut, k, bomb_draw) -> dict:
    """Back-swing and follow-through angles (C, n) — preferred, shrunk to what the swing rate allows in the
    available time — and when each swing starts and ends."""
    C = nd.shape[0]

    def col(key: str) -> np.ndarray:  # a trait as a (C, 1) column
        return P[key][:, None]

    gap_p = np.diff(t_cut, axis=1, prepend=-np.inf)
    gap_n = np.diff(t_cut, axis=1, append=np.inf)
    tb = np.deg2rad(col("backswing")) * np.exp(0.08 * nd[..., 5])  # (C, n)
    tf = np.deg2rad(col("followthrough")) * np.exp(0.08 * nd[..., 5])
    # bomb resets: a player who notices the bomb stops the follow-through short (and resets up);
    # one who does not swings on through where the bomb will be
    aware = (np.zeros(C) if bomb_draw is None else np.asarray(bomb_draw)) < P["bomb_awareness"]  # (C,)
    tf = np.where(g.bomb_after[None, :] & aware[:, None], 0.55 * tf, tf)
    # in flowing pairs the follow-through of one swing is the back-swing of the next: share the extreme
    flow = -(cut[:, 1:, :2] * cut[:, :-1, :2]).sum(-1)  # (C, n-1) in [-1, 1]
    f = np.clip((flow - 0.3) / 0.5, 0.0, 1.0)
    m = 0.5 * (tf[:, :-1] + tb[:, 1:])
    tf = np.concatenate([tf[:, :-1] + f * (m - tf[:, :-1]), tf[:, -1:]], 1)
    tb = np.concatenate([tb[:, :1], tb[:, 1:] + f * (m - tb[:, 1:])], 1)
    total = tb + tf
    omega = np.deg2rad(col("swing_rate")) / k  # rad/s peak
    d_pref = 1.875 * total / (0.8 * omega)
    tau_c = np.interp(tb / total, _S, _TAU)  # where on the profile the cut falls
    # each gap is shared between the follow-through before it, the recovery and the back-swing after
    # it; a flowing pair (reversed cut direction) needs little recovery, a reset or a turn needs more
    share = 0.45 * (0.3 + 0.7 * (1.0 + flow) / 2.0)
    share_p = np.concatenate([np.full((C, 1), 0.45), share], 1)
    share_n = np.concatenate([share, np.full((C, 1), 0.45)], 1)
    D = np.minimum(
        d_pref, np.minimum(share_p * np.minimum(gap_p, 20.0) / tau_c, share_n * np.minimum(gap_n, 20.0) / (1.0 - tau_c))
    )
    scale = np.minimum(1.0, omega * D / (1.875 * total))
    tb, tf = tb * scale, tf * scale
    t_back = t_cut - tau_c * D
    return {"tb": tb, "tf": tf, "total": tb + tf, "scale": scale, "t_back": t_back, "t_follow": t_back + D}


def _keyframes(g: HandGeom, P: dict, t_back, t_follow, ends: dict, side: float):
    """Keyframe times (C, K), hilts (C, K, 3), blades (C, K, 3) and which segments are swings (K-1,):
    [rest0] + per note [back, follow, (restA, restB if long gap)] + [rest_end]."""
    C, n = t_back.shape
    # -- rest pose for idle gaps and the start/end
    rest_p = np.stack([P["lean_x"] + side * 0.24, 0.55 * P["height"] + P["posture_y"], np.full(C, -0.28)], -1)  # (C, 3)
    rest_u = _unit(np.array([side * 0.15, -0.45, 0.88]))
    slots = 4
    KT = np.empty((C, n, slots))
    KP = np.empty((C, n, slots, 3))
    KU = np.empty((C, n, slots, 3))
    KT[..., 0], KT[..., 1] = t_back, t_follow
    KT[..., 2] = t_follow + 0.4
    nxt_back = np.concatenate([t_back[:, 1:], np.full((C, 1), np.inf)], 1)
    KT[..., 3] = np.minimum(nxt_back - 0.4, t_follow + 1e3)
    KP[..., 0, :], KP[..., 1, :] = ends["p_back"], ends["p_follow"]
    KP[..., 2, :] = KP[..., 3, :] = rest_p[:, None, :]
    KU[..., 0, :], KU[..., 1, :] = ends["u_back"], ends["u_follow"]
    KU[..., 2, :] = KU[..., 3, :] = rest_u
    keep = np.ones((n, slots), bool)
    keep[:, 2:] = g.long_gap[:, None]
    keep = keep.reshape(-1)
    swing_seg = np.zeros((n, slots), bool)
    swing_seg[:, 0] = True  # back → follow is a swing
    swing_seg = swing_seg.reshape(-1)[keep]
    T = np.concatenate([np.full((C, 1), -1e3), KT.reshape(C, -1)[:, keep], np.full((C, 1), 1e6)], 1)
    Pk = np.concatenate([rest_p[:, None], KP.reshape(C, -1, 3)[:, keep], rest_p[:, None]], 1)
    U = np.concatenate(
        [np.broadcast_to(rest_u, (C, 1, 3)), KU.reshape(C, -1, 3)[:, keep], np.broadcast_to(rest_u, (C, 1, 3))], 1
    )
    if n:
        T[:, 0] = T[:, 1] - 0.8  # leave the rest pose 0.8 s ahead
    T = np.maximum.accumulate(T, axis=1)  # timing errors never reorder keyframes
    return T, Pk, U, swing_seg


def _segments(kf: dict, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each play's keyframe segment (C, F) at ``times`` (F,) and its minimum-jerk weight w (C, F, 1)."""
    T = kf["T"]
    C, K = T.shape
    off = np.arange(C)[:, None] * 4e6  # per-row searchsorted, rows kept apart
    seg = np.searchsorted((T + off).ravel(), (times[None, :] + off).ravel(), side="right").reshape(C, -1)
    seg = np.clip(seg - np.arange(C)[:, None] * K - 1, 0, K - 2)  # (C, F)
    start = T[np.arange(C)[:, None], seg]
    length = np.maximum(T[np.arange(C)[:, None], seg + 1] - start, 1e-6)
    return seg, minjerk(np.clip((times[None, :] - start) / length, 0.0, 1.0))[..., None]


def eval_hand(kf: dict, times: np.ndarray, segments: tuple | None = None) -> np.ndarray:
    """Joint angles (C, F, 7) of one arm at ``times`` (F,) from its keyframe segments (one gather), each
    within its range. ``segments``: :func:`_segments` of these times, when the caller has them."""
    seg, w = _segments(kf, times) if segments is None else segments
    C, K1 = kf["seg"].shape[:2]
    rows = (seg + K1 * np.arange(C)[:, None]).reshape(-1)  # each frame's segment among all plays' segments
    S = np.take(kf["seg"].reshape(C * K1, 21), rows, axis=0).reshape(seg.shape + (21,))  # (C, F, 21)
    q = S[..., 0:7] + w * S[..., 7:14]
    q += 4.0 * w * (1.0 - w) * S[..., 14:21]  # in place, the same sums in the same order
    return np.clip(q, arm.LOWER, arm.UPPER, out=q)


def hand_x(kf: dict, times: np.ndarray, segments: tuple | None = None) -> np.ndarray:
    """The hand's x (C, F) between its keyframes' (the head's cue; cheaper than the arm at every frame)."""
    seg, w = _segments(kf, times) if segments is None else segments
    x = kf["x"][np.arange(seg.shape[0])[:, None], seg]  # (C, F, 2): start, end
    return x[..., 0] + w[..., 0] * (x[..., 1] - x[..., 0])


def dodge_time(distance: np.ndarray) -> np.ndarray:
    """The shortest minimum-jerk move over ``distance`` m whose peak acceleration is DODGE_ACC (s; 0.2 s where
    the distance is 0, so a box that moves nothing still has a ramp)."""
    d = np.asarray(distance, np.float64)
    return np.where(d > 0, np.sqrt(MINJERK_PEAK * d / DODGE_ACC), 0.2)


def _smooth_box(t, start, end, ramp):
    """1 inside [start, end], minimum-jerk ramps of ``ramp`` s outside; broadcasting."""
    up = minjerk(np.clip((t - (start - ramp)) / ramp, 0.0, 1.0))
    down = minjerk(np.clip(((end + ramp) - t) / ramp, 0.0, 1.0))
    return up * down


def eval_head(
    geom: MapGeom, P: dict, pdraw: np.ndarray, wdraw: np.ndarray, hands_x: np.ndarray, times: np.ndarray
) -> np.ndarray:
    """Head poses (C, F, 7): sway, a little hand following, dodging and crouching under walls."""
    t = times[None, :]
    amp, fr = P["sway_amp"][:, None], P["sway_freq"][:, None]
    ph1, ph2 = 2 * np.pi * pdraw[:, 0:1], 2 * np.pi * pdraw[:, 1:2]
    x = P["lean_x"][:, None] + amp * np.sin(2 * np.pi * fr * t + ph1) + 0.12 * hands_x
    y = (EYE_Y * P["height"])[:, None] + 0.3 * amp * np.sin(2 * np.pi * 1.7 * fr * t + ph2)
    z = HEAD_Z + 0.5 * amp * np.sin(2 * np.pi * 0.7 * fr * t + ph2 + 1.0) + np.zeros_like(x)
    w = geom.beatmap.walls
    if len(w):
        wt, wd = np.asarray(w.time), np.asarray(w.duration)
        wx, wy, ww, wh = (np.asarray(v) for v in (w.x, w.y, w.w, w.h))
        left_edge = (wx - 2) * LANE_WIDTH
        right_edge = left_edge + ww * LANE_WIDTH
        covers_head = (left_edge < 0.25) & (right_edge > -0.25)
        full = covers_head & (wy <= 1) & (wy + wh >= 3)
        crouch = covers_head & (wy >= 2)
        dodge_x = np.where(full, np.where((left_edge + right_edge) / 2 < 0, DODGE_X, -DODGE_X), 0.0)  # (W,)
        dodge_y = np.where(crouch, -CROUCH_Y, 0.0)[None, :] * (P["height"] / HEIGHT_REF)[:, None]  # (C, W)
        ramp = dodge_time(np.maximum(np.abs(dodge_x)[None, :], np.abs(dodge_y)))  # (C, W)
        aware = wdraw < P["wall_awareness"][:, None]  # (C, W) reacts in time
        aside = np.where(aware, wt[None, :] - DODGE_READY, wt[None, :] - DODGE_LATE + ramp)  # (C, W) fully aside
        box = _smooth_box(t[:, None, :], aside[..., None], (wt + wd)[None, :, None] + 0.05, ramp[..., None])
        side = box * dodge_x[None, :, None]  # (C, W, F); overlapping walls: the
        x = x + side.clip(min=0.0).max(1) + side.clip(max=0.0).min(1)  # farthest move each way, not their sum
        y = y + (box * dodge_y[..., None]).min(1)
    yaw = 0.6 * (x - P["lean_x"][:, None])
    pitch = 0.12  # the same at every frame: its sine and cosine once (the numbers numpy gives frame by frame)
    cy, sy, cp, sp = np.cos(yaw / 2), np.sin(yaw / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    q = np.stack([cy * sp, sy * cp, -sy * sp, cy * cp], -1)  # yaw about y then pitch about x
    return np.concatenate([np.stack([x, y, z], -1), q], -1)


def frame_times(geom: MapGeom) -> np.ndarray:
    return np.arange(int(np.ceil(geom.duration * RATE)) + 1, dtype=np.float64) / RATE


def shoulder_offset(height: np.ndarray, side: float) -> np.ndarray:
    """The shoulder (C, 1, 3) on ``side`` relative to the headset, for player heights (C, 1): the physics body's
    proportions (``generator/physics/body.py``), head rotation ignored as benchmarks/physics.py --geometry does."""
    return np.stack(
        np.broadcast_arrays(
            side * SHOULDER_WIDTH / 2 * height, -(EYE - SHOULDER) * height, np.full_like(height, -HEADSET_FORWARD)
        ),
        -1,
    )


def rest_shoulder(P: dict, side: float) -> np.ndarray:
    """Each play's shoulder (C, 3) on ``side`` (−1 left, +1 right) with the head at rest: the physics body's
    proportions (``generator/physics/body.py``: EYE − SHOULDER below the eyes, half SHOULDER_WIDTH to the side,
    HEADSET_FORWARD behind the headset) from eval_head's resting headset."""
    h = np.asarray(P["height"], np.float64)
    return np.stack(
        [
            P["lean_x"] + side * SHOULDER_WIDTH / 2 * h,
            (EYE_Y - (EYE - SHOULDER)) * h,
            np.full(len(h), HEAD_Z - HEADSET_FORWARD),
        ],
        -1,
    )


def generate(
    geom: MapGeom, P: dict, note_draws: np.ndarray, play_draws: np.ndarray, wall_draws: np.ndarray, every: int = 1
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Poses (C, F, 3, 7) and times (F,) for C plays of one map, plus per-hand plan diagnostics.

    ``note_draws`` (C, N, 6) in the map's note order, ``play_draws`` (C, 4), ``wall_draws`` (C, W).
    Each hand is its arm's forward kinematics (``generator.physics.arm``) at the joint angles the plan
    interpolates, from a shoulder that moves with the headset (head rotation ignored, as
    benchmarks/physics.py --geometry does). ``every`` > 1 is for callers that read the hands only at frames 0,
    every, 2·every, … (the training cache's keyframes): the arm runs there alone and the hands of the other frames
    are NaN, so nothing can read them by mistake; the frames computed are the same numbers as with ``every`` = 1.
    The head is complete at every frame.
    """
    return next(generate_many([(geom, P, note_draws, play_draws, wall_draws)], every))


def generate_many(items, every: int = 1):
    """:func:`generate` of several batches of plays ``(geom, P, note_draws, play_draws, wall_draws)`` (the maps of
    a world chunk), yielding (poses, times, plan info) per item in order. Every hand of every item is planned
    first, the arm's solves batched across them all (:func:`plan_hands`: the same bits as one by one); the frames
    are made one item at a time, when the caller asks for it, so only keyframes are held for all."""
    items = list(items)
    jobs = [
        (g, hand, P, nd[:, g.index], geom.reaction_time, pd[:, 2], float(geom.beatmap.njs))
        for geom, P, nd, pd, _ in items
        for hand, g in enumerate(geom.hands)
    ]
    plans = plan_hands(jobs)
    for i, (geom, P, nd, pd, wd) in enumerate(items):
        yield _frames(geom, P, nd.shape[0], pd, wd, plans[2 * i : 2 * i + 2], every)


def _frames(
    geom: MapGeom, P: dict, C: int, play_draws: np.ndarray, wall_draws: np.ndarray, kfs: list, every: int
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Poses (C, F, 3, 7), times and plan info of one map's plays from its two hands' plans (``generate``)."""
    times = frame_times(geom)
    F = len(times)
    kept = np.arange(0, F, every)
    info, rel, hx = {}, [], []
    h = np.asarray(P["height"], np.float64)[:, None]
    for hand, kf in enumerate(kfs):
        side = (-1.0, 1.0)[hand]
        seg, w = _segments(kf, times)  # once for all frames
        rel.append(_hand_poses(eval_hand(kf, times[kept], (seg[:, kept], w[:, kept])), side, h))
        hx.append(hand_x(kf, times, (seg, w)))
        info[hand] = kf
    out = np.full((C, F, 3, 7), np.nan)
    out[:, :, 0] = eval_head(geom, P, play_draws, wall_draws, (hx[0] + hx[1]) / 2.0, times)
    head = out[:, kept, 0, :3]
    for hand, (pos, quat) in enumerate(rel):
        side = (-1.0, 1.0)[hand]
        shoulder = head + shoulder_offset(h, side)
        # one sign per trajectory's chain of frames (matrix_to_quat returns w ≥ 0)
        flip = np.where((quat[:, 1:] * quat[:, :-1]).sum(-1, keepdims=True) < 0, -1.0, 1.0)
        quat = quat * np.concatenate([np.ones_like(flip[:, :1]), np.cumprod(flip, axis=1)], 1)
        out[:, kept, 1 + hand] = np.concatenate([shoulder + pos, quat], -1)
    return out, times, info


def _hand_poses(q: np.ndarray, side: float, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The controller's place from the shoulder (C, F, 3) and its quaternion (C, F, 4, w ≥ 0) at joint angles
    ``q`` (C, F, 7) of players of heights ``h`` (C, 1): the arm's forward kinematics once per run of frames with
    the same angles, bit for bit (a resting hand holds its angles: about a fifth of a world play's frames), and
    the same numbers as at every frame (both steps work frame by frame)."""
    C, F = q.shape[:2]
    bits = np.ascontiguousarray(q).view(np.int64)
    new = np.ones((C, F), bool)
    new[:, 1:] = (bits[:, 1:] != bits[:, :-1]).any(-1)
    run = np.cumsum(new.reshape(-1)) - 1  # each frame's run of equal angles
    first = np.flatnonzero(new)
    pos, mat = arm.forward(q.reshape(-1, 7)[first], side, np.broadcast_to(h, (C, F)).reshape(-1)[first], np.zeros(3))
    return pos[run].reshape(C, F, 3), matrix_to_quat(mat)[run].reshape(C, F, 4)
