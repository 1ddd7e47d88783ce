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


# The general skill (sd units) above which ``skill_tail`` stretches g: the top 2.3 % of a population (normal
# quantile), many more than a leaderboard's top 10 among its thousands of players, so the strongest band grows
# out of a graded upper stratum rather than a jump.
TAIL_START = 2.0
# The skill_tail that brings the strongest 5 of 4 000 players (the tiny world's population) to real leaderboards'
# top on real ranked maps: the real top 10 of 40 ranked BeatLeader leaderboards (measured outside this repository)
# average 0.96 on ExpertPlus and 0.97 on Expert, and the one real BeatLeader replay of king-for-a-day ExpertPlus
# scores 0.984. Calibrated on all six real maps with both difficulties in the shared real data (bang,
# i-bet-youll-forget, journey, king-for-a-day, naughty-little-demon, werewolf-howls; benchmarks/leaderboard.py
# --ceiling --ceiling-tail): mean of the six 0.839 / 0.920 (ExpertPlus / Expert) at 0, 0.907 / 0.948 at 1,
# 0.965 / 0.979 at 2, 0.978 / 0.985 at 3.
ELITE_SKILL_TAIL = 2.0


def stretch_tail(g: np.ndarray, skill_tail: float) -> np.ndarray:
    """General skill with its upper tail stretched: g above TAIL_START moves out by ``skill_tail`` × its excess.

    Why: a normal g with the trait maps below gives a population whose strongest scores fall short of real
    leaderboards' top; a heavier upper tail reaches them and leaves every player at or below
    TAIL_START exactly as drawn. ``skill_tail`` 0 returns ``g`` itself (today's draws, bit for bit)."""
    if not skill_tail:
        return g
    return np.where(g > TAIL_START, g + skill_tail * (g - TAIL_START), g)


# Swing amplitudes (deg) the tail's players move toward: economical ones, near the game's full-credit swing (pre-swing
# 100°, post-swing 60°; TorchSaber measures a backswing ≈ 40° short, see backswing below). Several cases: on bang
# Expert at skill_tail 4 the strongest drawn players with such amplitudes (145°/115°, 140°/124°) cut with pre and post
# ≈ 0.99, two with wide ones (175°/166°, 217°/147°) run out of time on dense patterns and score 0.82 and 0.72, and
# 0.98 and 0.99 with 145°/115° swapped in; over the six real maps skill_tail 2 without this reaches 0.925 / 0.925
# (ExpertPlus / Expert), with it 0.965 / 0.979.
ELITE_BACKSWING = 145.0
ELITE_FOLLOWTHROUGH = 120.0


def economise_swings(df: pd.DataFrame, excess: np.ndarray) -> None:
    """Move the swing amplitudes of players whose general skill the tail raised (``excess`` > 0) toward the economical
    ELITE_* amplitudes, by 1 − exp(−excess); in place. Why: the amplitudes are drawn apart from skill, and a raised g
    alone leaves a strong player with a wide swing that dense maps punish; real top players swing just enough.
    Players with ``excess`` 0 keep theirs exactly."""
    w = -np.expm1(-excess)
    for col, target in (("backswing", ELITE_BACKSWING), ("followthrough", ELITE_FOLLOWTHROUGH)):
        v = df[col].to_numpy(float)
        df[col] = np.where(excess > 0, v + w * (target - v), v)


def sample_players(n: int, rng: np.random.Generator, skill_tail: float = 0.0) -> pd.DataFrame:
    """``n`` players with ids p00000…; columns TRAITS. Deterministic for the generator state.

    ``skill_tail`` > 0 stretches the upper tail of the general skill (:func:`stretch_tail`); it draws nothing, so
    the generator's stream and every trait of the players below the tail stay as with 0."""
    g0 = rng.standard_normal(n)
    g = stretch_tail(g0, skill_tail)  # general skill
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
    if skill_tail:
        economise_swings(df, g - g0)
    # one scalar skill for choosing maps: what a player's results look like on average
    df.insert(2, "skill", 0.5 * speed + 0.5 * precision + 0.25 * reaction - 1.2 * df["weakness"].to_numpy() + 0.3)
    return df


def player_arrays(df: pd.DataFrame, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Trait columns as float64 arrays (C,) for the motion model."""
    sub = df if rows is None else df.iloc[rows]
    return {k: sub[k].to_numpy(dtype=np.float64) for k in TRAITS}
