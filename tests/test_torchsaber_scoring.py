"""Note points, the combo multiplier and the full game score, against hand counts and real replays."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from generator.beatmap.types import KIND_ARC_HEAD, KIND_CHAIN_HEAD, KIND_CHAIN_LINK, KIND_NORMAL
from generator.torchsaber.scoring import (
    accuracy_points,
    combo_multipliers,
    game_score,
    max_game_score,
    max_note_points,
    note_points,
)
from generator.torchsaber.types import OUTCOME_BAD, OUTCOME_GOOD, OUTCOME_MISS


def test_accuracy_points():
    d = torch.tensor([0.0, 0.02, 0.1, 0.2, 0.28, 0.3, 0.5])
    # 15·(1 − d/0.3): 15, 14, 10, 5, 1, 0 (at 0.3 m), 0 (clamped beyond)
    assert accuracy_points(d).tolist() == [15, 14, 10, 5, 1, 0, 0]


def test_note_points_by_kind():
    kinds = torch.tensor([KIND_NORMAL, KIND_ARC_HEAD, KIND_CHAIN_HEAD, KIND_CHAIN_LINK, KIND_NORMAL])
    pre = torch.tensor([1.0, 0.5, 0.5, 0.0, 1.7])  # > 1 is clamped as the game does
    post = torch.tensor([1.0, 0.0, 1.0, 0.0, 0.51])
    dist = torch.tensor([0.0, 0.1, 0.1, 0.3, 0.3])
    # normal: 70+30+15; arc head: 35 + 30 granted + 10; chain head: 35 + no post + 10; link: 20; 70+15+0
    assert note_points(pre, post, dist, kinds).tolist() == [115, 75, 45, 20, 85]
    assert max_note_points(kinds).tolist() == [115, 115, 85, 20, 115]
    with pytest.raises(ValueError):
        note_points(pre, post, dist, torch.tensor([7, 0, 0, 0, 0]))
    with pytest.raises(ValueError):
        note_points(torch.tensor([float("nan")]), torch.tensor([1.0]), torch.tensor([0.0]), KIND_NORMAL)


def test_combo_multiplier_hand_made_sequence():
    g, b = True, False
    # 14 good cuts: 1 ×1, 4 ×2, 8 ×4, then ×8
    assert combo_multipliers([g] * 15).tolist() == [1, 2, 2, 2, 2] + [4] * 8 + [8, 8]
    # a failure at ×8 drops to ×4 with progress reset: the next 8 cuts at ×4, then ×8 again
    seq = [g] * 14 + [b] + [g] * 9
    assert combo_multipliers(seq).tolist() == [1, 2, 2, 2, 2] + [4] * 8 + [8] + [4] + [4] * 7 + [8, 8]
    # failures never go below ×1; progress restarts after each
    assert combo_multipliers([g, b, b, g, g, g]).tolist() == [1, 1, 1, 1, 2, 2]
    # a failure at ×2 with partial progress: drop to ×1, then 2 cuts to get back to ×2
    assert combo_multipliers([g, g, g, b, g, g, g]).tolist() == [1, 2, 2, 1, 1, 2, 2]


def test_combo_matches_a_reference_state_machine():
    rng = np.random.default_rng(3)
    seq = rng.random(500) > 0.08

    def reference(seq):
        m, prog, out = 1, 0, []
        for ok in seq:
            if ok:
                if m < 8:
                    prog += 1
                    if prog >= 2 * m:
                        m, prog = 2 * m, 0
            else:
                m, prog = max(1, m // 2), 0
            out.append(m)
        return out

    assert combo_multipliers(seq).tolist() == reference(seq)


def test_game_score_small_play():
    # 3 notes: good 115 (×1), miss, good 100 at ×1 (dropped from ×1 stays ×1, progress 1)
    outcome = [OUTCOME_GOOD, OUTCOME_MISS, OUTCOME_GOOD]
    pre, post, dist = [1.0, np.nan, 1.0], [1.0, np.nan, 0.5], [0.0, np.nan, 0.0]
    assert game_score(outcome, pre, post, dist, [0, 0, 0], [1.0, 2.0, 3.0]) == 115 + 100
    # a bomb between two cuts drops the ×2 the second note would have had
    o2 = [OUTCOME_GOOD, OUTCOME_GOOD]
    assert game_score(o2, [1, 1], [1, 1], [0, 0], [0, 0], [1.0, 3.0]) == 115 + 2 * 115
    assert game_score(o2, [1, 1], [1, 1], [0, 0], [0, 0], [1.0, 3.0], bomb_hit_time=[2.0]) == 115 + 115
    # a bad cut scores nothing, like a miss
    assert game_score([OUTCOME_BAD, OUTCOME_GOOD], [1, 1], [1, 1], [0, 0], [0, 0], [1.0, 2.0]) == 115
    # events are ordered by time, not by array position
    assert game_score([OUTCOME_GOOD, OUTCOME_MISS], [1, 1], [1, 1], [0, 0], [0, 0], [2.0, 1.0]) == 115
    with pytest.raises(ValueError):
        game_score([0, 0], [1], [1, 1], [0, 0], [0, 0], [1, 2])
    with pytest.raises(ValueError):
        game_score([5], [1], [1], [0], [0], [1])


def test_max_game_score():
    for n in (14, 20, 1330):
        assert max_game_score(n) == 115 * (1 + 2 * 4 + 4 * 8 + 8 * (n - 13))
    assert max_game_score(0) == 0 and max_game_score(1) == 115 and max_game_score(2) == 115 + 230
    assert max_game_score([KIND_NORMAL, KIND_CHAIN_LINK, KIND_CHAIN_HEAD]) == 115 + 2 * 20 + 2 * 85
    # a perfect play reaches it
    n = 40
    assert game_score([OUTCOME_GOOD] * n, [1] * n, [1] * n, [0] * n, [0] * n, np.arange(n)) == max_game_score(n)


REPLAYS = [
    "as-it-was-normal",
    "bang-normal",
    "naughty-little-demon-easy",
    "king-for-a-day-expertplus",
    "jungle-fury-expertplus",
]
SCORING_KIND = {3: KIND_NORMAL, 4: KIND_ARC_HEAD, 6: KIND_CHAIN_HEAD, 7: KIND_CHAIN_LINK}


@pytest.mark.parametrize("name", REPLAYS)
def test_game_score_with_recorded_inputs_equals_recorded_score(real_data, name):
    """The recorded outcomes, ratings and cut distances through our combo rules give the exact score."""
    from generator.replay import read_bsor

    path = real_data / "replays" / f"{name}.bsor"
    if not path.exists():
        pytest.skip(f"{name} absent")
    rec = read_bsor(path)
    ev = rec.events
    note = ev.event_type != 3
    kinds = np.array([SCORING_KIND[int(s)] for s in ev.extra["scoring_type"][note]])
    score = game_score(
        ev.event_type[note],
        ev.pre[note],
        ev.post[note],
        ev.cut_distance[note],
        kinds,
        ev.event_time[note],
        bomb_hit_time=ev.event_time[~note],
        wall_hit_time=rec.metadata["walls"]["time"],
    )
    assert score == rec.recorded_score
    if (ev.event_type != 0).any():  # the failures matter: ignoring them must change the score
        good = ev.event_type[note] == 0
        assert (
            game_score(
                np.zeros(good.sum(), int),
                ev.pre[note][good],
                ev.post[note][good],
                ev.cut_distance[note][good],
                kinds[good],
                ev.event_time[note][good],
            )
            != score
        )
