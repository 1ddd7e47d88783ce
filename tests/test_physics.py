"""Physics tracking: the body reaches what it can, lags on fast swings, cannot reach past its arm, and what it
records is its own motion."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from generator.errors import PhysicsError, SimulationError
from generator.physics.body import EYE, H, arm_length, build_model
from generator.physics.track import Tracker, track_play
from generator.replay.features import matrix_to_quat

ARM = arm_length(H)


@pytest.fixture(scope="module")
def tracker():
    return Tracker()


def _pose_of(tracker, **joints) -> np.ndarray:
    """The sites' poses (3, 7) of the body at the ready stance with some joints changed (radians)."""
    d = mujoco.MjData(tracker.model)
    d.qpos[:] = tracker.ready
    for name, value in joints.items():
        d.qpos[tracker.model.joint(name).id] = value
    mujoco.mj_kinematics(tracker.model, d)
    mats = d.site_xmat[tracker.sites].reshape(3, 3, 3)
    return np.concatenate([d.site_xpos[tracker.sites], matrix_to_quat(mats)], -1)


def _hold(pose: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
    return np.repeat(pose[None], frames, 0).copy(), np.arange(frames) / 60.0


def _swing(tracker, hz: float, frames: int = 180):
    poses, times = _hold(_pose_of(tracker, right_shoulder_flex=0.5), frames)
    poses[:, 2, 0] += 0.15 * np.sin(2 * np.pi * hz * times)  # a 0.3 m side-to-side swing
    return poses, times


def test_body_is_the_standardised_player():
    m = build_model()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert m.nu == m.nv == 26
    assert d.site("headset").xpos[1] == pytest.approx(EYE * H, abs=1e-3)
    assert (m.geom_contype == 0).all() and (m.geom_conaffinity == 0).all()  # sabers and limbs: no contacts
    for side in ("left", "right"):  # the saber runs 1 m along the controller's local +z
        saber = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(f"{side}_hand").id][-1]
        site = d.site(f"{side}_controller")
        axis = d.geom_xmat[saber].reshape(3, 3)[:, 2]
        assert abs(abs(axis @ site.xmat.reshape(3, 3)[:, 2]) - 1.0) < 1e-6
        assert m.geom_size[saber][1] == pytest.approx(0.5, abs=1e-4)  # half-length, m


def test_static_reachable_target_is_reached(tracker):
    poses, times = _hold(_pose_of(tracker, right_shoulder_flex=0.8, right_elbow=0.6, spine_rot=0.2), 90)
    res = tracker.track(poses, times)
    assert res.pos_error[30:].max() < 1.0  # cm, every device, after 0.5 s
    assert res.blade_error[30:].max() < 1.0  # degrees: where the sabers point
    assert res.rot_error[30:].max() < 3.0  # degrees: roll about the blade weighs 0.1 in the IK
    assert res.saturated[30:].max() == 0.0


def test_target_beyond_reach_is_not_reached_and_saturates(tracker):
    poses, times = _hold(_pose_of(tracker), 90)
    shoulder = mujoco.MjData(tracker.model)
    shoulder.qpos[:] = tracker.ready
    mujoco.mj_kinematics(tracker.model, shoulder)
    out = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    target = shoulder.body("right_upper_arm").xpos + out * (ARM + 0.9)
    poses[30:, 2, :3] = target  # the right controller jumps 0.9 m past the arm's reach
    res = tracker.track(poses, times)
    gap = np.linalg.norm(res.poses[30:, 2, :3] - target, axis=-1)
    assert gap.min() > 0.5  # m: the hand never gets within 50 cm
    assert res.saturated[30:].max() > 0.1  # the servos push at their limits while reaching
    assert np.linalg.norm(res.poses[30:, 2, :3] - poses[30:, 2, :3], axis=-1).min() > 0.5  # body, not target


def test_fast_swing_lags_more_than_slow(tracker):
    slow = tracker.track(*_swing(tracker, 0.5))
    fast = tracker.track(*_swing(tracker, 3.0))
    assert fast.pos_error[:, 2].mean() > 2.0 * slow.pos_error[:, 2].mean()
    assert fast.pos_error[:, 2].max() > 1.0  # cm: physics binds at 3 Hz
    poses, _ = _swing(tracker, 3.0)
    assert not np.allclose(fast.poses[:, 2, :3], poses[:, 2, :3], atol=5e-3)  # recorded ≠ targets


def test_zero_phase_rates_do_not_lag_and_track_closer(tracker):
    """The feed-forward's filtered target rates: forwards and backwards the 3 Hz sine keeps its phase (the causal
    filter's peak comes late), and the 2 Hz swing is followed closer than with the causal filter."""
    import dataclasses

    from generator.physics.track import _one_pole

    t = np.arange(240) / 60.0
    x = np.sin(2 * np.pi * 3.0 * t)
    alpha = 1.0 - np.exp(-2 * np.pi * tracker.config.velocity_cutoff_hz / 60.0)
    mid = slice(60, 180)
    zero, causal = _one_pole(x, alpha, True)[mid], _one_pole(x, alpha, False)[mid]
    assert np.argmax(np.correlate(zero, x[mid], "full")) == len(x[mid]) - 1  # no shift
    assert np.argmax(np.correlate(causal, x[mid], "full")) > len(x[mid]) - 1  # late
    late = Tracker(dataclasses.replace(tracker.config, zero_phase=False))
    poses, times = _swing(tracker, 2.0)
    assert tracker.track(poses, times).pos_error[:, 2].mean() < late.track(poses, times).pos_error[:, 2].mean()


def test_same_input_same_output(tracker):
    poses, times = _swing(tracker, 2.0, 60)
    a, b = tracker.track(poses, times), tracker.track(poses, times)
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.force, b.force)
    assert a.energy == b.energy


def test_track_play_keeps_the_play_coordinates():
    tr = Tracker(height=1.8)
    poses, times = _hold(_pose_of(tr, right_shoulder_flex=0.5), 60)
    poses[:, :, 0] += 0.4  # the player stands off-centre
    out, res = track_play(poses, times, 1.8, {1.8: tr})
    assert np.abs(out[30:, :, :3] - poses[30:, :, :3]).max() < 0.01
    assert res.pos_error.shape == (60, 3)


@pytest.mark.parametrize("bad", ["nan", "empty", "rate", "shape"])
def test_bad_motion_is_a_clear_error(tracker, bad):
    poses, times = _hold(_pose_of(tracker), 10)
    if bad == "nan":
        poses[4, 1, 2] = np.nan
    elif bad == "empty":
        poses, times = poses[:0], times[:0]
    elif bad == "rate":
        times = times * 2.0
    else:
        poses = poses[:, :2]
    with pytest.raises(PhysicsError) as err:
        tracker.track(poses, times)
    assert isinstance(err.value, SimulationError)
    assert {"nan": "NaN", "empty": "no frames", "rate": "60 Hz", "shape": "(frames, 3, 7)"}[bad] in str(err.value)


def test_bad_height_is_a_clear_error(tracker):
    poses, times = _hold(_pose_of(tracker), 10)
    with pytest.raises(PhysicsError, match="height"):
        track_play(poses, times, float("nan"))


# ---------------------------------------------------------------- the arm in closed form (generator.physics.arm)


@pytest.mark.parametrize("side", ["left", "right"])
def test_arm_forward_kinematics_is_the_bodys(side):
    """arm.forward matches MuJoCo's kinematics of body.py's arm for joint angles across their ranges."""
    from generator.physics import arm

    height, sigma = 1.7, (-1.0 if side == "left" else 1.0)
    m = build_model(height)
    d = mujoco.MjData(m)
    names = [
        f"{side}_shoulder_flex",
        f"{side}_shoulder_abd",
        f"{side}_shoulder_rot",
        f"{side}_elbow",
        f"{side}_wrist_pro",
        f"{side}_wrist_flex",
        f"{side}_wrist_dev",
    ]
    np.testing.assert_allclose(arm.LOWER, [m.jnt_range[m.joint(n).id][0] for n in names], atol=1e-9)
    np.testing.assert_allclose(arm.UPPER, [m.jnt_range[m.joint(n).id][1] for n in names], atol=1e-9)
    qs = np.random.default_rng(0).uniform(arm.LOWER, arm.UPPER, (40, 7))
    for q in qs:
        d.qpos[:] = 0.0
        for n, v in zip(names, q):
            d.qpos[m.jnt_qposadr[m.joint(n).id]] = v
        mujoco.mj_kinematics(m, d)
        site = m.site(f"{side}_controller").id
        pos, mat = arm.forward(q, sigma, height, d.xpos[m.body(f"{side}_upper_arm").id].copy())
        np.testing.assert_allclose(pos, d.site_xpos[site], atol=1e-5)  # the MJCF prints 5 decimals
        np.testing.assert_allclose(mat, d.site_xmat[site].reshape(3, 3), atol=1e-9)


@pytest.mark.parametrize("sigma", [-1.0, 1.0])
def test_arm_solve_reaches_poses_the_arm_can_take_and_stays_in_range(sigma):
    """Targets made by the arm itself (postures around a guard stance) are found again to 1 cm and 2° by the
    closed-form guess and the clipped least-squares steps; a target far out of reach leaves every joint in range
    and the hand within the straight arm."""
    from generator.physics import arm

    rng = np.random.default_rng(1)
    q = np.clip(
        np.radians([30, 10, 0, 80, 0, 0, -5]) + np.radians(rng.uniform(-25, 25, (300, 7))), arm.LOWER, arm.UPPER
    )
    pos, mat = arm.forward(q, sigma, 1.7, np.zeros(3))
    got = arm.solve(pos, mat[..., :, 2], sigma, 1.7)
    assert ((got >= arm.LOWER) & (got <= arm.UPPER)).all()
    p2, m2 = arm.forward(got, sigma, 1.7, np.zeros(3))
    pos_cm = 100 * np.linalg.norm(p2 - pos, axis=-1)
    blade_deg = np.degrees(np.arccos(np.clip((m2[..., :, 2] * mat[..., :, 2]).sum(-1), -1, 1)))
    assert np.mean((pos_cm < 1.0) & (blade_deg < 2.0)) > 0.95, (np.percentile(pos_cm, 90), np.percentile(blade_deg, 90))
    far = arm.solve(np.broadcast_to([0.3, -0.2, 1.5], (4, 3)), np.broadcast_to([0.0, 0.0, 1.0], (4, 3)), sigma, 1.7)
    assert ((far >= arm.LOWER) & (far <= arm.UPPER)).all()
    assert (np.linalg.norm(arm.forward(far, sigma, 1.7, np.zeros(3))[0], axis=-1) <= arm_length(1.7) + 1e-9).all()
