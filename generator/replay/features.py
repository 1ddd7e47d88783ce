"""27-D pose features: xyz + 6-D rotation (first two rotation-matrix columns, Zhou et al. 2019).

Layout per frame: [head xyz, head c0 (3), head c1 (3), left ..., right ...] where c0, c1 are the
first two columns of the device's rotation matrix. The 6-D form is continuous (quaternions have the
q/−q double cover and Euler angles have gimbal jumps), which is why the paper's networks use it.
"""

from __future__ import annotations

import numpy as np

from generator.replay.types import Recording

FEATURE_DIM = 27


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) xyzw → rotation matrices (..., 3, 3) (normalises first)."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) → unit quaternions (..., 4) xyzw with w ≥ 0.

    Shepperd's method: of the four algebraically equal forms, each element uses the one with the largest
    divisor (the largest of 1 + trace and the diagonal entries), which keeps it accurate near 180°.
    """
    m = np.asarray(m, np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    s = 2.0 * np.sqrt(
        np.maximum(np.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22]), 1e-12)
    )  # (4, ...)
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    a01, a02, a12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    forms = np.stack(
        [
            np.stack([d21 / s[0], d02 / s[0], d10 / s[0], 0.25 * s[0]], -1),
            np.stack([0.25 * s[1], a01 / s[1], a02 / s[1], d21 / s[1]], -1),
            np.stack([a01 / s[2], 0.25 * s[2], a12 / s[2], d02 / s[2]], -1),
            np.stack([a02 / s[3], a12 / s[3], 0.25 * s[3], d10 / s[3]], -1),
        ]
    )  # (4, ..., 4)
    which = np.argmax(np.stack([tr, m00, m11, m22]), axis=0)
    q = np.take_along_axis(forms, which[None, ..., None], axis=0)[0]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


def matrix_from_6d(six: np.ndarray) -> np.ndarray:
    """(..., 6) = (c0, c1) → rotation matrices (..., 3, 3) by Gram-Schmidt (Zhou et al. 2019)."""
    six = np.asarray(six, np.float64)
    a, b = six[..., :3], six[..., 3:]
    c0 = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(c0 * b, axis=-1, keepdims=True) * c0
    c1 = b / np.linalg.norm(b, axis=-1, keepdims=True)
    c2 = np.cross(c0, c1)
    return np.stack([c0, c1, c2], axis=-1)


def pose_features(rec: Recording | np.ndarray) -> np.ndarray:
    """(F, 27) float64 features of a Recording (or of raw poses (F, 3, 7))."""
    poses = np.asarray(rec.poses if isinstance(rec, Recording) else rec, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (3, 7):
        raise ValueError(f"poses must be (F, 3, 7), got {poses.shape}")
    rot = quat_to_matrix(poses[:, :, 3:])  # (F, 3, 3, 3)
    six = np.concatenate([rot[..., :, 0], rot[..., :, 1]], axis=-1)  # (F, 3, 6)
    return np.concatenate([poses[:, :, :3], six], axis=-1).reshape(poses.shape[0], FEATURE_DIM)
