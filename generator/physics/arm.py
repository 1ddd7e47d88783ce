"""The body's arm in closed form: numpy forward kinematics of ``body.py``'s arm chain, and the joint angles within
their AAOS ranges that bring its controller nearest to a target hilt and blade (vectorised over any leading shape).

The world's motion model (``generator/world/motion.py``) plans its players' swings as keyframe poses; this module
turns each into the arm's joint angles, and the world interpolates those, so every frame is a pose the physics
body can take. Both use the MJCF chain of ``body._arm`` (coordinates of the recordings: x to the side, y up,
z forward; the arm hangs along −y; the torso upright, so the shoulder is the chain's origin):

    shoulder  flexion about −x, abduction about σz, rotation about −σy       (σ = −1 left, +1 right)
    elbow     flexion about −x, after the upper arm (UPPER_ARM · H along −y)
    wrist     pronation about −σy, flexion about −σz, deviation about −x, after the forearm (FOREARM · H)
    controller at HAND_COM · HAND · H along the hand's −y, turned by the grip (MJCF euler x then y)

MuJoCo composes a body's joints in order, each about its axis in the frame the joints before it left
(R = R₁(q₁) R₂(q₂) R₃(q₃)); ``tests/test_physics.py`` checks :func:`forward` against ``mj_kinematics``.

:func:`solve` asks for the hilt's place and the blade's direction only: TorchSaber reads nothing else
(``torchsaber/saber.py``), and the tracker weighs the roll about the blade at 0.1 (``TrackConfig.roll_weight``).
Its first guess is closed-form (:func:`guess`): the elbow on its circle about the shoulder → wrist line by a rule
fitted to the tracker's postures on real replays (``SWIVEL``), the roll that leaves the wrist the least rotation,
every angle clipped to its range. A few damped least-squares steps, clipped to the ranges, then bring the hilt
and blade nearest to the targets.
"""

from __future__ import annotations

import numpy as np

from generator.physics.body import ELBOW, FOREARM, GRIP, HAND, HAND_COM, SHOULDER_S, UPPER_ARM, WRIST

JOINTS = ("sh_flex", "sh_abd", "sh_rot", "elbow", "pro", "flex", "dev")
_SERVOS = (SHOULDER_S["flex"], SHOULDER_S["abd"], SHOULDER_S["rot"], ELBOW, WRIST["pro"], WRIST["flex"], WRIST["dev"])
LOWER = np.radians([s.range[0] for s in _SERVOS])
UPPER = np.radians([s.range[1] for s in _SERVOS])
# The elbow's direction off the shoulder → wrist line, as weights of directions (each taken ⟂ to that line):
# a least-squares fit to the elbows of the tracker's kinematic IK on the 4 BSOR replays (every 2nd frame of their
# first 60 s, 12 000 hand-frames; benchmarks/world_arm.py): swivel error p50 18°, p90 39° (elbow straight
# down: 28°, 136°).
SWIVEL = {"down": 0.36, "out": 0.11, "blade": -0.85, "forward": -0.76, "side": 0.17}
SOLVE_ITERATIONS = 6
DAMPING = 0.05  # DLS λ (rad-scale): small against the task rows, enough to keep near-singular steps short
BLADE_WEIGHT = 1.0  # m per rad: a blade turned by θ moves its 1 m tip by θ m, as far as the hilt moving θ m
MAX_STEP = 0.5  # rad per joint per iteration


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def axis_rotation(axis, angle) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about a fixed unit ``axis`` (3,) by ``angle`` (...) radians (Rodrigues)."""
    a = np.asarray(axis, np.float64)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    angle = np.asarray(angle, np.float64)
    c, s = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def grip_matrix(grip: tuple[float, float] = GRIP) -> np.ndarray:
    """The controller's rotation in the hand's frame: MJCF euler (tilt, lean, 0), intrinsic x then y."""
    return axis_rotation((1.0, 0.0, 0.0), np.radians(grip[0])) @ axis_rotation((0.0, 1.0, 0.0), np.radians(grip[1]))


_GRIP = grip_matrix()  # the body's grip (body.GRIP), computed once


def _axes(sigma: float) -> tuple[tuple[int, float], ...]:
    """The 7 joints' axes in their bodies' frames as (index of x/y/z, sign), JOINTS order."""
    return ((0, -1.0), (2, sigma), (1, -sigma), (0, -1.0), (1, -sigma), (2, -sigma), (0, -1.0))


_DOWN = np.array([0.0, -1.0, 0.0])


def _chain(q: np.ndarray, sigma: float, height, joints: bool = True) -> dict:
    """Forward kinematics from a shoulder at the origin, components first (every vector a list of its x, y, z
    arrays of shape q.shape[:-1], so each step is an operation on whole arrays with no axis of 3): controller
    position ``pos``, rotation ``mat`` (mat[r][k]: row r of column k), ``blade`` (its column 2) and (``joints``)
    every joint's world ``axes`` and ``origins``, for the Jacobian. Rotations are kept as columns and turned in
    place (R ← R·R_i(φ) turns the two columns other than i), which keeps it a few array operations a joint."""
    h = np.asarray(height, np.float64)
    cols = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # cols[i][k]: component k of column i
    axes, origins = [], []
    origin = [0.0, 0.0, 0.0]
    for j, (i, sign) in enumerate(_axes(sigma)):
        if j in (3, 4):
            t = (UPPER_ARM if j == 3 else FOREARM) * h
            origin = [origin[k] - t * cols[1][k] for k in range(3)]
        if joints:
            axes.append([sign * cols[i][k] for k in range(3)])
            origins.append(origin)
        phi = sign * q[..., j]
        c, s_ = np.cos(phi), np.sin(phi)
        a, b = (i + 1) % 3, (i + 2) % 3
        cols[a], cols[b] = (
            [c * cols[a][k] + s_ * cols[b][k] for k in range(3)],
            [c * cols[b][k] - s_ * cols[a][k] for k in range(3)],
        )
    t = HAND_COM * HAND * h
    pos = [origin[k] - t * cols[1][k] for k in range(3)]
    g = _GRIP
    mat = [[cols[0][r] * g[0, k] + cols[1][r] * g[1, k] + cols[2][r] * g[2, k] for k in range(3)] for r in range(3)]
    out = {"pos": pos, "mat": mat, "blade": [mat[r][2] for r in range(3)]}
    if joints:
        out.update(axes=axes, origins=origins)
    return out


def _stack(parts: list, shape: tuple) -> np.ndarray:
    """Components (a list of arrays or floats, nested once for matrices) as one array (shape + (3,) or (3, 3)),
    each written in place (no intermediate copies: the same numbers as stacking them)."""
    nested = isinstance(parts[0], list)
    out = np.empty(shape + ((len(parts), len(parts[0])) if nested else (len(parts),)))
    for i, p in enumerate(parts):
        if nested:
            for k, v in enumerate(p):
                out[..., i, k] = v
        else:
            out[..., i] = p
    return out


def forward(q: np.ndarray, sigma: float, height, shoulder: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controller positions (..., 3) and rotation matrices (..., 3, 3) of joint angles ``q`` (..., 7) in JOINTS
    order (radians), for the arm on side ``sigma`` of a body of ``height`` whose shoulder is at ``shoulder``
    (..., 3) with the torso upright."""
    c = _chain(q, sigma, height, joints=False)
    shape = np.broadcast_shapes(q.shape[:-1], np.shape(height))
    return shoulder + _stack(c["pos"], shape), _stack(c["mat"], shape)


def _wrist_angles(r: np.ndarray, sigma: float) -> np.ndarray:
    """(pro, flex, dev) (..., 3) of a wrist rotation r = R(−σy, pro) R(−σz, flex) R(−x, dev): the intrinsic
    y-z-x Euler angles (a, b, c) of r with a = −σ·pro, b = −σ·flex, c = −dev."""
    a = np.arctan2(-r[..., 2, 0], r[..., 0, 0])
    b = np.arcsin(np.clip(r[..., 1, 0], -1.0, 1.0))
    c = np.arctan2(-r[..., 1, 2], r[..., 1, 1])
    return np.stack([-sigma * a, -sigma * b, -c], -1)


def shoulder_angles(r_sh: np.ndarray, sigma: float) -> np.ndarray:
    """(flex, abd, rot) (..., 3) of r = R(−x, flex) R(σz, abd) R(−σy, rot): the intrinsic x-z-y Euler angles
    (a, b, c) with a = −flex, b = σ·abd, c = −σ·rot (the branch with |abd| ≤ 90°)."""
    a = np.arctan2(r_sh[..., 2, 1], r_sh[..., 1, 1])
    b = np.arcsin(np.clip(-r_sh[..., 0, 1], -1.0, 1.0))
    c = np.arctan2(r_sh[..., 0, 2], r_sh[..., 0, 0])
    return np.stack([-a, sigma * b, -sigma * c], -1)


def _swivel(n: np.ndarray, blade: np.ndarray, sigma: float) -> np.ndarray:
    """The elbow's unit direction (..., 3) off the shoulder → wrist line ``n``: SWIVEL's weighted sum taken ⟂ n
    (sideways where that part vanishes)."""
    w = SWIVEL
    v = (
        w["down"] * _DOWN
        + w["out"] * np.array([sigma, 0.0, 0.0])
        + w["blade"] * blade
        + w["forward"] * np.array([0.0, 0.0, 1.0])
        + w["side"] * sigma * np.cross([0.0, 1.0, 0.0], n)
    )
    e = v - (v * n).sum(-1, keepdims=True) * n
    fallback = np.array([sigma, 0.0, 0.0]) - (n[..., 0:1] * sigma) * n
    return _unit(np.where(np.linalg.norm(e, axis=-1, keepdims=True) > 1e-6, e, fallback))


def _arm_frames(wrist: np.ndarray, blade: np.ndarray, sigma: float, h: np.ndarray):
    """For a wrist at ``wrist`` from the shoulder: the elbow's flexion and the shoulder's and forearm's frames
    (the wrist first brought within the bent arm's reach)."""
    ua, fa = UPPER_ARM * h, FOREARM * h
    dist = np.linalg.norm(wrist, axis=-1, keepdims=True)
    near = np.sqrt(ua**2 + fa**2 + 2.0 * ua * fa * np.cos(UPPER[3]))  # the elbow bent fully
    d = np.clip(dist, near, 0.995 * (ua + fa))
    n = wrist / np.maximum(dist, 1e-12)
    e = _swivel(n, blade, sigma)
    cos_a = np.clip((ua**2 + d**2 - fa**2) / (2.0 * ua * d), -1.0, 1.0)
    upper = cos_a * n + np.sqrt(1.0 - cos_a**2) * e  # unit: shoulder → elbow
    fore = _unit(n * d - ua * upper)
    bend = np.arccos(np.clip((upper * fore).sum(-1), -1.0, 1.0))
    z = _unit(-e + (e * upper).sum(-1, keepdims=True) * upper)  # where the forearm bends to
    r_sh = np.stack([np.cross(-upper, z), -upper, z], -1)
    return bend, r_sh, r_sh @ axis_rotation((-1.0, 0.0, 0.0), bend)


def _least_wrist_turn(r_fa: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """The roll ρ (...) about the blade (R → R·Rz(ρ)) that leaves the wrist the least rotation in the forearm frame
    ``r_fa``: trace(r_faᵀ R Rz(ρ) Gᵀ) = A cos ρ + B sin ρ + const is largest at ρ = atan2(B, A)."""
    m = np.swapaxes(r_fa, -1, -2) @ mat
    g = _GRIP
    a = (m[..., :, 0] * g[:, 0] + m[..., :, 1] * g[:, 1]).sum(-1)
    b = (m[..., :, 1] * g[:, 0] - m[..., :, 0] * g[:, 1]).sum(-1)
    return np.arctan2(b, a)


def _frame_of(blade: np.ndarray) -> np.ndarray:
    """Some rotation (..., 3, 3) whose +z is ``blade`` (its roll is chosen later)."""
    ref = np.where(np.abs(blade[..., 1:2]) < 0.9, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    x = _unit(np.cross(ref, blade))
    return np.stack([x, np.cross(blade, x), blade], -1)


def guess(pos: np.ndarray, blade: np.ndarray, sigma: float, height) -> np.ndarray:
    """Closed-form joint angles (..., 7) for a controller at ``pos`` from the shoulder with its blade along
    ``blade`` (unit): the swivel rule, the least wrist turn, each angle clipped to its range."""
    h = np.asarray(height, np.float64)[..., None]
    hold = HAND_COM * HAND * h
    g = _GRIP
    mat = _frame_of(blade)
    centre = pos - hold * float(g[:, 2] @ _DOWN) * blade  # the wrist's place for any roll, on average
    _, _, r_fa = _arm_frames(centre, blade, sigma, h)
    mat = mat @ axis_rotation((0.0, 0.0, 1.0), _least_wrist_turn(r_fa, mat))
    r_hand = mat @ g.T
    bend, r_sh, r_fa = _arm_frames(pos - hold * (r_hand @ _DOWN), blade, sigma, h)
    q = np.concatenate(
        [shoulder_angles(r_sh, sigma), bend[..., None], _wrist_angles(np.swapaxes(r_fa, -1, -2) @ r_hand, sigma)], -1
    )
    return np.clip(q, LOWER, UPPER)


def solve(
    pos: np.ndarray,
    blade: np.ndarray,
    sigma: float,
    height,
    iterations: int = SOLVE_ITERATIONS,
    start: np.ndarray | None = None,
    pull: float = 0.0,
) -> np.ndarray:
    """Joint angles (..., 7) within their ranges that bring the controller nearest to ``pos`` (..., 3, from the
    shoulder) with its blade along ``blade`` (..., 3, unit): damped least squares from ``start`` (default
    :func:`guess`), position and blade direction (BLADE_WEIGHT m per rad), each step clipped to MAX_STEP and to
    the ranges; ``pull`` (per rad, against the task's metres) keeps the joints near ``start`` where the task
    leaves them free (the elbow's swivel, the roll), so neighbouring poses get neighbouring postures."""
    start = guess(pos, blade, sigma, height) if start is None else np.array(start, np.float64)
    q = start
    reg = (DAMPING**2 + pull**2) * np.eye(7)
    shape = q.shape[:-1]
    for _ in range(iterations):
        c = _chain(q, sigma, height)
        jac = _jacobian_t(c, shape)  # (..., 7, 6) = Jᵀ
        err = np.stack(
            [pos[..., k] - c["pos"][k] for k in range(3)]
            + [BLADE_WEIGHT * (blade[..., k] - c["blade"][k]) for k in range(3)],
            -1,
        )
        lhs = jac @ np.swapaxes(jac, -1, -2) + reg
        step = np.linalg.solve(lhs, (jac @ err[..., None]) + pull**2 * (start - q)[..., None])[..., 0]
        q = np.clip(q + np.clip(step, -MAX_STEP, MAX_STEP), LOWER, UPPER)
    return q


def _cross(a: list, b: list) -> list:
    """a × b of component lists (the products and differences numpy's cross makes, in its order)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _jacobian_t(c: dict, shape: tuple) -> np.ndarray:
    """Jᵀ (..., 7, 6) of the chain ``c``: per joint, the hilt's motion (axis × (hilt − joint)) and the blade's
    (axis × blade, BLADE_WEIGHT m per rad) for a unit turn."""
    out = np.empty(shape + (len(c["axes"]), 6))
    for j, (ax, org) in enumerate(zip(c["axes"], c["origins"])):
        jp = _cross(ax, [c["pos"][k] - org[k] for k in range(3)])
        jb = [v * BLADE_WEIGHT for v in _cross(ax, c["blade"])]
        for k, v in enumerate(jp + jb):
            out[..., j, k] = v  # written in place: the numbers np.stack would copy
    return out
