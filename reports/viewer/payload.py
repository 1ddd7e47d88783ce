"""What the replay viewer page embeds: a map's objects where TorchSaber placed them, each play's 3-point
trajectory and TorchSaber's verdicts, quantised and base64-packed.

Every object position comes from :mod:`generator.torchsaber.placement` (through ``prepare_scene``), sampled
at the play's display frames; the page only interpolates between samples, it never re-derives the jump.

* Trajectories: resampled to ``rate`` Hz (≤ 30; :func:`generator.replay.resample`), positions as int16
  millimetres, quaternions as int16 × 32767. Left-handed recordings are shown mirrored, as TorchSaber
  judges them on the unmirrored map.
* Colour notes, bombs and arc end points: centre (x, y, z) at every ``stride``-th display frame while the
  object is in view (``LEAD_JUMPS`` half jumps before its time to ``AFTER_S`` after), as int16 in units of
  the array's ``scale`` metres (1 mm unless a coordinate exceeds ±32 m); notes also their look-at yaw and
  pitch (int16 × 1e4 rad). Walls: their box, and the front and back depth at the two ends of their window
  (placement moves walls linearly, so the page interpolates exactly).
* Outcomes per play: good / bad / miss, the swing's pre, post and accuracy points, the cut time, the
  recorded verdict where the replay has one, bombs and walls hit.
"""

from __future__ import annotations

import base64
import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch

from generator.beatmap.types import Beatmap, Bombs
from generator.errors import ReplayError
from generator.replay.resample import resample
from generator.replay.types import Recording
from generator.torchsaber.events import recorded_outcomes
from generator.torchsaber.placement import Tracks, bomb_tracks, look_angles, note_tracks, positions, wall_z_range
from generator.torchsaber.scene import Scene, prepare_scene
from generator.torchsaber.scoring import accuracy_points, note_points
from generator.torchsaber.simulate import mirror_poses, simulate
from generator.torchsaber.types import OUTCOME_GOOD, SimResult

PAYLOAD_VERSION = 1
MAX_RATE = 30.0  # display frames per second (the ceiling)
LEAD_JUMPS = 2.0  # objects come into view this many half jumps before their time (the jump distance away)
AFTER_S = 0.4  # ... and leave it this long after (a missed note flies past the player)
ANGLE_SCALE = 1e4  # look-at angles: int16 units per radian
QUAT_SCALE = 32767.0


@dataclass(frozen=True)
class ViewerPlay:
    """One trajectory to show: a label, the recording, and (optionally) TorchSaber's verdicts on it."""

    label: str
    recording: Recording
    result: SimResult | None = None


def b64(a: np.ndarray, dtype) -> str:
    """Little-endian bytes of ``a`` as ``dtype``, base64."""
    return base64.b64encode(np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()).decode()


def quantise(v: np.ndarray) -> tuple[np.ndarray, float]:
    """int16 values and their scale (metres per unit): 1 mm, coarser only where |v| exceeds 32.767 m."""
    peak = float(np.nanmax(np.abs(v))) if v.size else 0.0
    scale = max(1e-3, math.ceil(peak / 32.0) * 1e-3) if peak > 32.0 else 1e-3
    return np.clip(np.rint(np.nan_to_num(v) / scale), -32767, 32767).astype(np.int16), scale


def _height(rec: Recording) -> float:
    return float(rec.height) if rec.height is not None and math.isfinite(rec.height) else float("nan")


def _jump_distance(rec: Recording) -> float | None:
    jd = (rec.metadata or {}).get("jump_distance")
    try:
        return float(jd) if jd is not None else None
    except (TypeError, ValueError):
        return None


def display_frames(rec: Recording, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """(times (F,), poses (F, 3, 7)) at ``rate`` Hz, mirrored for left-handed players."""
    if not (0 < rate <= MAX_RATE):
        raise ReplayError(f"display rate must be in (0, {MAX_RATE:g}] Hz, got {rate}", field="rate")
    r = resample(rec, rate)
    poses = mirror_poses(r.poses) if rec.left_handed else r.poses
    return np.asarray(r.times, np.float64), np.asarray(poses, np.float64)


def pack_poses(poses: np.ndarray) -> str:
    """(F, 3, 7) → int16 mm positions and quaternions × 32767, base64."""
    q = np.empty(poses.shape, np.float64)
    q[..., :3] = np.rint(poses[..., :3] * 1000.0)
    q[..., 3:] = np.rint(poses[..., 3:] * QUAT_SCALE)
    return b64(np.clip(q, -32767, 32767), np.int16)


def sample_grid(times: np.ndarray, head: np.ndarray, end: float, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """The display frames continued to ``end`` (a play that stops before its map, e.g. a failed one, still
    shows the notes it never reached), the head held at its last place."""
    n = max(len(times), int(np.floor((end - times[0]) * rate + 1e-9)) + 1)
    k = np.arange(n)
    return times[0] + k / rate, head[np.minimum(k, len(times) - 1)]


def sample_windows(times: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per object, the first display frame in [lo, hi] and how many follow (0 when none)."""
    a = np.searchsorted(times, lo, side="left")
    b = np.searchsorted(times, hi, side="right")
    return a.astype(np.int64), np.maximum(b - a, 0).astype(np.int64)


def sample_tracks(
    tr: Tracks, times: np.ndarray, head: np.ndarray, lo: np.ndarray, hi: np.ndarray, angles: bool
) -> dict:
    """Placement's centres (and look-at angles) of objects ``tr`` at the frames ``times`` within [lo, hi]."""
    start, count = sample_windows(times, lo, hi)
    total = int(count.sum())
    obj = np.repeat(np.arange(len(count)), count)
    offsets = np.concatenate(([0], np.cumsum(count)[:-1])).astype(np.int64)
    frame = start[obj] + (np.arange(total) - offsets[obj]) if total else np.zeros(0, np.int64)
    sub = tr.take(torch.as_tensor(obj, dtype=torch.long))
    t = torch.as_tensor(times[frame], dtype=torch.float64)
    hd = torch.as_tensor(head[frame], dtype=torch.float32)
    centre = positions(sub, t, hd[:, 2]) if total else torch.zeros(0, 3)
    xyz, scale = quantise(centre.numpy().astype(np.float64))
    out = {
        "start": b64(start, np.int32),
        "count": b64(count, np.uint16),
        "xyz": b64(xyz, np.int16),
        "scale": scale,
        "samples": total,
    }
    if angles:
        yaw, pitch = look_angles(sub, t, centre, hd) if total else (torch.zeros(0), torch.zeros(0))
        ang = np.stack([yaw.numpy(), pitch.numpy()], -1) * ANGLE_SCALE
        out["angles"] = b64(np.clip(np.rint(ang), -32767, 32767), np.int16)
    return out


def arc_tracks(beatmap: Beatmap, height: float, jump_distance: float | None) -> tuple[Tracks, Tracks]:
    """Placement tracks of every arc's head and tail point (placed like a bomb at its grid cell and time)."""
    arcs = beatmap.metadata.get("arcs") or []

    def points(end: str) -> Bombs:
        t = np.array([a[f"{end}_time"] for a in arcs], np.float64)
        return Bombs(
            time=t,
            beat=np.zeros(len(arcs)),
            x=np.array([a[f"{end}_x"] for a in arcs], np.int64),
            y=np.array([a[f"{end}_y"] for a in arcs], np.int64),
        )

    return tuple(
        bomb_tracks(dataclasses.replace(beatmap, bombs=points(e)), height, jump_distance, "cpu")
        for e in ("head", "tail")
    )


def wall_samples(scene: Scene, times: np.ndarray) -> dict:
    """Wall boxes and their front/back depth at both ends of their window (placement's linear motion)."""
    w = scene.walls
    if not len(w):
        return {"n": 0}
    lead = LEAD_JUMPS * scene.notes.hjd
    t0 = w.time.numpy() - lead
    t1 = w.time.numpy() + w.duration.numpy() + AFTER_S
    idx = torch.arange(len(w))
    f0, b0 = wall_z_range(w, idx, torch.as_tensor(t0, dtype=torch.float64))
    f1, b1 = wall_z_range(w, idx, torch.as_tensor(t1, dtype=torch.float64))
    box, scale = quantise(
        np.stack(
            [w.x0.numpy(), w.x1.numpy(), w.y0.numpy(), w.y1.numpy(), f0.numpy(), b0.numpy(), f1.numpy(), b1.numpy()], -1
        ).astype(np.float64)
    )
    return {
        "n": len(w),
        "t0": b64(t0, np.float32),
        "t1": b64(t1, np.float32),
        "box": b64(box, np.int16),
        "scale": scale,
    }


def outcome_table(beatmap: Beatmap, res: SimResult, rec: Recording) -> dict:
    """Per-note verdicts and points, per-bomb and per-wall hits, as packed arrays."""
    n = len(beatmap.notes)
    good = res.outcome == OUTCOME_GOOD
    kind = np.asarray(beatmap.notes.kind)
    pre = np.where(good, np.rint(70 * np.clip(res.pre, 0, 1)), 0)
    post = np.where(good, np.rint(30 * np.clip(res.post, 0, 1)), 0)
    dist = np.where(good, np.nan_to_num(res.cut_distance, nan=0.3), 0.3)
    acc = np.where(good, accuracy_points(dist).numpy(), 0)
    pts = np.where(good, note_points(np.where(good, res.pre, 0), np.where(good, res.post, 0), dist, kind).numpy(), 0)
    recorded = recorded_outcomes(beatmap, rec.events)[0] if len(rec.events) else np.full(n, -1)
    cut_ms = np.where(np.isfinite(res.cut_time), np.rint(np.nan_to_num(res.cut_time) * 1000), -1)
    return {
        "outcome": b64(res.outcome, np.int8),
        "pre": b64(pre, np.uint8),
        "post": b64(post, np.uint8),
        "acc": b64(acc, np.uint8),
        "points": b64(pts, np.uint8),
        "recorded": b64(recorded, np.int8),
        "cut_ms": b64(cut_ms, np.int32),
        "bomb_hit": b64(res.bomb_hit, np.uint8),
        "wall_hit": b64(res.wall_hit, np.uint8),
    }


def play_payload(beatmap: Beatmap, play: ViewerPlay, rate: float, stride: int) -> dict:
    """One play's trajectory, object samples and verdicts."""
    rec = play.recording
    res = play.result if play.result is not None else simulate(beatmap, rec, device="cpu")
    times, poses = display_frames(rec, rate)
    height, jd = _height(rec), _jump_distance(rec)
    scene = prepare_scene(beatmap, height, jd, device="cpu")
    lead = LEAD_JUMPS * scene.notes.hjd
    grid, head = sample_grid(times, poses[:, 0, :3], float(beatmap.song_duration) + AFTER_S, rate)
    grid, head = grid[::stride], head[::stride]
    nt, bt = np.asarray(beatmap.notes.time), np.asarray(beatmap.bombs.time)
    arcs = beatmap.metadata.get("arcs") or []
    tracks = {
        "stride": stride,
        "lead": lead,
        "after": AFTER_S,
        "notes": sample_tracks(scene.notes, grid, head, nt - lead, nt + AFTER_S, angles=True),
        "bombs": sample_tracks(scene.bombs, grid, head, bt - lead, bt + AFTER_S, angles=False),
        "walls": wall_samples(scene, grid),
    }
    if arcs:
        ah, at = np.array([a["head_time"] for a in arcs]), np.array([a["tail_time"] for a in arcs])
        heads, tails = arc_tracks(beatmap, height, jd)
        tracks["arc_heads"] = sample_tracks(heads, grid, head, ah - lead, at + AFTER_S, angles=False)
        tracks["arc_tails"] = sample_tracks(tails, grid, head, ah - lead, at + AFTER_S, angles=False)
    return {
        "label": str(play.label),
        "source": str(rec.source or ""),
        "height": None if math.isnan(height) else height,
        "left_handed": bool(rec.left_handed),
        "t0": float(times[0]),
        "rate": float(rate),
        "frames": int(len(times)),
        "poses": pack_poses(poses),
        "tracks": tracks,
        "score": float(res.score),
        "game_score": int(res.game_score_estimate),
        "recorded_score": None if rec.recorded_score is None else int(rec.recorded_score),
        "n_good": res.n_good,
        "n_bad": res.n_bad,
        "n_miss": res.n_miss,
        "bomb_hits": res.bomb_hits,
        "wall_hits": res.wall_hits,
        "outcomes": outcome_table(beatmap, res, rec),
    }


def map_payload(beatmap: Beatmap) -> dict:
    """The map's own tables: note kinds, colours, directions, grid cells and times; bombs; arcs."""
    n, b = beatmap.notes, beatmap.bombs
    meta = beatmap.metadata or {}
    arcs = meta.get("arcs") or []
    roll = note_tracks(beatmap, float("nan"), device="cpu").roll.numpy()
    return {
        "song": str(meta.get("song_name") or ""),
        "author": str(meta.get("song_author") or ""),
        "mapper": str(meta.get("level_author") or ""),
        "difficulty": str(beatmap.difficulty),
        "characteristic": str(beatmap.characteristic),
        "njs": float(beatmap.njs),
        "duration": float(beatmap.song_duration),
        "notes": {
            "n": len(n),
            "time": b64(n.time, np.float32),
            "color": b64(n.color, np.int8),
            "direction": b64(n.direction, np.int8),
            "kind": b64(n.kind, np.int8),
            "x": b64(np.clip(n.x, -128, 127), np.int8),
            "y": b64(np.clip(n.y, -128, 127), np.int8),
            "roll": b64(roll, np.float32),
        },
        "bombs": {"n": len(b), "time": b64(b.time, np.float32)},
        "walls": {"n": len(beatmap.walls)},
        "arcs": {"n": len(arcs), "color": b64([a["color"] for a in arcs], np.int8)},
    }


def build_payload(beatmap: Beatmap, plays: list[ViewerPlay], rate: float = MAX_RATE, stride: int = 1) -> dict:
    """The viewer's data for ``plays`` (one or more trajectories) on ``beatmap``."""
    if not plays:
        raise ReplayError("the viewer needs at least one play", field="plays")
    if stride < 1:
        raise ReplayError(f"sample stride must be >= 1, got {stride}", field="stride")
    return {
        "version": PAYLOAD_VERSION,
        "map": map_payload(beatmap),
        "plays": [play_payload(beatmap, p, rate, stride) for p in plays],
    }
