"""Physics-tracked play: a body of the player's height follows 3p motion with force-limited servos.

Each 60 Hz frame, a few damped-least-squares IK iterations on a kinematic copy of the body turn the headset
and both controller poses (position + orientation; the head weighted above the hands; a small pull towards
a ready stance; the task error clamped per iteration so an unreachable target cannot make the solution
diverge) into joint targets. The dynamic body then follows them for 8 substeps of 1/480 s (implicitfast):
position servos with force limits, plus an inverse-dynamics feed-forward (``mj_inverse`` at the filtered
target accelerations) clamped to the same limits. The IK never sees the simulated state, so the whole target
trajectory is solved first and its finite-difference velocities and accelerations are filtered forwards and
backwards (zero phase): the play is known in advance, as a reference motion is to any tracking controller, and
a causal filter would make the feed-forward late (hand error on the shared Easy/Normal replays 2.9–5.7 cm with
it, 1.9–3.4 cm without; world Easy plays 9.4 → 8.2 cm; benchmarks/RESULTS.md, 2026-12-19). Nothing welds the
hands to the targets: torque limits, joint ranges, gravity and inertia make fast swings lag and out-of-reach
targets stay out of reach. What is recorded is the simulated body's headset and controller sites, never the
targets.

Constants from a MuJoCo tracking prototype measured on this project's 2-core machine (MuJoCo 4.1; sources:
MuJoCo's documentation and issues): dt 1/480 s, 8 substeps,
rotation weight 0.3, head weight 2–3× the hands (2.5 here). Changed from it, measured on 6 world plays per
level (benchmarks/physics.py): 5 IK iterations with λ = 0.2 (0.3 for the virtual legs) instead of 3 with
0.03 — the prototype's λ cycled with period 2 on an out-of-reach hand, and smaller λ made the IK targets jump
(0.9 rad in one frame at the 99th percentile), which saturated the servos (Easy: score drop 0.11 → 0.06).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from generator.errors import PhysicsError
from generator.physics.body import SITES, arm_length, build_model, servos
from generator.replay.features import matrix_to_quat, quat_to_matrix
from generator.replay.normalise import TARGET_HEIGHT, denormalise_poses, normalise_poses
from generator.replay.types import NoteEvents, Recording

FRAME_RATE = 60.0  # Hz: world plays, rollouts and resampled replays (generator/replay/resample.py)


@dataclass(frozen=True)
class TrackConfig:
    """Controller settings (sources in the module docstring unless stated)."""

    substeps: int = 8
    ik_iterations: int = 5
    damping: float = 0.2  # DLS λ (prototype: 0.03, which cycled with period 2 on an out-of-reach hand)
    root_damping: float = 0.3  # DLS λ of the 6 virtual-leg joints (larger: the IK moves the arms first)
    rot_weight: float = 0.3  # metres per radian in the task error
    roll_weight: float = 0.1  # share of a controller's rotation error about its blade that counts (below)
    head_weight: float = 2.5
    posture: float = 0.05  # pull towards READY, per joint; small against the task rows (weight ≥ 1)
    max_pos_step: float = 0.10  # m of task error per IK iteration (prototype: unclamped, errors diverged)
    max_rot_step: float = 0.5  # rad of task error per IK iteration
    velocity_cutoff_hz: float = 10.0  # one-pole filter on the IK's finite differences (spiky at 60 Hz in the prototype)
    zero_phase: bool = True  # run that filter forwards and backwards: 3 Hz keeps 0.92 of its amplitude and
    #                                 no lag; causal (False), 0.96 and a 9° lag
    feedforward: bool = True  # the clamped mj_inverse term (prototype: 2 Hz swings 4.3 cm with, 14.5 without)
    init_iterations: int = 200  # IK iterations that place the body on the first frame before it moves


# The ready stance the posture term pulls towards: elbows bent 90°, forearms forward (Beat Saber's guard).
READY = {"left_elbow": math.pi / 2, "right_elbow": math.pi / 2}


@dataclass(frozen=True)
class Tracked:
    """One tracked play, frame by frame (poses in the coordinates the targets came in)."""

    poses: np.ndarray  # (F, 3, 7) simulated headset + controllers, xyz + quat xyzw
    force: np.ndarray  # (F, nu) mean actuator force over the frame's substeps, N or N·m
    saturated: np.ndarray  # (F,) share of actuator-substeps at a force limit
    pos_error: np.ndarray  # (F, 3) cm between simulated and target position, per device
    rot_error: np.ndarray  # (F, 3) degrees between simulated and target orientation, per device
    blade_error: np.ndarray  # (F, 2) degrees between simulated and target blade directions (local +z), per hand
    reach: np.ndarray  # (F, 2) target controller distance from the simulated shoulder / the arm's length
    energy: float  # J: Σ |actuator force · joint speed| dt (positive and negative work)

    def summary(self) -> dict:
        """Per-play means: hand and head error, saturation, effort (mean squared force) and energy."""
        return {
            "hand_cm": float(self.pos_error[:, 1:].mean()),
            "head_cm": float(self.pos_error[:, 0].mean()),
            "hand_deg": float(self.rot_error[:, 1:].mean()),
            "head_deg": float(self.rot_error[:, 0].mean()),
            "blade_deg": float(self.blade_error.mean()),
            "hand_cm_in_reach": _masked_mean(self.pos_error[:, 1:], self.reach <= 1.0),
            "out_of_reach": float(np.mean(self.reach > 1.0)),
            "saturated": float(self.saturated.mean()),
            "effort": float(np.mean(self.force**2)),
            "energy": float(self.energy),
        }


def _masked_mean(values: np.ndarray, mask: np.ndarray) -> float:
    return float(values[mask].mean()) if mask.any() else float("nan")


class Tracker:
    """One body and its controller; :meth:`track` is deterministic (same poses → same result)."""

    def __init__(self, config: TrackConfig = TrackConfig(), height: float = TARGET_HEIGHT):
        import mujoco  # lazy: a heavy native library, loaded when a tracker is made, not when this is imported

        self._mj = mujoco
        self.config, self.height = config, float(height)
        self.model = build_model(self.height, 1.0 / (FRAME_RATE * config.substeps))
        m = self.model
        sv = servos()
        names = [m.joint(i).name for i in range(m.njnt)]
        self.kp = np.array([sv[n].kp for n in names])
        self.kv = np.array([sv[n].kv for n in names])
        self.force_lo, self.force_hi = m.actuator_forcerange[:, 0].copy(), m.actuator_forcerange[:, 1].copy()
        self.q_lo, self.q_hi = m.jnt_range[:, 0].copy(), m.jnt_range[:, 1].copy()
        self.ready = np.array([READY.get(n, 0.0) for n in names])
        self._damping = np.array([config.root_damping if n.startswith("root_") else config.damping for n in names])
        self.sites = np.array([m.site(s).id for s in SITES])
        self.shoulders = np.array([m.body(f"{side}_upper_arm").id for side in ("left", "right")])
        self.arm_length = arm_length(self.height)
        w = np.array([config.head_weight, 1.0, 1.0])
        self._row_weight = np.concatenate([np.repeat(w, 3), np.repeat(w * config.rot_weight, 3)])
        self._jac = np.zeros((2, 3, 3, m.nv))  # (pos/rot, site, xyz, nv)
        self._ik = mujoco.MjData(m)
        self.data = mujoco.MjData(m)
        self._no_constraint = int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)

    def _ik_solve(self, q: np.ndarray, pos: np.ndarray, mat: np.ndarray, iterations: int) -> np.ndarray:
        """Joint positions that bring the sites towards target positions (3, 3) and rotations (3, 3, 3)."""
        mj, m, d, c = self._mj, self.model, self._ik, self.config
        reg = np.diag(self._damping**2 + c.posture**2)
        blades = mat[1:, :, 2]  # target blade directions (local +z) of both hands
        for _ in range(iterations):
            d.qpos[:] = q
            mj.mj_kinematics(m, d)
            mj.mj_comPos(m, d)
            for i, sid in enumerate(self.sites):
                mj.mj_jacSite(m, d, self._jac[0, i], self._jac[1, i], int(sid))
            ep = _clamp_norm(pos - d.site_xpos[self.sites], c.max_pos_step)
            er = rotation_error(mat, d.site_xmat[self.sites].reshape(3, 3, 3))
            er[1:] -= (1.0 - c.roll_weight) * np.sum(er[1:] * blades, -1, keepdims=True) * blades
            er = _clamp_norm(er, c.max_rot_step)
            jac = self._jac.reshape(18, m.nv) * self._row_weight[:, None]
            err = np.concatenate([ep.ravel(), er.ravel()]) * self._row_weight
            lhs = jac.T @ jac + reg
            rhs = jac.T @ err + c.posture**2 * (self.ready - q)
            q = np.clip(q + np.linalg.solve(lhs, rhs), self.q_lo, self.q_hi)
        return q

    def track(self, poses: np.ndarray, times: np.ndarray) -> Tracked:
        """Follow poses (F, 3, 7) of a player of this body's height, centred on the head's median x/z, at 60 Hz
        ``times`` (F,)."""
        poses = check_motion(poses, times)
        mj, m, d = self._mj, self.model, self.data
        pos, mat = poses[:, :, :3], quat_to_matrix(poses[:, :, 3:])
        q = self._targets(pos, mat)
        vel, acc = self._rates(q)
        mj.mj_resetData(m, d)
        d.qpos[:] = q[0]
        mj.mj_forward(m, d)
        out = _Buffers(len(poses), m.nu)
        for k in range(len(poses)):
            self._frame(q[max(k - 1, 0)], q[k], vel[k], acc[k], out, k)
        if d.warning[mj.mjtWarning.mjWARN_BADQACC].number:  # MuJoCo reset the state mid-play
            raise PhysicsError(
                f"the simulation became unstable (NaN or huge accelerations) at "
                f"degree of freedom {d.warning[mj.mjtWarning.mjWARN_BADQACC].lastinfo}",
                field="poses",
            )
        return out.finish(pos, mat, self.arm_length)

    def _targets(self, pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
        """Joint targets (F, nv): the first frame's IK run to rest, then a few iterations a frame from the last."""
        c = self.config
        q = np.empty((len(pos), self.model.nv))
        q[0] = self._ik_solve(self.ready.copy(), pos[0], mat[0], c.init_iterations)
        for k in range(1, len(pos)):
            q[k] = self._ik_solve(q[k - 1], pos[k], mat[k], c.ik_iterations)
        return q

    def _rates(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filtered target velocities and accelerations (F, nv) over each frame's interval (frame k − 1 → k; the
        first frame holds still, so its raw differences are zero)."""
        alpha = 1.0 - math.exp(-2 * math.pi * self.config.velocity_cutoff_hz / FRAME_RATE)
        vel = np.zeros_like(q)
        vel[1:] = np.diff(q, axis=0) * FRAME_RATE
        vel = _one_pole(vel, alpha, self.config.zero_phase)
        acc = np.zeros_like(q)
        if self.config.zero_phase:
            acc[1:-1] = (vel[2:] - vel[:-2]) * (FRAME_RATE / 2)  # central: at the middle of frame k's interval
        else:
            acc[1:] = np.diff(vel, axis=0) * FRAME_RATE
        return vel, _one_pole(acc, alpha, self.config.zero_phase)

    def _frame(self, q0: np.ndarray, q1: np.ndarray, vel: np.ndarray, acc: np.ndarray, out: _Buffers, k: int) -> None:
        """Substeps from target q0 to q1 with the clamped feed-forward; record the frame's end state."""
        mj, m, d, s = self._mj, self.model, self.data, self.config.substeps
        d.qacc[:] = acc
        m.opt.disableflags |= self._no_constraint  # joint-limit forces are not the servos' to cancel
        mj.mj_inverse(m, d)
        m.opt.disableflags &= ~self._no_constraint
        ff = np.clip(d.qfrc_inverse, self.force_lo, self.force_hi) if self.config.feedforward else 0.0
        bias = (ff + self.kv * vel) / self.kp
        dt = m.opt.timestep
        for i in range(1, s + 1):
            d.ctrl[:] = q0 + (i / s) * (q1 - q0) + bias
            mj.mj_step(m, d)
            f = d.actuator_force
            out.force[k] += f
            out.saturated[k] += np.count_nonzero((f <= self.force_lo) | (f >= self.force_hi))
            out.energy += float(np.abs(f * d.qvel).sum()) * dt
        out.force[k] /= s
        out.saturated[k] /= s * m.nu
        mj.mj_kinematics(m, d)
        out.pos[k] = d.site_xpos[self.sites]
        out.shoulder[k] = d.xpos[self.shoulders]
        out.mat[k] = d.site_xmat[self.sites].reshape(3, 3, 3)


class _Buffers:
    """Per-frame arrays a track fills in."""

    def __init__(self, n_frames: int, nu: int):
        self.force = np.zeros((n_frames, nu))
        self.saturated = np.zeros(n_frames)
        self.pos = np.zeros((n_frames, 3, 3))
        self.mat = np.zeros((n_frames, 3, 3, 3))
        self.shoulder = np.zeros((n_frames, 2, 3))
        self.energy = 0.0

    def finish(self, pos: np.ndarray, mat: np.ndarray, arm: float) -> Tracked:
        err_r = np.linalg.norm(rotation_error(mat, self.mat), axis=-1)
        poses = np.concatenate([self.pos, matrix_to_quat(self.mat)], axis=-1)
        cos = np.sum(mat[:, 1:, :, 2] * self.mat[:, 1:, :, 2], axis=-1)
        reach = np.linalg.norm(pos[:, 1:] - self.shoulder, axis=-1) / arm
        return Tracked(
            poses,
            self.force,
            self.saturated,
            100.0 * np.linalg.norm(self.pos - pos, axis=-1),
            np.degrees(err_r),
            np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))),
            reach,
            self.energy,
        )


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """World-frame rotation vectors (..., 3) that turn rotation matrices ``current`` into ``target`` (the log
    map of target · currentᵀ; angle in [0, π])."""
    r = target @ np.swapaxes(current, -1, -2)
    w = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    sin = np.sqrt(np.maximum(1.0 - cos * cos, 0.0))
    scale = np.where(sin > 1e-6, angle / np.maximum(2.0 * sin, 1e-12), 0.5)
    return w * scale[..., None]


def _one_pole(x: np.ndarray, alpha: float, zero_phase: bool) -> np.ndarray:
    """The one-pole low-pass y_k = y_(k−1) + α (x_k − y_(k−1)) along axis 0, then (zero_phase) once more
    backwards in time, which cancels its lag."""
    y = np.array(x, np.float64, copy=True)
    for k in range(1, len(y)):
        y[k] += (1.0 - alpha) * (y[k - 1] - y[k])
    if zero_phase:
        for k in range(len(y) - 2, -1, -1):
            y[k] += (1.0 - alpha) * (y[k + 1] - y[k])
    return y


def _clamp_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(n, 1e-12))


def check_motion(poses, times, source: str | None = None) -> np.ndarray:
    """Poses as float64 (F, 3, 7), or a PhysicsError naming what is wrong: shape, no frames, NaN/inf, zero
    quaternions, frame times that are not 60 Hz."""
    poses = np.asarray(poses, np.float64)
    times = np.asarray(times, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (3, 7):
        raise PhysicsError(f"poses must be (frames, 3, 7), got {poses.shape}", file=source, field="poses")
    if poses.shape[0] == 0:
        raise PhysicsError("the trajectory has no frames", file=source, field="poses")
    if times.shape != (poses.shape[0],):
        raise PhysicsError(f"times must be ({poses.shape[0]},), got {times.shape}", file=source, field="times")
    bad = ~np.isfinite(poses).all(axis=(1, 2))
    if bad.any():
        raise PhysicsError(
            f"{int(bad.sum())} frames hold NaN or infinite poses (first: frame {int(np.argmax(bad))})",
            file=source,
            field="poses",
        )
    if (np.linalg.norm(poses[:, :, 3:], axis=-1) < 1e-6).any():
        raise PhysicsError("a quaternion has zero length", file=source, field="poses")
    step = np.diff(times)
    if not np.isfinite(times).all() or (len(step) and np.abs(step - 1.0 / FRAME_RATE).max() > 1e-3):
        raise PhysicsError(
            f"frame times must be {FRAME_RATE:g} Hz",
            file=source,
            field="times",
            hint="resample with generator.replay.resample first",
        )
    return poses


def track_play(
    poses: np.ndarray, times: np.ndarray, height: float, bodies: dict | None = None, config: TrackConfig = TrackConfig()
) -> tuple[np.ndarray, Tracked]:
    """Track one play in game coordinates by a body of the player's ``height`` (to the cm; ``bodies`` caches
    one Tracker per height): centred on the head's median x/z as ``normalise_poses`` does, tracked, and the
    simulated poses (F, 3, 7) put back in the play's coordinates.

    The body is sized to the player, not to the standardised 1.5044 m: normalisation scales only y and keeps
    horizontal reach in real metres, and a 1.5044 m body fell 20 cm short of 1.8 m world players' hands
    (kinematic IK residual, Hard maps) where one of their height fell 9 cm short."""
    check_motion(poses, times)
    if not (np.isfinite(height) and 0.5 < height < 2.5):
        raise PhysicsError(f"player height must be in (0.5, 2.5) m, got {height}", field="height")
    bodies = {} if bodies is None else bodies
    key = round(float(height), 2)
    if key not in bodies:
        bodies[key] = Tracker(config, key)
    centred, params = normalise_poses(poses, height, height)
    tracked = bodies[key].track(centred, times)
    return denormalise_poses(tracked.poses, params), tracked


def track_recording(rec: Recording, bodies: dict | None = None) -> tuple[Recording, Tracked]:
    """A 60 Hz Recording tracked by the body: the simulated play as a Recording (no game verdicts: the
    original's belong to the original motion) and the per-frame diagnostics."""
    check_motion(rec.poses, rec.times, rec.source or None)
    poses, tracked = track_play(rec.poses, rec.times, rec.height, bodies)
    meta = dict(rec.metadata, physics=tracked.summary())
    return dataclasses.replace(
        rec, poses=poses, events=NoteEvents.empty(), recorded_score=None, source=f"physics:{rec.source}", metadata=meta
    ), tracked
