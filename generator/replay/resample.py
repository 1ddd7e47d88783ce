"""Resample a Recording onto a fixed time grid (default 60 Hz, the paper's rate).

Positions are interpolated linearly, rotations by slerp after making consecutive quaternions
sign-continuous (q and −q are the same rotation; without this slerp takes the long way round).

Timestamp policy (real replays start with several frames at t = 0, and a device hiccup can step
time back): a frame is kept only if its time is ≥ every earlier time; among kept frames with the
same time, the *last* one wins (it is the newest state the game had for that instant). Frames that
go back in time are dropped, not reordered: their order in the file is the order they were
sampled, so a backwards time is a clock glitch, not a late sample.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from generator.errors import ReplayError
from generator.replay.types import Recording
from generator.replay.validate import check_finite

MAX_SPAN_S = 4 * 3600.0  # a longer recording is corrupted (or needs chunking): refuse before allocating


def monotonic_frames(times: np.ndarray) -> np.ndarray:
    """Indices of frames kept by the policy above (strictly increasing times)."""
    t = np.asarray(times, np.float64)
    if t.size == 0:
        return np.zeros(0, np.int64)
    prev_max = np.concatenate(([-np.inf], np.maximum.accumulate(t)[:-1]))
    idx = np.flatnonzero(t >= prev_max)
    tk = t[idx]
    last_of_run = np.concatenate((tk[1:] != tk[:-1], [True]))
    return idx[last_of_run]


def make_sign_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternions (..., F, 4) along F so each has a non-negative dot with its predecessor."""
    q = np.array(q, np.float64, copy=True)
    if q.shape[-2] < 2:
        return q
    dots = np.sum(q[..., 1:, :] * q[..., :-1, :], axis=-1)
    flips = np.concatenate((np.ones(q.shape[:-2] + (1,)), np.where(dots < 0, -1.0, 1.0)), axis=-1)
    return q * np.cumprod(flips, axis=-1)[..., None]


def slerp(q0: np.ndarray, q1: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (..., 4) at fractions a (...), shortest arc."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[..., None] < 0, -q1, q1)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    s = np.sin(theta)
    small = s < 1e-8
    safe = np.where(small, 1.0, s)
    w0 = np.where(small, 1.0 - a, np.sin((1.0 - a) * theta) / safe)
    w1 = np.where(small, a, np.sin(a * theta) / safe)
    out = w0[..., None] * q0 + w1[..., None] * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def resample(rec: Recording, rate: float = 60.0) -> Recording:
    """Recording on the grid t0 + k/rate, k = 0..floor((t_last − t0)·rate), t0/t_last = first/last kept frame.

    Raises ReplayError for NaN/inf poses or times (naming the frame) and for < 2 usable frames."""
    if not (np.isfinite(rate) and rate > 0):
        raise ReplayError(f"rate must be a positive number, got {rate}", file=rec.source or None, field="rate")
    times = np.asarray(rec.times, np.float64)
    poses = np.asarray(rec.poses, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (3, 7) or times.shape != poses.shape[:1]:
        raise ReplayError(
            f"poses must be (F, 3, 7) with times (F,), got {poses.shape} / {times.shape}",
            file=rec.source or None,
            field="poses",
        )
    check_finite(times, poses, rec.source or None)
    keep = monotonic_frames(times)
    if keep.size < 2:
        raise ReplayError(
            f"need at least 2 frames with increasing time to resample, have {keep.size}",
            file=rec.source or None,
            field="frames",
        )
    t, p = times[keep], poses[keep]
    q = p[:, :, 3:]
    qn = np.linalg.norm(q, axis=2)
    if (qn < 1e-8).any():
        f, d = (int(v) for v in np.argwhere(qn < 1e-8)[0])
        raise ReplayError("zero quaternion", file=rec.source or None, field=f"frames[{int(keep[f])}].rotation")
    q = make_sign_continuous(np.moveaxis(q / qn[..., None], 0, 1))  # (3, F, 4)

    span = t[-1] - t[0]
    if span > MAX_SPAN_S or span * rate > 50_000_000:
        raise ReplayError(
            f"recording spans {span:.6g} s at {rate} Hz: too long to resample (corrupted times?)",
            file=rec.source or None,
            field="frames.time",
        )
    n = int(np.floor(span * rate + 1e-9)) + 1
    grid = t[0] + np.arange(n, dtype=np.float64) / rate
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 2)
    a = np.clip((grid - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)

    out = np.empty((n, 3, 7), np.float64)
    pos = p[:, :, :3]
    out[:, :, :3] = pos[i] + a[:, None, None] * (pos[i + 1] - pos[i])
    out[:, :, 3:] = np.moveaxis(slerp(q[:, i], q[:, i + 1], np.broadcast_to(a, (3, n))), 0, 1)
    out[:, :, 3:] = np.moveaxis(make_sign_continuous(np.moveaxis(out[:, :, 3:], 0, 1)), 0, 1)

    meta = dict(rec.metadata)
    meta["resample"] = {
        "rate": float(rate),
        "source_rate": float(rec.rate),
        "n_source_frames": int(times.size),
        "n_frames_used": int(keep.size),
        "n_frames_dropped": int(times.size - keep.size),
    }
    return dataclasses.replace(rec, times=grid, poses=out, rate=float(rate), metadata=meta)
