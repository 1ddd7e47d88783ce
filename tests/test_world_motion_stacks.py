"""The motion model cuts a hand's notes that come together (a stack, a slider) in one swing.

A precise player (the strongest of a drawn population with its noise cut and its capacities raised) plays a
small map whose right hand has a stack (two down arrows at one time, one above the other) and a slider (an arrow
and a dot 20 ms apart): one sweep must cut both notes of each, good cuts. Notes farther apart than GROUP_GAP are
each their own swing, so a map without such notes moves exactly as with no grouping at all (GROUP_GAP = 0: the
old one-swing-per-note rule); the world-file check (benchmarks/world_build.py) holds the same for every world map.
"""

from __future__ import annotations

import numpy as np
import pytest

from generator.beatmap.types import Beatmap
from generator.torchsaber import OUTCOME_GOOD, simulate_batch
from generator.world import motion
from generator.world.players import player_arrays, sample_players
from generator.world.store import play_motion, sample_draws
from tests.test_torchsaber_core import make_map as torchsaber_map

# (time s, lane, layer, colour, direction): the right hand alternates down (1) and up (0) every 0.5 s, the left
# hand plays a few notes of its own
FLOW = [(1.0 + 0.5 * i, 2 + i % 2, 1, 1, 1 - i % 2) for i in range(4)] + [
    (1.25 + 0.5 * i, 1, 1, 0, i % 2) for i in range(8)
]
STACK = [(3.0, 3, 2, 1, 1), (3.0, 3, 1, 1, 1)]  # two down arrows at one time (after an up swing)
SLIDER = [(3.5, 2, 0, 1, 0), (3.52, 2, 1, 1, 8)]  # an up arrow and a dot above it 20 ms later
TAIL = [(4.0, 2, 1, 1, 1), (4.5, 3, 1, 1, 0)]


def make_map(notes) -> Beatmap:
    """A beatmap of colour notes ``(time, lane, layer, colour, direction)``, no bombs or walls, at NJS 16 (a jump
    of 1 s): the TorchSaber tests' builder, notes put in time order."""
    return torchsaber_map(sorted(notes), njs=16.0, jd=16.0)


def precise_players(c: int) -> dict:
    """``c`` copies of the strongest of 400 drawn players with the ideal set's changes (noise × 0.2, capacities ×3)."""
    players = sample_players(400, np.random.default_rng(0))
    best = players.iloc[[int(np.argmax(players["skill"].to_numpy(float)))] * c].copy()
    for key in ("timing_sd", "spatial_sd", "dir_sd"):
        best[key] *= 0.2
    for key in ("stream_cap", "tech_cap", "hand_speed"):
        best[key] *= 3.0
    best["weakness"], best["fatigue_rate"], best["reaction_need"] = 0.0, 0.0, 0.3
    return player_arrays(best)


def plays(bm: Beatmap, c: int = 3):
    """Poses, times and traits of ``c`` plays (fresh draws each) of the precise player on ``bm``."""
    traits = precise_players(c)
    draws = [sample_draws(0, 7, p, len(bm.notes), len(bm.walls), stream=99) for p in range(c)]
    poses, times, _ = play_motion(motion.map_geometry(bm), traits, *(np.stack([d[i] for d in draws]) for i in range(3)))
    return poses, times, traits


def test_stack_and_slider_are_one_swing_each():
    geom = motion.map_geometry(make_map(FLOW + STACK + SLIDER + TAIL))
    right = geom.hands[1]
    assert len(right.time) == 4 + 2 + 2  # 8 right-hand notes, the stack and the slider one swing each
    stack = int(np.flatnonzero(right.time == 3.0)[0])
    np.testing.assert_allclose(right.cut[stack], (0.0, -1.0), atol=1e-12)  # the stack sweeps straight down
    assert right.y0[stack] == pytest.approx((motion.LAYER_Y[1] + motion.LAYER_Y[2]) / 2)  # aimed at its centre
    slider = int(np.flatnonzero(np.isclose(right.time, 3.51))[0])  # the arrow's direction: up, along the pair
    np.testing.assert_allclose(right.cut[slider], (0.0, 1.0), atol=1e-12)


def outcomes(bm: Beatmap) -> np.ndarray:
    """TorchSaber's verdicts (plays, notes) of the precise player's plays of ``bm``."""
    poses, times, traits = plays(bm)
    return np.stack(
        [simulate_batch(bm, poses[c : c + 1], times, float(traits["height"][c]))[0].outcome for c in range(len(poses))]
    )


def test_precise_player_cuts_stack_and_slider_good(monkeypatch):
    bm = make_map(FLOW + STACK + SLIDER + TAIL)
    grouped = np.isin(bm.notes.time, (3.0, 3.5, 3.52))
    one_swing = outcomes(bm)
    assert (one_swing[:, grouped] == OUTCOME_GOOD).all(), one_swing
    assert (one_swing == OUTCOME_GOOD).mean() >= 0.9
    monkeypatch.setattr(motion, "GROUP_GAP", 0.0)  # a swing per note: the later note of each pair gets a back-swing
    assert (outcomes(bm)[:, grouped] != OUTCOME_GOOD).any(1).all()  # that cannot happen in time: no play cuts all


def test_no_close_notes_moves_as_one_swing_per_note(monkeypatch):
    bm = make_map(FLOW + TAIL)
    grouped, _, _ = plays(bm)
    monkeypatch.setattr(motion, "GROUP_GAP", 0.0)  # every note its own swing: the rule before groups
    alone, _, _ = plays(bm)
    assert np.array_equal(grouped, alone, equal_nan=True)
