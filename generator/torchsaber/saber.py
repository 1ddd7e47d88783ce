"""Saber geometry from controller poses: the blade as a hilt→tip segment.

The game's saber points along the controller transform's local +z; the blade runs from the
hilt (the transform origin) to about 1 m along it (GAME-FACTS.md, SimSaber README).
"""

from __future__ import annotations

import torch

BLADE_LENGTH = 1.0  # metres from hilt to tip


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4) in xyzw order."""
    qv = q[..., :3]  # (..., 3)
    w = q[..., 3:4]  # (..., 1)
    t = 2.0 * torch.cross(qv, v.expand_as(qv), dim=-1)  # (..., 3)
    return v + w * t + torch.cross(qv, t, dim=-1)


def saber_segment(pose: torch.Tensor, length: float = BLADE_LENGTH) -> tuple[torch.Tensor, torch.Tensor]:
    """Hilt and tip (..., 3) of sabers whose controller poses are ``pose`` (..., 7) = xyz + quat xyzw.

    The tip direction is the quaternion's rotation of local +z written out, (2(xz + wy), 2(yz − wx),
    1 − 2(x² + y²)) — the same algebra as :func:`quat_rotate` of (0, 0, 1), in a few passes instead of two
    cross products."""
    hilt = pose[..., :3]
    return hilt, hilt + length * _forward(pose[..., 3], pose[..., 4], pose[..., 5], pose[..., 6], -1)


def saber_blades(poses: torch.Tensor, length: float = BLADE_LENGTH) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Hilt and tip (3, 2, ..., F) of both sabers and the head (3, ..., F) of 3-point poses (..., F, 3, 7),
    components first (one transposing copy; every component is then a contiguous array).

    The same arithmetic as :func:`saber_segment`; the simulator's contact and rating steps work on this
    layout."""
    p = poses.movedim((-1, -2), (0, 1)).contiguous()  # (7, 3, ..., F)
    hilt = p[:3, 1:3]
    return hilt, hilt + length * _forward(p[3, 1:3], p[4, 1:3], p[5, 1:3], p[6, 1:3], 0), p[:3, 0]


def _forward(x, y, z, w, dim: int) -> torch.Tensor:
    """Local +z turned by the quaternion (x, y, z, w), stacked on ``dim``."""
    return torch.stack([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)], dim)


def aos(v: torch.Tensor) -> torch.Tensor:
    """A components-first array (3, ...) as a (..., 3) view (no copy)."""
    return v.movedim(0, -1)


def blades_aos(v: torch.Tensor) -> torch.Tensor:
    """Components-first blades (3, 2, ..., F) as (..., F, 2, 3) views (no copy), for the per-object steps
    (bombs, walls) written for that layout."""
    return v.movedim(0, -1).movedim(0, -2)
