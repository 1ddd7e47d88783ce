"""Head against walls: per-wall hits, frames inside, and a distance bonus for candidate selection.

Only the (wall, frame) pairs where a wall can overlap the head in depth are visited (a ragged list
built with ``repeat_interleave``), so long maps with hundreds of walls stay cheap. The head is a
point (the game tests the headset position against the wall's box); a crouch wall (bottom at
0.1 + 0.6·2 m + offset) therefore never hits a head that stays below it, and the far face sits at
exactly ``njs × duration`` behind the front (no extra margin).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from generator.torchsaber.collide import point_box_distance
from generator.torchsaber.placement import Z_ARRIVE, WallBoxes, wall_z_range


@dataclass
class WallContacts:
    hit: torch.Tensor  # (J, C, W) bool: the head entered the wall
    hit_time: torch.Tensor  # (J, C, W) float64 first frame time inside (NaN if never)
    frames_inside: torch.Tensor  # (J, C) long: frames with the head inside any wall
    bonus: torch.Tensor  # (J, C) float in [−1, 0]: mean over depth-overlapping frames of
    # min(xy distance to the wall / margin, 1) − 1 (0 when no wall is near)


def wall_contacts(walls: WallBoxes, head: torch.Tensor, times: torch.Tensor, margin: float = 0.5) -> WallContacts:
    """Head ``head`` (J, C, F, 3) against ``walls`` at frame ``times`` (J, F) float64 (row j against
    ``walls.row(j)``: its own height's boxes in a scene of several heights)."""
    J, C, F = head.shape[:3]
    Wn = len(walls)
    dev = head.device
    hit = torch.zeros(J, C, Wn, dtype=torch.bool, device=dev)
    hit_time = torch.full((J, C, Wn), float("nan"), dtype=torch.float64, device=dev)
    inside_frames = torch.zeros(J, C, dtype=torch.long, device=dev)
    bonus = torch.zeros(J, C, device=dev)
    if Wn == 0 or F == 0:
        return WallContacts(hit, hit_time, inside_frames, bonus)
    boxes = walls
    for j in range(J):  # jobs are few; everything inside is batched over walls × frames × candidates
        t, walls = times[j], boxes.row(j)
        hz = head[j, ..., 2]
        zmin, zmax = float(hz.min()) - 0.01, float(hz.max()) + 0.01
        ta = walls.time + (Z_ARRIVE - zmax) / walls.njs
        tb = walls.time + walls.duration + (Z_ARRIVE - zmin) / walls.njs
        start = torch.searchsorted(t, ta)
        end = torch.searchsorted(t, tb, right=True)
        counts = (end - start).clamp(min=0)
        P = int(counts.sum())
        if P == 0:
            continue
        wid = torch.repeat_interleave(torch.arange(Wn, device=dev), counts)
        offsets = torch.cumsum(counts, 0) - counts
        frame = start[wid] + torch.arange(P, device=dev) - offsets[wid]
        tp = t[frame]
        front, back = wall_z_range(walls, wid, tp)  # (P,)
        hp = head[j][:, frame]  # (C, P, 3)
        zin = (hp[..., 2] >= front) & (hp[..., 2] <= back)
        lo = torch.stack([walls.x0[wid], walls.y0[wid]], -1)
        hi = torch.stack([walls.x1[wid], walls.y1[wid]], -1)
        dxy = point_box_distance(hp[..., :2], lo, hi)  # (C, P)
        inside = zin & (dxy <= 0.0)
        hit_j = torch.zeros(C, Wn, dtype=torch.long, device=dev).index_add_(1, wid, inside.long()) > 0
        hit[j] = hit_j
        tfirst = torch.where(inside, tp.expand(C, P), torch.full((C, P), float("inf"), dtype=torch.float64, device=dev))
        first = torch.full((C, Wn), float("inf"), dtype=torch.float64, device=dev)
        first = first.scatter_reduce(1, wid.expand(C, P), tfirst, reduce="amin")
        hit_time[j] = torch.where(torch.isfinite(first), first, torch.full_like(first, float("nan")))
        per_frame = torch.zeros(C, F, dtype=torch.long, device=dev).index_add_(1, frame, inside.long())
        inside_frames[j] = (per_frame > 0).sum(-1)
        near = zin.float()
        val = (dxy / margin).clamp(max=1.0) - 1.0
        n = near.sum(-1)
        bonus[j] = torch.where(n > 0, (val * near).sum(-1) / n.clamp(min=1.0), torch.zeros_like(n))
    return WallContacts(hit, hit_time, inside_frames, bonus)
