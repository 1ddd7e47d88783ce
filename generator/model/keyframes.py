"""Keyframes the player model reads and writes: 15 Hz 27-D poses with the hands relative to the head.

Per keyframe and device: xyz and the first two columns of the rotation matrix (6-D, continuous; see
``generator.replay.features``). The head is in the normalised play frame (height 1.5044 m, centred on the
head's median x/z: ``generator.replay.normalise``). Each hand's position is its offset from the head in that
frame, and its rotation is the rotation *relative to the head's*, ``R_head⁻¹ · R_hand`` (a proper relative
rotation, not a difference of 6-D vectors), so a body turning as a whole leaves the hands' rotation features
unchanged, and ``features_to_world`` recovers world rotations exactly (``R_hand = R_head · R_rel``).
"""

from __future__ import annotations

import numpy as np

from generator.replay.features import matrix_from_6d, quat_to_matrix

from .config import FEATURE_DIM


def _six(rot: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) → 6-D (..., 6): first column, then second."""
    return np.concatenate([rot[..., :, 0], rot[..., :, 1]], axis=-1)


def keyframe_features(poses: np.ndarray, stride: int = 4) -> np.ndarray:
    """(..., F, 3, 7) normalised 60 Hz poses → (..., K, 27) float32 keyframes at frames 0, stride, 2·stride, …"""
    p = np.asarray(poses, np.float64)[..., ::stride, :, :]
    rot = quat_to_matrix(p[..., 3:])  # (..., K, 3, 3, 3)
    head_pos, head_rot = p[..., 0, :3], rot[..., 0, :, :]
    parts = [head_pos, _six(head_rot)]
    inv_head = np.swapaxes(head_rot, -1, -2)
    for d in (1, 2):
        parts.append(p[..., d, :3] - head_pos)
        parts.append(_six(inv_head @ rot[..., d, :, :]))
    return np.concatenate(parts, axis=-1).astype(np.float32)


def features_to_world(feat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 27) keyframes → positions (..., 3, 3) and rotation matrices (..., 3, 3, 3) of head, left, right."""
    f = np.asarray(feat, np.float64)
    if f.shape[-1] != FEATURE_DIM:
        raise ValueError(f"expected (..., {FEATURE_DIM}) keyframes, got {f.shape}")
    d = f.reshape(f.shape[:-1] + (3, 9))
    rel_rot = matrix_from_6d(d[..., 3:])  # (..., 3, 3, 3)
    head_pos, head_rot = d[..., 0, :3], rel_rot[..., 0, :, :]
    pos = np.stack([head_pos, head_pos + d[..., 1, :3], head_pos + d[..., 2, :3]], axis=-2)
    rot = np.stack([head_rot, head_rot @ rel_rot[..., 1, :, :], head_rot @ rel_rot[..., 2, :, :]], axis=-3)
    return pos, rot


def pose_errors(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-device position error (cm) and rotation error (degrees, geodesic) of keyframes (..., 27): (..., 3) each."""
    pp, pr = features_to_world(pred)
    tp, tr = features_to_world(true)
    pos_cm = 100.0 * np.linalg.norm(pp - tp, axis=-1)
    rel = np.swapaxes(pr, -1, -2) @ tr
    cos = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return pos_cm, np.degrees(np.arccos(cos))
