"""Vectors stored components first, (3, ...): dot and cross products, lengths, angles, frame changes.

The simulator's hot steps keep xyz as the leading axis: each component is then one contiguous array,
and torch's CPU kernels run many times faster on those than on the strided components and size-3
reductions of the (..., 3) layout (benchmarks/torchsaber.py: the window reward went from 6 to 4 ms).
"""

from __future__ import annotations

import math

import torch

_DEG = 180.0 / math.pi  # radians → degrees
_SMALL_CROSS = 3 * 2048  # elements below which torch's cross kernel beats the per-component form


def dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a · b (broadcasting); a sum over the leading axis runs vectorised along the contiguous rest."""
    return (a * b).sum(0)


def norm(v: torch.Tensor) -> torch.Tensor:
    """|v|."""
    return dot(v, v).sqrt()


def cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a × b (broadcasting)."""
    if max(a.numel(), b.numel()) <= _SMALL_CROSS:  # one kernel call wins on few vectors
        return torch.linalg.cross(*torch.broadcast_tensors(a, b), dim=0)
    return torch.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle in degrees between a and b; 0 when either is zero (as Unity's Vector3.Angle).

    atan2(|a×b|, a·b) instead of acos(dot) keeps small angles exact in float32."""
    c = cross(a, b)
    return torch.atan2(norm(c), dot(a, b)) * _DEG  # (× 180/π: torch.rad2deg is slow on CPU)


def to_local(v: torch.Tensor, mt: torch.Tensor) -> torch.Tensor:
    """Vectors v into another frame: v @ mt with ``mt`` (3, n, ...) the matrix axes first (n ≤ 3: only
    the first n components of the result), (n, ...)."""
    return (v.unsqueeze(1) * mt).sum(0)
