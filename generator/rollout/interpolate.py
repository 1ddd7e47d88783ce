"""Player-model keyframes → 60 Hz poses: the one path for scoring candidates and for the output.

The released code scored a chunk on [last committed keyframe, decoded keyframes] but emitted the decoded
keyframes alone, so what it wrote was 4 frames (67 ms) earlier than what it scored. Here a chunk's frames are
always made from the previous keyframe and the chunk's own, and keyframe k of chunk c lands on frame
``c·T·stride + k·stride`` exactly; the emitted trajectory is the concatenation of the scored segments.

Positions are interpolated linearly and rotations by slerp (``generator.replay.resample.slerp``), as the
15 Hz ceiling in GENERATOR.md was measured (re-keying 226 world plays at stride 4: r 0.984 with the true
scores, MAE 0.027).
"""

from __future__ import annotations

import numpy as np

from generator.model.keyframes import features_to_world
from generator.replay.features import matrix_to_quat
from generator.replay.resample import make_sign_continuous


def keyframe_poses(features: np.ndarray) -> np.ndarray:
    """Keyframe features (..., K, 27) → poses (..., K, 3, 7) (xyz + quaternion xyzw), in the normalised frame."""
    pos, rot = features_to_world(features)  # (..., K, 3, 3), (..., K, 3, 3, 3)
    return np.concatenate([pos, matrix_to_quat(rot)], axis=-1)  # (..., K, 3, 7)


def interpolate(poses: np.ndarray, stride: int = 4) -> np.ndarray:
    """Keyframe poses (..., K, 3, 7) → frames (..., (K−1)·stride + 1, 3, 7); frame k·stride is keyframe k."""
    p = np.asarray(poses, np.float64)
    K = p.shape[-3]
    if K < 1:
        raise ValueError("need at least one keyframe")
    q = make_sign_continuous(np.moveaxis(p[..., 3:], -3, -2))  # (..., 3, K, 4) sign-continuous in K
    q = np.moveaxis(q, -2, -3)  # (..., K, 3, 4)
    a = np.arange(stride) / stride  # (stride,) fractions
    lo, hi = p[..., :-1, None, :, :], p[..., 1:, None, :, :]  # (..., K−1, 1, 3, 7)
    pos = lo[..., :3] + a[:, None, None] * (hi[..., :3] - lo[..., :3])  # (..., K−1, stride, 3, 3)
    rot = _slerp_pairs(q[..., :-1, :, :], q[..., 1:, :, :], a)  # (..., K−1, stride, 3, 4)
    mid = np.concatenate([pos, rot], -1)  # (..., K−1, stride, 3, 7)
    mid = mid.reshape(mid.shape[:-4] + (-1, 3, 7))  # (..., (K−1)·stride, 3, 7)
    last = np.concatenate([p[..., -1:, :, :3], q[..., -1:, :, :]], -1)  # (..., 1, 3, 7)
    return np.concatenate([mid, last], axis=-3)


def _slerp_pairs(q0: np.ndarray, q1: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``generator.replay.resample.slerp`` of each keyframe pair (..., P, 3, 4) at every fraction ``a`` (S,):
    (..., P, S, 3, 4). The arc of a pair (its sign flip, angle and sine) is found once, not once per fraction;
    every element is the same arithmetic on the same operands as slerp's, so the frames are bit-identical
    (tests/test_rollout_interpolate.py) at a fraction of the work (the rollout interpolates every candidate)."""
    dot = np.sum(q0 * q1, axis=-1)  # (..., P, 3)
    q1 = np.where(dot[..., None] < 0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(dot), -1.0, 1.0))[..., None, :]  # (..., P, 1, 3)
    s = np.sin(theta)
    small = s < 1e-8
    safe = np.where(small, 1.0, s)
    frac = a[:, None]  # (S, 1)
    w0 = np.where(small, 1.0 - frac, np.sin((1.0 - frac) * theta) / safe)  # (..., P, S, 3)
    w1 = np.where(small, frac, np.sin(frac * theta) / safe)
    out = w0[..., None] * q0[..., None, :, :] + w1[..., None] * q1[..., None, :, :]  # (..., P, S, 3, 4)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def chunk_frames(previous: np.ndarray, chunk: np.ndarray, stride: int = 4) -> np.ndarray:
    """The frames a chunk adds: from just after the previous keyframe (3, 7) through the chunk's last keyframe.

    ``chunk`` (..., T, 3, 7) → (..., T·stride, 3, 7); frame ``k·stride + stride − 1`` is keyframe k. Scoring a
    candidate and emitting the chosen one both use this, so they cannot disagree.
    """
    prev = np.broadcast_to(np.asarray(previous, np.float64), chunk.shape[:-3] + (1, 3, 7))
    return interpolate(np.concatenate([prev, chunk], axis=-3), stride)[..., 1:, :, :]
