"""Where every note, bomb and wall is at any moment: the game's jump, calibrated on real note motion.

Model (fitted on ``shared/data/note-motion``: 427 notes recorded in the game; residuals in
``benchmarks/RESULTS.md``):

* x: lane centre ``(pos_x − 1.5) · 0.6`` m, constant during the jump.
* y: every note starts its jump at ``JUMP_START_Y`` = 0.25 m (layer 0 of the floor grid, no height
  offset) and rises on a parabola under the gravity that brings it to its layer's end height
  ``(0.85, 1.40, 1.90)[layer] + clamp((height − 1.8)·0.5, −0.2, 0.6)`` exactly at its song time
  (the top of the parabola); afterwards it stays there.
* z: ``Z_ARRIVE − njs·(t − t_note) + head_z(t) · g(u)`` with ``u = 1 + (t − t_note)/hjd`` (0 at the
  jump's start, 1 at the note's time) and ``g(u) = 1.5·u − 0.5·u²`` (u clamped to [0, 1.5]): linear at
  the note jump speed, pulled toward the player's head z during the first half of the jump (the game's
  "move towards head"); ``hjd`` = jump distance / (2 · njs) seconds. Residuals: 0.2 mm mean, 1 cm max
  over 17 295 recorded frames, and the game's note centre at every cut on the four replays within 0.3 mm
  on average (``calibration.py``).
* rotation: ``R = Ry(a·ψ) · Rx(a·φ) · Rz(θ)``. θ rolls the note by its cut direction (+ the v3
  angle offset) so that the local −y axis points along the arrow (down = 0°, right = +90°,
  left = −90°, up = 180°, as the recorded quaternions show). ψ/φ turn the note's forward (+z) axis
  toward the head, whose height is first pulled 80 % of the way to the note's (so the pitch stays
  small), and ``a = clamp(1 + (t − t_note)/hjd, 0, 1)`` blends that look-at in as the note arrives
  (fitted: the gain is 0.60 / 0.76 / 0.92 at 0.20 / 0.12 / 0.04 s before the note, residual < 0.5°);
  the angles freeze at the note's time. The turn reaches 40° of yaw for outer lanes, so it matters for
  which swings touch the box.

Walls use the same lane grid: bottom ``0.1 + 0.6·layer + offset``, height ``0.6·h``, left edge
``(x − 2)·0.6``, width ``0.6·w``; their front face moves like a note without the head pull and the
box is ``njs · duration`` deep (no extra margin on the far face).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from generator.beatmap.jump import effective_njs
from generator.beatmap.types import Beatmap, direction_angle

# Sources of every constant: docs/TORCHSABER-RULES.md (game rules, note-motion recordings, replays).
LANE_WIDTH = 0.6  # lane spacing (m): note-motion x = (lane − 1.5)·0.6 on both sets
LAYER_END_Y = (0.85, 1.40, 1.90)  # for a 1.8 m player: GAME-FACTS, note-motion (bang, h 2.02 m)
HEIGHT_REF = 1.8
HEIGHT_GAIN = 0.5
OFFSET_MIN, OFFSET_MAX = -0.2, 0.6  # grid shift clamp((h − 1.8)·0.5, −0.2, 0.6): GAME-FACTS; bang's 0.111
JUMP_START_Y = 0.25  # fitted: 0.2500 m on both note-motion sets
Z_ARRIVE = 0.900  # fitted: note z at its song time, before the head pull (m)
HEAD_PULL = 1.0  # head-z gain of the pull
# The pull's shape g(u) = u + 0.5·u·(1 − u): least squares on bang-normal's 17 295 recorded frames gives
# z residual = 0.031 + 0.4987·hz·u − 0.4978·hz·u² against a linear pull (Z 0.869), i.e. exactly this
# with Z = 0.900; naughty-little-demon (held out) then fits to 0.00003 m mean, 0.002 m max.
WALL_BASE_Y = 0.1
WALL_LAYER_H = 0.6


def height_offset(height):
    """The game's vertical shift of the note grid for a player of ``height`` metres (0 if unknown): a float for
    one height, an array (float64) for an array of heights (the world's players)."""
    if height is None or np.ndim(height) == 0:
        if height is None or not math.isfinite(height):
            return 0.0
        return float(np.clip((height - HEIGHT_REF) * HEIGHT_GAIN, OFFSET_MIN, OFFSET_MAX))
    h = np.asarray(height, dtype=np.float64)
    return np.where(np.isfinite(h), np.clip((h - HEIGHT_REF) * HEIGHT_GAIN, OFFSET_MIN, OFFSET_MAX), 0.0)


def layer_end_y(pos_y: np.ndarray, offset: float) -> np.ndarray:
    """End-of-jump height of (possibly fractional) layers; linear outside 0-2 like the grid spacing."""
    ys = np.asarray(LAYER_END_Y)
    p = np.asarray(pos_y, dtype=np.float64)
    lo = np.clip(np.floor(p), 0, 1).astype(int)
    frac = p - lo
    return ys[lo] + frac * (ys[lo + 1] - ys[lo]) + offset


@dataclass(frozen=True)
class Tracks:
    """Per-object jump parameters (tensors (M,)); positions follow from :func:`positions`.

    In a scene of several heights (:func:`generator.torchsaber.scene.stack_rows`) the height's fields
    ``y_end`` and ``gravity`` are (J, M), one row per time row; the others stay (M,)."""

    time: torch.Tensor  # float64 song seconds of arrival
    x: torch.Tensor  # float32 m
    y_end: torch.Tensor  # float32 m
    gravity: torch.Tensor  # float32 m/s²
    roll: torch.Tensor  # float32 rad
    njs: float
    hjd: float  # half jump duration, seconds

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def take(self, index: torch.Tensor) -> Tracks:
        """Tracks of ``index`` (any shape, or a slice) along the object axis (the last): fields get that shape."""
        return Tracks(
            self.time[..., index],
            self.x[..., index],
            self.y_end[..., index],
            self.gravity[..., index],
            self.roll[..., index],
            self.njs,
            self.hjd,
        )


def jump_timing(beatmap: Beatmap, jump_distance: float | None = None) -> tuple[float, float]:
    """(njs, half jump seconds); a recorded jump distance (BSOR ``info.jumpDistance``) wins over the map's."""
    njs = effective_njs(beatmap.njs, beatmap.difficulty)
    jd = (
        jump_distance
        if (jump_distance is not None and math.isfinite(jump_distance) and jump_distance > 0)
        else beatmap.jump_distance
    )
    if jd and jd > 0:
        return njs, float(jd) / (2.0 * njs)
    return njs, float(beatmap.jump_duration) / 2.0


def _tracks(time, pos_x, pos_y, roll_deg, offset, njs, hjd, device) -> Tracks:
    y_end = layer_end_y(pos_y, offset)
    gravity = 2.0 * (y_end - JUMP_START_Y) / max(hjd, 1e-3) ** 2
    f32 = dict(dtype=torch.float32, device=device)
    return Tracks(
        time=torch.as_tensor(np.asarray(time, dtype=np.float64), dtype=torch.float64, device=device),
        x=torch.as_tensor((np.asarray(pos_x, dtype=np.float64) - 1.5) * LANE_WIDTH, **f32),
        y_end=torch.as_tensor(y_end, **f32),
        gravity=torch.as_tensor(gravity, **f32),
        roll=torch.as_tensor(np.deg2rad(roll_deg), **f32),
        njs=njs,
        hjd=hjd,
    )


def note_tracks(beatmap: Beatmap, height: float, jump_distance: float | None = None, device=None) -> Tracks:
    """Jump parameters of every colour note of ``beatmap`` for a player of ``height`` m."""
    n = beatmap.notes
    njs, hjd = jump_timing(beatmap, jump_distance)
    d = np.asarray(n.direction, dtype=np.int64)
    base = direction_angle(d)
    return _tracks(
        n.time, n.pos_x, n.pos_y, base + np.asarray(n.angle, dtype=np.float64), height_offset(height), njs, hjd, device
    )


def bomb_tracks(beatmap: Beatmap, height: float, jump_distance: float | None = None, device=None) -> Tracks:
    b = beatmap.bombs
    njs, hjd = jump_timing(beatmap, jump_distance)
    return _tracks(b.time, b.x, b.y, np.zeros(len(b)), height_offset(height), njs, hjd, device)


def head_pull(dt: torch.Tensor, hjd: float) -> torch.Tensor:
    """Share g(u) of the head's z that a note has taken on, ``dt`` seconds from its time (see module doc)."""
    u = torch.clamp(1.0 + dt / hjd, 0.0, 1.5)
    return u * (1.5 - 0.5 * u)


def positions(tr: Tracks, t: torch.Tensor, head_z: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Centre (..., 3) of objects ``tr`` (fields broadcastable to ``t``) at song times ``t`` (float64)
    for a head at depth ``head_z`` (same shape as ``t``); ``dim=0``: components first, (3, ...)."""
    dt64 = t - tr.time
    dt = dt64.to(torch.float32)
    z = Z_ARRIVE - tr.njs * dt + HEAD_PULL * head_z * head_pull(dt, tr.hjd)
    before = torch.clamp(dt, max=0.0).clamp(min=-tr.hjd)
    y = tr.y_end - 0.5 * tr.gravity * before * before
    x, y, z = torch.broadcast_tensors(tr.x, y, z)
    return torch.stack([x, y, z], dim=dim)


LOOK_HEAD_Y_PULL = 0.8  # head height pulled this far toward the note's before the look-at


def look_angles(
    tr: Tracks, t: torch.Tensor, centre: torch.Tensor, head: torch.Tensor, dim: int = -1
) -> tuple[torch.Tensor, torch.Tensor]:
    """Yaw ψ and pitch φ (radians, ...) that turn the note toward the head, already blended by the gain.

    ``centre`` and ``head`` (..., 3) at song times ``t`` (float64, broadcastable to centre[..., 0]);
    ``dim=0``: both components first, (3, ...).
    """
    dt = torch.clamp((t - tr.time).to(torch.float32), max=0.0)  # frozen once the note has arrived
    gain = torch.clamp(1.0 + dt / tr.hjd, 0.0, 1.0)
    (cx, cy, _), (hx, hy, hz) = centre.unbind(dim), head.unbind(dim)
    dx = cx - hx
    dy = (cy - hy) * (1.0 - LOOK_HEAD_Y_PULL)
    # depth from the head, at the frozen time
    dz = (Z_ARRIVE - tr.njs * dt + hz * (HEAD_PULL * head_pull(dt, tr.hjd) - 1.0)).clamp(min=0.05)
    yaw = torch.atan2(dx, dz)
    pitch = -torch.atan2(dy, torch.sqrt(dx * dx + dz * dz))
    return gain * yaw, gain * pitch


def to_note_frame(
    v: torch.Tensor,
    roll_cs: tuple[torch.Tensor, torch.Tensor],
    yaw: torch.Tensor | None = None,
    pitch: torch.Tensor | None = None,
) -> torch.Tensor:
    """World vectors ``v`` (..., 3) into the note frame: ``Rz(−θ) · Rx(−φ) · Ry(−ψ) · v``.

    ``roll_cs`` = (cos θ, sin θ); yaw/pitch broadcast to ``v[..., 0]`` (None: no look-at).
    """
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    if yaw is not None:
        cy, sy = torch.cos(yaw), torch.sin(yaw)
        x, z = cy * x - sy * z, sy * x + cy * z
        cp, sp = torch.cos(pitch), torch.sin(pitch)
        y, z = cp * y + sp * z, -sp * y + cp * z
    c, s = roll_cs
    return torch.stack([c * x + s * y, -s * x + c * y, z], dim=-1)


def note_frame_matrix(
    roll_cs: tuple[torch.Tensor, torch.Tensor],
    yaw: torch.Tensor,
    pitch: torch.Tensor,
    transposed: bool = False,
    leading: bool = False,
) -> torch.Tensor:
    """The world → note rotation of :func:`to_note_frame` as matrices (..., 3, 3): local = M @ v.

    ``transposed``: return Mᵀ, built contiguous (local = v @ Mᵀ; its columns are the note axes in world).
    ``leading``: the matrix axes first, (3, 3, ...)."""
    c, s = roll_cs
    cy, sy = torch.cos(yaw), torch.sin(yaw)
    cp, sp = torch.cos(pitch), torch.sin(pitch)
    spsy, spcy = sp * sy, sp * cy
    # A = Rx(−φ) · Ry(−ψ) has rows (cy, 0, −sy), (sp·sy, cp, sp·cy), (cp·sy, −sp, cp·cy); then Rz(−θ) with
    # rows (c, s, 0), (−s, c, 0), (0, 0, 1): M's rows are c·A0 + s·A1, −s·A0 + c·A1, A2 (entries written out:
    # one stack instead of nested ones)
    m = [
        c * cy + s * spsy,
        s * cp,
        s * spcy - c * sy,
        c * spsy - s * cy,
        c * cp,
        s * sy + c * spcy,
        cp * sy,
        -sp,
        cp * cy,
    ]
    if transposed:
        m = [m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]]
    if leading:
        e = torch.stack(torch.broadcast_tensors(*m), 0)
        return e.view(3, 3, *e.shape[1:])
    e = torch.stack(torch.broadcast_tensors(*m), -1)
    return e.view(*e.shape[:-1], 3, 3)


@dataclass(frozen=True)
class WallBoxes:
    """Axis-aligned wall boxes (tensors (W,)); the z extent moves with time. In a scene of several heights
    the height's fields ``y0`` and ``y1`` are (J, W), one row per time row (:meth:`row` picks one)."""

    time: torch.Tensor  # float64 start (front face at Z_ARRIVE)
    duration: torch.Tensor  # float64 seconds
    x0: torch.Tensor
    x1: torch.Tensor
    y0: torch.Tensor
    y1: torch.Tensor
    njs: float

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def take(self, index) -> WallBoxes:
        """The walls at ``index`` (indices or a slice) along the wall axis (the last)."""
        return WallBoxes(
            self.time[..., index],
            self.duration[..., index],
            self.x0[..., index],
            self.x1[..., index],
            self.y0[..., index],
            self.y1[..., index],
            self.njs,
        )

    def row(self, j: int) -> WallBoxes:
        """The boxes time row ``j`` meets: its own height's ``y0``/``y1`` in a scene of several heights."""
        if self.y0.dim() == 1:
            return self
        return replace(self, y0=self.y0[j], y1=self.y1[j])


def wall_boxes(beatmap: Beatmap, height: float, device=None) -> WallBoxes:
    w = beatmap.walls
    off = height_offset(height)
    njs = effective_njs(beatmap.njs, beatmap.difficulty)
    f32 = dict(dtype=torch.float32, device=device)
    x0 = (np.asarray(w.x, dtype=np.float64) - 2.0) * LANE_WIDTH
    y0 = WALL_BASE_Y + WALL_LAYER_H * np.asarray(w.y, dtype=np.float64) + off
    return WallBoxes(
        time=torch.as_tensor(np.asarray(w.time, dtype=np.float64), dtype=torch.float64, device=device),
        duration=torch.as_tensor(np.asarray(w.duration, dtype=np.float64), dtype=torch.float64, device=device),
        x0=torch.as_tensor(x0, **f32),
        x1=torch.as_tensor(x0 + LANE_WIDTH * np.asarray(w.w, dtype=np.float64), **f32),
        y0=torch.as_tensor(y0, **f32),
        y1=torch.as_tensor(y0 + WALL_LAYER_H * np.asarray(w.h, dtype=np.float64), **f32),
        njs=njs,
    )


def wall_z_range(walls: WallBoxes, index: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Front and back z of walls ``index`` at times ``t`` (same shape)."""
    dt = (t - walls.time[index]).to(torch.float32)
    front = Z_ARRIVE - walls.njs * dt
    back = front + walls.njs * walls.duration[index].to(torch.float32)
    return front, back
