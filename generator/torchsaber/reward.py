"""The paper's candidate-selection reward for a window of frames: r = r_TS − λ_bomb·r_bomb + λ_obs·r_obs.

* r_TS: mean swing score (as the map score) over the colour notes whose song time falls inside the
  row's window — judged with the game's rules (:func:`generator.torchsaber.step.judge`, the step
  ``run_scene`` takes too) on the window's own frames and any committed context frames before it;
* r_bomb: number of bombs due in the window that a blade hits (each bomb once, however many frames the
  blade stays in);
* r_obs: the distance bonus in [−1, 0] (0 far from every wall, −1 with the head inside), from
  :mod:`generator.torchsaber.walls`.

Differences from the official implementation, on purpose: angles are floats (no int8 overflow),
crouch walls are boxes with a real bottom (a head below them is safe), the wall's far face is
exactly ``njs × duration`` deep, and the post-swing walks over every frame of the window after the cut
(it is not cut short when the note leaves a visibility window).
"""

from __future__ import annotations

from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch

from generator.torchsaber.scene import Scene, host
from generator.torchsaber.step import SimConfig, check_context_frames, check_scene_rows, judge


@dataclass(frozen=True)
class Lambdas:
    bomb: float = 1.0
    obstacle: float = 1.0


@torch.inference_mode()
def window_reward(
    scene: Scene,
    poses: torch.Tensor,
    frame_times: torch.Tensor,
    lambdas: Lambdas | tuple | None = None,
    config: SimConfig | None = None,
    context_frames: int = 0,
) -> torch.Tensor:
    """Reward (J, C) of candidate windows ``poses`` (J, C, T, 3, 7) at ``frame_times`` (J, T) on ``scene``
    (one height's, or a scene of several heights whose row j is row j's player: one call for players of every
    height, :func:`generator.torchsaber.scene.stack_rows`).

    ``context_frames`` k: the first k frames of every row are motion already committed (e.g. the last
    frames a rollout has chosen; candidates may share them or not), the other T − k the window proper.
    The context is judged with the rest — a cut early in the window gets the before-cut rating of a
    back-swing made in the context (the game walks up to 0.4 s back) — but only the window proper is
    rewarded: r_TS and r_bomb count the notes and bombs due after the last context frame's time and no
    later than the last frame (so consecutive windows whose context is the previous window's end count
    each note once), r_obs the head on the window proper's frames. k = 0 (default): the notes and bombs
    due in [first frame, last frame] and every frame.
    """
    lam = lambdas if isinstance(lambdas, Lambdas) else Lambdas(*lambdas) if lambdas is not None else Lambdas()
    dev = scene.device
    poses = torch.as_tensor(poses, device=dev, dtype=torch.float32)
    times = torch.as_tensor(frame_times, device=dev, dtype=torch.float64)
    k = check_context_frames(context_frames, times.shape[-1])
    check_scene_rows(scene, times.shape[0])
    t_host = host(times)
    groups = _window_groups(t_host)
    if len(groups) == 1:
        return _group_reward(scene, poses, times, t_host, lam, config, k)
    out = None
    for rows in groups:
        ix = torch.as_tensor(rows, device=dev)
        r = _group_reward(scene.take_rows(rows), poses[ix], times[ix], t_host[rows], lam, config, k)
        out = r.new_empty(poses.shape[:2]) if out is None else out
        out[ix] = r
    return out


def _window_groups(times: np.ndarray) -> list[list[int]]:
    """Rows whose windows lie close together in song time, in groups scored together.

    A group simulates every object due in the union of its rows' windows on each row, so rows far apart
    (jobs at different song positions) are split: a row joins a group while the group's span stays
    within twice the longest window (sorted by start, greedily)."""
    t = np.asarray(times.detach().cpu().numpy() if isinstance(times, torch.Tensor) else times)
    lo, hi = t[:, 0], t[:, -1]
    limit = 2.0 * float((hi - lo).max()) + 1e-9
    groups: list[list[int]] = []
    g_lo = g_hi = 0.0
    for r in sorted(range(len(lo)), key=lambda i: lo[i]):
        if groups and max(g_hi, hi[r]) - g_lo <= limit:
            groups[-1].append(r)
            g_hi = max(g_hi, hi[r])
        else:
            groups.append([r])
            g_lo, g_hi = lo[r], hi[r]
    return groups


_SMALL_WORK = 1 << 16  # rows × candidates × frames of a group below which it runs on one CPU thread


def _small_work(scene: Scene, rows: int, candidates: int, frames: int) -> bool:
    """Whether judging ``rows`` × ``candidates`` × ``frames`` on ``scene`` is small work: on a CPU, one thread
    (:func:`_cpu_threads`). A scene of several heights counts each height's rows on their own, as if each were
    its own call: stacking heights never moves a call onto the thread pool (whose split reductions can change
    a reward's last bits)."""
    per_height = rows if scene.row_heights is None else max(Counter(scene.row_heights).values())
    return per_height * candidates * frames <= _SMALL_WORK


@contextmanager
def _cpu_threads(limit: int, active: bool):
    """At most ``limit`` intra-op threads while active. A reward window's tensors are small: waking torch's
    thread pool for each of its ~800 operations costs more than it saves (on 2 cores, 32 candidates × 64
    frames took 6.8 ms with 2 threads and 4 ms with 1; benchmarks/RESULTS.md)."""
    old = torch.get_num_threads()
    lower = active and old > limit
    if lower:
        torch.set_num_threads(limit)
    try:
        yield
    finally:
        if lower:
            torch.set_num_threads(old)


def _group_reward(
    scene: Scene,
    poses: torch.Tensor,
    times: torch.Tensor,
    t_host: np.ndarray,
    lam: Lambdas,
    config: SimConfig | None,
    k: int,
) -> torch.Tensor:
    """window_reward of rows whose windows lie close together: one judgement of the objects that can count
    in any of their windows (``t_host``: ``times`` on the host; ``k`` context frames)."""
    small = scene.device.type == "cpu" and _small_work(scene, *poses.shape[:3])
    with _cpu_threads(1, small):
        window = scene.window(float(t_host[:, max(k - 1, 0)].min()), float(t_host[:, -1].max()))
        notes, bombs = _due(window.notes.time, times, k), _due(window.bombs.time, times, k)
        if not (len(window.walls) or bool(notes.any()) or bool(bombs.any())):
            return poses.new_zeros(poses.shape[:2])  # nothing counts (a break in the map): judge's own 0, unjudged
        v = judge(window, poses, times, config, note_mask=notes, bomb_mask=bombs, context_frames=k)
        return v.score - lam.bomb * v.bombs + lam.obstacle * v.walls.bonus


def _due(obj_time: torch.Tensor, times: torch.Tensor, k: int) -> torch.Tensor:
    """Which objects (J, M) are due in each row's window proper: after the last of its ``k`` context frames
    (with none, at or after its first frame) and at or before its last frame."""
    t = obj_time.view(1, -1)  # (1, M) float64
    after = t >= times[:, :1] if k == 0 else t > times[:, k - 1 : k]
    return after & (t <= times[:, -1:])
