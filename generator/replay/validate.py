"""Shared pose checks for every reader and for ``resample``.

NaN/inf anywhere in a pose or time is corruption → ReplayError naming the frame and device.
Frames whose quaternions are not unit (|norm − 1| > 0.05) are what the game writes before tracking
starts: the first frame of the shared replays holds all zeros or (−1, −1, −1, −1). Such frames are
dropped and reported (``dropped`` mask); the remaining quaternions are renormalised (float32 files
are unit to ~1e-7). More than half the frames invalid → ReplayError.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generator.errors import ReplayError
from generator.replay.types import DEVICES

MAX_ABS_TIME = 1e5  # s (~28 h): a frame time beyond this is corruption, not a song
MAX_ABS_POS = 1e3  # m: tracked devices in a room; beyond this is corruption
QUAT_NORM_TOL = 0.05  # |‖q‖ − 1| above this: untracked/garbage rotation → frame dropped


def check_finite(times: np.ndarray, poses: np.ndarray, file: str, prefix: str = "frames") -> None:
    """Raise ReplayError naming the first frame whose time or pose is NaN/inf."""
    tbad = ~np.isfinite(times)
    if tbad.any():
        i = int(np.flatnonzero(tbad)[0])
        raise ReplayError(f"time is {times[i]}", file=file, field=f"{prefix}[{i}].time")
    bad = ~np.isfinite(poses)
    if bad.any():
        f, d, c = (int(v) for v in np.argwhere(bad)[0])
        part = "position" if c < 3 else "rotation"
        raise ReplayError(
            f"non-finite {part} value {poses[f, d, c]}", file=file, field=f"{prefix}[{f}].{DEVICES[d]}.{part}"
        )


def check_plausible(times: np.ndarray, poses: np.ndarray, file: str, prefix: str = "frames") -> None:
    """Raise ReplayError for times beyond ±MAX_ABS_TIME or positions beyond ±MAX_ABS_POS."""
    bad = np.abs(times) > MAX_ABS_TIME
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ReplayError(f"implausible time {times[i]:.6g} s", file=file, field=f"{prefix}[{i}].time")
    bad = np.abs(poses[:, :, :3]) > MAX_ABS_POS
    if bad.any():
        f, d, _ = (int(v) for v in np.argwhere(bad)[0])
        raise ReplayError(
            f"implausible position {poses[f, d, :3].tolist()} m",
            file=file,
            field=f"{prefix}[{f}].{DEVICES[d]}.position",
        )


def finish_poses(times: np.ndarray, poses: np.ndarray, file: str, prefix: str = "frames"):
    """Check, drop untracked frames and unit-normalise quaternions.

    Returns (times, poses, dropped_mask) where dropped_mask is over the input frames."""
    if poses.ndim != 3 or poses.shape[1:] != (3, 7) or times.shape != poses.shape[:1]:
        raise ReplayError(
            f"poses must be (F, 3, 7) with times (F,), got {poses.shape} / {times.shape}", file=file, field=prefix
        )
    check_finite(times, poses, file, prefix)
    check_plausible(times, poses, file, prefix)
    qn = np.linalg.norm(poses[:, :, 3:], axis=2)
    dropped = (np.abs(qn - 1.0) > QUAT_NORM_TOL).any(axis=1)
    if dropped.sum() * 2 > max(len(times), 1):
        raise ReplayError(
            f"{int(dropped.sum())} of {len(times)} frames have no valid rotation", file=file, field=prefix
        )
    keep = ~dropped
    poses = poses[keep].copy()
    poses[:, :, 3:] /= qn[keep][:, :, None]
    return times[keep].copy(), poses, dropped


def read_replay_bytes(path: str | Path) -> bytes:
    """The file's bytes, or a ReplayError naming the file when it cannot be read."""
    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise ReplayError(f"cannot read replay: {e.strerror or e}", file=path) from None
