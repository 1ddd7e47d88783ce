"""Objects of one difficulty file in beats, before tempo and sorting (shared by the v2/v3/v4 readers).

Also expands chains (v3 ``burstSliders`` / v4 ``chains``) into their cuttable links the way the game
does: a chain of ``sc`` segments has its head (an ordinary colour note at the chain's start, which
becomes a chain head) plus ``sc − 1`` links. Link i (1 ≤ i < sc) sits at beat
``hb + (tb − hb)·i/(sc − 1)`` and at ``B(t)`` with ``t = i/(sc − 1) · s`` on the quadratic Bézier from
the head to the tail whose middle control point lies half the head–tail distance from the head along
the head's cut direction (``s`` is the squish factor). Links are cut in any direction (direction 8);
their ``angle`` is the curve's tangent angle (0° = down, counter-clockwise positive, as note rotations).
Sources: ArcViewer's ChainManager and the BSMG wiki chain description.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .types import direction_angle  # rotation of each cut direction (degrees; its home says which way)

MAX_CHAIN_SEGMENTS = 512
MAX_SQUISH = 999.0  # editors cap the squish factor at 999 (ChroMapper)


def _f(n: int = 0) -> np.ndarray:
    return np.zeros(n, dtype=np.float64)


def _i(n: int = 0) -> np.ndarray:
    return np.zeros(n, dtype=np.int64)


@dataclass
class RawObjects:
    """Gameplay objects in beats, as written in one difficulty file."""

    version: str = ""
    note_beat: np.ndarray = field(default_factory=_f)
    note_x: np.ndarray = field(default_factory=_i)
    note_y: np.ndarray = field(default_factory=_i)
    note_c: np.ndarray = field(default_factory=_i)
    note_d: np.ndarray = field(default_factory=_i)
    note_a: np.ndarray = field(default_factory=_f)
    bomb_beat: np.ndarray = field(default_factory=_f)
    bomb_x: np.ndarray = field(default_factory=_i)
    bomb_y: np.ndarray = field(default_factory=_i)
    wall_beat: np.ndarray = field(default_factory=_f)
    wall_dur: np.ndarray = field(default_factory=_f)  # beats
    wall_x: np.ndarray = field(default_factory=_i)
    wall_y: np.ndarray = field(default_factory=_i)
    wall_w: np.ndarray = field(default_factory=_i)
    wall_h: np.ndarray = field(default_factory=_i)
    # chains: head beat/x/y/colour/direction/angle, tail beat/x/y, segments, squish
    chains: dict[str, np.ndarray] = field(default_factory=dict)
    # arcs: head beat/x/y/colour, tail beat/x/y (kept as metadata; used to mark arc heads/tails)
    arcs: dict[str, np.ndarray] = field(default_factory=dict)
    bpm_beats: np.ndarray | None = None  # tempo events in the difficulty file (None: none given)
    bpm_values: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)


def direction_vectors(d: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Unit vectors (lanes, layers) of cut directions plus angle offsets; (0, 0) for dot/any/unknown."""
    d = np.asarray(d)
    valid = (d >= 0) & (d <= 7)
    ang = np.deg2rad(direction_angle(d) + a)  # the angle of an invalid d is never used (the vector is 0)
    vec = np.stack([np.sin(ang), -np.cos(ang)], axis=-1)
    return np.where(valid[:, None], vec, 0.0)


def expand_chain_links(ch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Links of every chain: beat, pos_x, pos_y, colour, angle, chain index (vectorised)."""
    n = ch["hb"].shape[0] if ch else 0
    if n == 0:
        return {"beat": _f(), "pos_x": _f(), "pos_y": _f(), "c": _i(), "angle": _f(), "chain": _i()}
    sc = ch["sc"]
    nlinks = np.maximum(sc - 1, 0)
    chain = np.repeat(np.arange(n), nlinks)
    starts = np.cumsum(nlinks) - nlinks
    i = np.arange(chain.shape[0]) - np.repeat(starts, nlinks) + 1  # 1 .. sc-1
    frac = i / np.maximum(sc[chain] - 1, 1)
    beat = ch["hb"][chain] + (ch["tb"][chain] - ch["hb"][chain]) * frac
    p0 = np.stack([ch["hx"], ch["hy"]], axis=-1).astype(np.float64)
    p2 = np.stack([ch["tx"], ch["ty"]], axis=-1).astype(np.float64)
    dist = np.linalg.norm(p2 - p0, axis=-1)
    p1 = p0 + direction_vectors(ch["hd"], ch["ha"]) * (dist / 2.0)[:, None]
    t = (frac * ch["s"][chain])[:, None]
    q0, q1, q2 = p0[chain], p1[chain], p2[chain]
    pos = (1 - t) ** 2 * q0 + 2 * (1 - t) * t * q1 + t**2 * q2
    tan = 2 * (1 - t) * (q1 - q0) + 2 * t * (q2 - q1)
    angle = np.rad2deg(np.arctan2(tan[:, 0], -tan[:, 1] + 0.0))
    flat = np.hypot(tan[:, 0], tan[:, 1]) < 1e-9  # degenerate curve: keep the head's rotation
    hd = ch["hd"][chain]
    head_angle = direction_angle(hd) + ch["ha"][chain]
    angle = np.where(flat, head_angle, angle)
    return {"beat": beat, "pos_x": pos[:, 0], "pos_y": pos[:, 1], "c": ch["c"][chain], "angle": angle, "chain": chain}


def none_as_dot(raw: RawObjects) -> None:
    """Cut direction 9 (the game's ``None``: no arrow) is cut from any side like a dot: store it as 8."""
    none = raw.note_d == 9
    raw.meta["direction_none_notes"] = int(none.sum())
    if none.any():
        raw.note_d = np.where(none, 8, raw.note_d)
