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
from generator.replay.resample import make_sign_continuous, slerp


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
    qlo, qhi = q[..., :-1, None, :, :], q[..., 1:, None, :, :]
    frac = np.broadcast_to(a[:, None], pos.shape[:-1])  # (..., K−1, stride, 3)
    rot = slerp(np.broadcast_to(qlo, frac.shape + (4,)), np.broadcast_to(qhi, frac.shape + (4,)), frac)
    mid = np.concatenate([pos, rot], -1)  # (..., K−1, stride, 3, 7)
    mid = mid.reshape(mid.shape[:-4] + (-1, 3, 7))  # (..., (K−1)·stride, 3, 7)
    last = np.concatenate([p[..., -1:, :, :3], q[..., -1:, :, :]], -1)  # (..., 1, 3, 7)
    return np.concatenate([mid, last], axis=-3)


def chunk_frames(previous: np.ndarray, chunk: np.ndarray, stride: int = 4) -> np.ndarray:
    """The frames a chunk adds: from just after the previous keyframe (3, 7) through the chunk's last keyframe.

    ``chunk`` (..., T, 3, 7) → (..., T·stride, 3, 7); frame ``k·stride + stride − 1`` is keyframe k. Scoring a
    candidate and emitting the chosen one both use this, so they cannot disagree.
    """
    prev = np.broadcast_to(np.asarray(previous, np.float64), chunk.shape[:-3] + (1, 3, 7))
    return interpolate(np.concatenate([prev, chunk], axis=-3), stride)[..., 1:, :, :]
