"""QC normalisation of a Recording (Robo-Saber: standardise height to 1.5044 m, centre x/z).

Vertical: every device's y is scaled about the floor (y = 0) by s = target_height / recorded
height, so a player of recorded height h appears as one of height 1.5044 m and head_y / height is
preserved (head_y' = 1.5044 · head_y / h). Only y is scaled: horizontal reach stays in real metres,
which is what the game's fixed-size hitboxes and note lanes are measured in.

Horizontal: the head's *median* x and z over the recording are subtracted from all devices. The
median, not the mean, because wall-dodging leans and brief walks are short excursions that should
not move the centre of where the player stands.

Rotations and event fields (cut points in ``events.extra``) are left untouched. The transform is
stored in ``metadata['normalisation']`` and undone exactly by ``denormalise``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from generator.errors import ReplayError
from generator.replay.types import Recording

TARGET_HEIGHT = 1.5044


def normalise(rec: Recording, target_height: float = TARGET_HEIGHT) -> Recording:
    """Return a copy with y scaled to ``target_height`` and x/z centred on the head's median."""
    if "normalisation" in rec.metadata:
        raise ReplayError(
            "recording is already normalised",
            file=rec.source or None,
            field="metadata.normalisation",
            hint="call denormalise() first",
        )
    h = float(rec.height)
    if not (np.isfinite(h) and h > 0):
        raise ReplayError(f"cannot normalise: recorded player height is {h}", file=rec.source or None, field="height")
    if not (np.isfinite(target_height) and target_height > 0):
        raise ReplayError(f"target height must be positive, got {target_height}", field="target_height")
    if rec.n_frames == 0:
        raise ReplayError("cannot normalise an empty recording", file=rec.source or None, field="frames")
    poses, params = normalise_poses(rec.poses, h, target_height)
    meta = dict(rec.metadata)
    meta["normalisation"] = params
    return dataclasses.replace(rec, poses=poses, height=float(target_height), metadata=meta)


def normalise_poses(poses: np.ndarray, height: float, target_height: float = TARGET_HEIGHT) -> tuple[np.ndarray, dict]:
    """The rule above on raw poses (..., F, 3, 7) of one player of ``height``: new float64 poses and the
    transform (the head median is taken over F for each leading index; the dict holds the first one's)."""
    poses = np.array(poses, np.float64, copy=True)
    scale = float(target_height) / float(height)
    centre = np.median(poses[..., :, 0, :][..., [0, 2]], axis=-2)  # (..., 2)
    poses[..., 0] -= centre[..., None, None, 0]
    poses[..., 2] -= centre[..., None, None, 1]
    poses[..., 1] *= scale
    cx, cz = (float(v) for v in centre.reshape(-1, 2)[0])
    params = {
        "target_height": float(target_height),
        "source_height": float(height),
        "y_scale": scale,
        "x_offset": cx,
        "z_offset": cz,
        "centre": "head median x/z",
        "formula": "x' = x - x_offset; y' = y * y_scale; z' = z - z_offset",
    }
    return poses, params


def denormalise(rec: Recording) -> Recording:
    """Undo ``normalise`` using ``metadata['normalisation']``."""
    n = rec.metadata.get("normalisation")
    if not isinstance(n, dict):
        raise ReplayError(
            "recording carries no normalisation to undo", file=rec.source or None, field="metadata.normalisation"
        )
    poses = denormalise_poses(rec.poses, n)
    meta = {k: v for k, v in rec.metadata.items() if k != "normalisation"}
    return dataclasses.replace(rec, poses=poses, height=float(n["source_height"]), metadata=meta)


def denormalise_poses(poses: np.ndarray, params: dict) -> np.ndarray:
    """Undo ``normalise_poses`` with its transform ``params`` (or one built for a player of another height)."""
    poses = np.array(poses, np.float64, copy=True)
    poses[..., 1] /= float(params["y_scale"])
    poses[..., 0] += float(params["x_offset"])
    poses[..., 2] += float(params["z_offset"])
    return poses
