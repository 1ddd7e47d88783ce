"""Collision primitives on batched tensors: swept segments against boxes and spheres.

All functions broadcast over leading axes; the last axis is xyz. Segments are ``p0 → p1`` with the
parameter s ∈ [0, 1]; boxes are axis-aligned in the coordinates given (callers first move points
into the object's own frame, which handles oriented boxes and the object's own motion).
"""

from __future__ import annotations

import torch

_EPS = 1e-9
_BIG = 1e9


def segment_box(
    p0: torch.Tensor, p1: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Slab test of segments ``p0 → p1`` (..., 3) against boxes ``[lo, hi]`` (broadcastable (..., 3)).

    Returns ``(hit, s_enter)``: whether the segment touches the box and the segment parameter in
    [0, 1] where it first does (``_BIG`` where it does not).
    """
    d = p1 - p0
    # a zero component becomes ±ε: the slab of an axis the segment does not move along then gives
    # (−huge, +huge) when p0 is inside it (no constraint) and a same-signed huge pair when outside
    d = torch.where(d.abs() < _EPS, _EPS, d)
    inv = 1.0 / d
    ta = (lo - p0) * inv
    tb = (hi - p0) * inv
    s_in = torch.minimum(ta, tb).amax(dim=-1).clamp(min=0.0)
    s_out = torch.maximum(ta, tb).amin(dim=-1).clamp(max=1.0)
    hit = s_in <= s_out
    return hit, torch.where(hit, s_in, _BIG)


def segment_boxes(
    p0: torch.Tensor, p1: torch.Tensor, boxes: list[tuple[torch.Tensor, torch.Tensor]], dim: int = -1
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """:func:`segment_box` of the same segments against several boxes (shares the division).

    Written with each box's centre c and half size h: the slab entry/exit parameters along an axis are
    (c − p0)/d ∓ h/|d|, which needs fewer passes over the (..., 3) arrays than min/max of the two faces.
    ``dim``: the xyz axis (0: components first, (3, ...), much faster on CPU for big batches)."""
    d = p1 - p0
    d = torch.where(d.abs() < _EPS, _EPS, d)
    inv = d.reciprocal()
    ainv = inv.abs()
    out = []
    for lo, hi in boxes:
        q = ((lo + hi) * 0.5 - p0) * inv
        r = ((hi - lo) * 0.5) * ainv
        s_in = (q - r).amax(dim=dim).clamp(min=0.0)
        s_out = (q + r).amin(dim=dim).clamp(max=1.0)
        hit = s_in <= s_out
        out.append((hit, torch.where(hit, s_in, _BIG)))
    return out


def segment_sphere(p0: torch.Tensor, p1: torch.Tensor, radius: float) -> torch.Tensor:
    """Whether segments ``p0 → p1`` (..., 3), given relative to a sphere's centre, come within ``radius``."""
    d = p1 - p0
    s = (-(p0 * d).sum(-1) / (d * d).sum(-1).clamp(min=_EPS)).clamp(0.0, 1.0)
    closest = p0 + s.unsqueeze(-1) * d
    return (closest * closest).sum(-1) <= radius * radius


def point_box_distance(p: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Euclidean distance (...) from points ``p`` (..., k) to boxes ``[lo, hi]``; 0 inside."""
    gap = torch.maximum(lo - p, p - hi).clamp(min=0.0)
    return gap.norm(dim=-1)
