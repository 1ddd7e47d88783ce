"""The paper's candidate-selection reward for a window of frames: r = r_TS − λ_bomb·r_bomb + λ_obs·r_obs.

* r_TS: mean swing score (as the map score) over the colour notes whose song time falls inside the
  row's window — judged with the game's rules on the window's own frames;
* r_bomb: number of bombs hit in the window (each bomb once, however many frames the blade stays in);
* r_obs: the distance bonus in [−1, 0] (0 far from every wall, −1 with the head inside), from
  :mod:`generator.torchsaber.walls`.

Differences from the official implementation, on purpose: angles are floats (no int8 overflow),
crouch walls are boxes with a real bottom (a head below them is safe), the wall's far face is
exactly ``njs × duration`` deep, and the post-swing walks over every frame of the window after the cut
(it is not cut short when the note leaves a visibility window).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np
import torch

from generator.torchsaber.cuts import bomb_contacts, note_contacts
from generator.torchsaber.placement import Tracks, WallBoxes
from generator.torchsaber.saber import aos, blades_aos, saber_blades
from generator.torchsaber.simulate import Scene, SimConfig, _check_poses, _rate, note_swing
from generator.torchsaber.walls import wall_contacts


@dataclass(frozen=True)
class Lambdas:
    bomb: float = 1.0
    obstacle: float = 1.0


@torch.inference_mode()
def window_reward(scene: Scene, poses: torch.Tensor, frame_times: torch.Tensor, lambdas: Lambdas | tuple | None = None,
                  config: SimConfig | None = None) -> torch.Tensor:
    """Reward (J, C) of candidate windows ``poses`` (J, C, T, 3, 7) at ``frame_times`` (J, T) on ``scene``."""
    lam = lambdas if isinstance(lambdas, Lambdas) else Lambdas(*lambdas) if lambdas is not None else Lambdas()
    dev = scene.device
    poses = torch.as_tensor(poses, device=dev, dtype=torch.float32)
    times = torch.as_tensor(frame_times, device=dev, dtype=torch.float64)
    t_host = _host(times)
    groups = _window_groups(t_host)
    if len(groups) == 1:
        return _group_reward(scene, poses, times, t_host, lam, config)
    out = None
    for rows in groups:
        ix = torch.as_tensor(rows, device=dev)
        r = _group_reward(scene, poses[ix], times[ix], t_host[rows], lam, config)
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


_SMALL_WORK = 1 << 16   # frames × candidates of a group below which it runs on one CPU thread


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


def _group_reward(scene: Scene, poses: torch.Tensor, times: torch.Tensor, t_host: np.ndarray, lam: Lambdas,
                  config: SimConfig | None) -> torch.Tensor:
    """window_reward of rows whose windows lie close together (one simulation over their objects);
    ``t_host``: ``times`` on the host."""
    small = scene.device.type == "cpu" and poses.shape[0] * poses.shape[1] * poses.shape[2] <= _SMALL_WORK
    with _cpu_threads(1, small):
        return _simulate_group(scene, poses, times, t_host, lam, config)


def _simulate_group(scene: Scene, poses: torch.Tensor, times: torch.Tensor, t_host: np.ndarray, lam: Lambdas,
                    config: SimConfig | None) -> torch.Tensor:
    window = _window_scene(scene, float(t_host[:, 0].min()), float(t_host[:, -1].max()))
    t0, t1 = times[:, :1], times[:, -1:]
    nt = window.notes.time.view(1, -1)
    mask = (nt >= t0) & (nt <= t1)
    score, bomb_hit, wall_bonus = _score_parts(window, poses, times, config or SimConfig(), mask)
    bt = window.bombs.time.view(1, 1, -1)
    in_win = (bt >= t0.unsqueeze(-1)) & (bt <= t1.unsqueeze(-1))
    r_bomb = (bomb_hit & in_win).sum(-1).float()
    return score - lam.bomb * r_bomb + lam.obstacle * wall_bonus


def _score_parts(scene: Scene, poses: torch.Tensor, times: torch.Tensor, cfg: SimConfig, note_mask: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``run_scene``'s score (J, C), bomb hits (J, C, B) and wall bonus (J, C), nothing else.

    The same steps as :func:`generator.torchsaber.simulate.run_scene` (tests/test_torchsaber_reward_equiv.py
    checks they agree) without the outcome tables a reward never reads: cut times, distances and
    blade-at-cut positions, bomb and wall hit times."""
    _check_poses(poses, times)
    hs, ts, hd = saber_blades(poses)                          # (3, 2, J, C, F), head (3, J, C, F)
    c = note_contacts(scene.notes, scene.colour, scene.dot, hs, ts, hd, times, cfg.cut, lean=True,
                      components_first=True)
    good = c.right & (c.dir_dev <= cfg.cut.direction_tolerance) & (c.speed >= cfg.cut.min_speed)
    pre, post = _rate(hs, ts, hd, times, c, scene.colour, good)
    swing = note_swing(scene.swing_coef, pre, post, good)
    J, C = poses.shape[:2]
    counted = scene.scoring_note.view(1, 1, -1) & note_mask.view(J, 1, -1)
    n = counted.sum(-1)
    score = torch.where(n > 0, (swing * counted).sum(-1) / n.clamp(min=1), torch.zeros(J, C, device=scene.device))
    head = aos(hd)
    b_hit, _ = bomb_contacts(scene.bombs, blades_aos(hs), blades_aos(ts), head, times, cfg.cut)
    wc = wall_contacts(scene.walls, head, times, cfg.wall_margin)
    return score, b_hit, wc.bonus


def _host(t: torch.Tensor) -> np.ndarray:
    """``t`` as a numpy array (a view on CPU, a copy from a GPU)."""
    return t.detach().numpy() if t.device.type == "cpu" else t.detach().cpu().numpy()


def _span(t_sorted: np.ndarray, lo: float, hi: float) -> slice:
    """Indices of the sorted times in [lo, hi] as a slice (views, no gather)."""
    a = int(np.searchsorted(t_sorted, lo, side="left"))
    return slice(a, max(a, int(np.searchsorted(t_sorted, hi, side="right"))))


def _window_scene(scene: Scene, lo: float, hi: float) -> Scene:
    """The scene restricted to the objects that can count in some row's window ([lo, hi] song seconds).

    Only notes and bombs due inside [earliest window start, latest window end] can count (the reward
    masks the rest per row, and every note is judged on its own), so the others are dropped: this
    changes no reward and keeps the simulated work to the window's objects. Objects are time-sorted
    (Beatmap), so the selection is a slice (found on the host: no device round trips per field)."""
    n, b, w = scene.notes, scene.bombs, scene.walls
    if scene.time_sorted:
        ns, bs = _span(_host(n.time), lo, hi), _span(_host(b.time), lo, hi)
    else:
        nt, bt = _host(n.time), _host(b.time)
        ns = torch.as_tensor(np.flatnonzero((nt >= lo) & (nt <= hi)), device=scene.device)
        bs = torch.as_tensor(np.flatnonzero((bt >= lo) & (bt <= hi)), device=scene.device)
    wt, wd = _host(w.time), _host(w.duration)
    wsel = np.flatnonzero((wt <= hi + 1.0) & (wt + wd >= lo - 1.0))
    if wsel.size != len(w):
        ix = torch.as_tensor(wsel, device=scene.device)
        w = WallBoxes(w.time[ix], w.duration[ix], w.x0[ix], w.x1[ix], w.y0[ix], w.y1[ix], w.njs)
    kind = scene.kind[ns] if isinstance(ns, slice) else scene.kind[ns.cpu().numpy()]
    return replace(scene, notes=Tracks(n.time[ns], n.x[ns], n.y_end[ns], n.gravity[ns], n.roll[ns], n.njs, n.hjd),
                   colour=scene.colour[ns], dot=scene.dot[ns], kind=kind, scoring_note=scene.scoring_note[ns],
                   swing_coef=scene.swing_coef[:, ns],
                   bombs=Tracks(b.time[bs], b.x[bs], b.y_end[bs], b.gravity[bs], b.roll[bs], b.njs, b.hjd), walls=w)
