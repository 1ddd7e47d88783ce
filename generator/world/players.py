"""Simulated human players: latent traits that the motion model turns into motion.

Traits (kept in the world's players.csv, never shown to models) come from a shared general skill, one
*style* axis that trades speed against precision (so the population holds fast-but-imprecise and
precise-but-slow players) and a few small independent factors:

* ``speed``      → max swing rate (deg/s) and hand speed (m/s): limits back-swing/follow-through on
                   dense patterns and hand travel on jumps (streams, jumpy maps);
* ``precision``  → timing and direction noise: costs cuts on high-NJS maps and angled patterns;
* ``reaction``   → how much reaction time the player needs: short jump durations hurt;
* ``style``      → preferred back-swing/follow-through amplitudes (swing points on every map);
* ``hand``       → how much weaker the off hand is (maps that load that hand);
* ``patterns``   → capacities for streams (notes/s a hand keeps up with), jumps (hand travel speed)
                   and tech (cuts far from a plain down/up flow): notes beyond a capacity are missed
                   almost surely, notes within it almost never — so which maps are hard depends on
                   how each map's notes sit against each player's capacities;
* ``cross``      → crossover / reach skill; plus height, reach, bomb/wall awareness, idle posture,
                   head sway and fatigue rate.

``skill`` (a scalar summary) is what players choose maps by (playmatrix.py).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

TRAITS = (
    "height",
    "skill",
    "timing_sd",
    "spatial_sd",
    "dir_sd",
    "swing_rate",
    "hand_speed",
    "backswing",
    "followthrough",
    "arm_gain",
    "weak_hand",
    "weakness",
    "reach",
    "cross_skill",
    "stream_cap",
    "tech_cap",
    "reaction_need",
    "bomb_awareness",
    "wall_awareness",
    "anticipation",
    "fatigue_rate",
    "sway_amp",
    "sway_freq",
    "posture_y",
    "lean_x",
)


def sample_players(n: int, rng: np.random.Generator) -> pd.DataFrame:
    """``n`` players with ids p00000…; columns TRAITS. Deterministic for the generator state."""
    g = rng.standard_normal(n)  # general skill
    z = rng.standard_normal((n, 10))  # independent factors
    # one style axis trades speed against precision (fast-but-imprecise ↔ precise-but-slow); both
    # also share the general skill. Pattern capacities load on the same axis: the world's player × map
    # interaction is concentrated in few dimensions, as in real play ("a speed player", "a tech player").
    style = z[:, 0]
    speed = 0.4 * g + 0.9 * style + 0.2 * z[:, 1]
    precision = 0.4 * g - 0.9 * style + 0.2 * z[:, 1]
    reaction = 0.4 * g + 0.92 * z[:, 2]
    u = rng.random((n, 8))
    w = rng.standard_normal((n, 3))
    height = (
        np.round(np.clip(rng.normal(1.76, 0.08, n), 1.5, 2.05) * 10.0) / 10.0
    )  # 10 cm steps (few TorchSaber scenes per map)
    df = pd.DataFrame(
        {
            "player_id": [f"p{i:05d}" for i in range(n)],
            "height": height,
            "timing_sd": 0.034 * np.exp(-0.42 * precision),  # s
            "spatial_sd": 0.07 * np.exp(-0.3 * precision + 0.25 * z[:, 3]),  # m
            "dir_sd": 13.0 * np.exp(-0.35 * precision + 0.2 * z[:, 4]),  # degrees
            "swing_rate": 2400.0 * np.exp(0.23 * speed),  # deg/s, peak blade angular speed (v2: tip speeds match real)
            "hand_speed": 5.5
            * np.exp(0.25 * g + 0.55 * style + 0.15 * w[:, 1]),  # m/s, hand travel between notes (jumps)
            "backswing": np.clip(
                rng.normal(170.0, 25.0, n), 90.0, 240.0
            ),  # deg before the planned cut (measured ≈ 40° less: TorchSaber's contact comes early)
            "followthrough": np.clip(
                rng.normal(140.0, 22.0, n), 75.0, 205.0
            ),  # deg after the cut (real: ~135 measured)
            "arm_gain": np.clip(
                rng.normal(0.10, 0.018, n), 0.055, 0.155
            ),  # the arm's share of the swing: motion.ARM_SHARE × this / 0.10
            "weak_hand": (u[:, 0] >= 0.85).astype(np.int64),  # 0 left (right-handed), 1 right
            "weakness": 0.45 * u[:, 1] ** 1.5,
            "reach": np.clip(0.43 * height * np.exp(0.05 * z[:, 6]), 0.6, 0.95),  # m, shoulder to comfortable hilt
            "cross_skill": np.clip(0.5 + 0.25 * g + 0.2 * z[:, 7], 0.0, 1.0),
            # pattern capacities (tied to skill and style): the fastest stream a hand
            # keeps up with (notes/s) and how far from a plain up/down flow a cut may be (tech, degrees)
            "stream_cap": 6.5 * np.exp(0.25 * g + 0.55 * style + 0.15 * w[:, 0]),
            "tech_cap": 130.0 * np.exp(0.25 * g - 0.55 * style + 0.15 * w[:, 2]),
            "reaction_need": 0.5 * np.exp(-0.25 * reaction),  # s of reaction time wanted
            "bomb_awareness": np.clip(0.6 + 0.2 * g + 0.2 * z[:, 8], 0.0, 1.0),
            "wall_awareness": np.clip(0.7 + 0.15 * g + 0.2 * z[:, 9], 0.0, 1.0),
            "anticipation": np.clip(
                rng.normal(-0.033, 0.010, n), -0.07, 0.0
            ),  # s, mean lead of the cut (− = early): real 21–41 ms
            "fatigue_rate": 0.08 * u[:, 2] * np.exp(-0.3 * g),
            "sway_amp": 0.01 + 0.03 * u[:, 3],  # m
            "sway_freq": 0.15 + 0.35 * u[:, 4],  # Hz
            "posture_y": rng.normal(0.0, 0.02, n),  # m, hands held higher/lower
            "lean_x": rng.normal(0.0, 0.04, n),  # m, stands off-centre
        }
    )
    # one scalar skill for choosing maps: what a player's results look like on average
    df.insert(2, "skill", 0.5 * speed + 0.5 * precision + 0.25 * reaction - 1.2 * df["weakness"].to_numpy() + 0.3)
    return df


def player_arrays(df: pd.DataFrame, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Trait columns as float64 arrays (C,) for the motion model."""
    sub = df if rows is None else df.iloc[rows]
    return {k: sub[k].to_numpy(dtype=np.float64) for k in TRAITS}
