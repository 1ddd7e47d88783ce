"""The oracle player classifier (generator.model.classifier): it learns separable players, is seeded, and its
top-k accuracy, trajectory vote and chance level are what they say."""

from __future__ import annotations

import numpy as np
import pytest

from generator.model.classifier import (
    ClassifierConfig,
    chance,
    group_logits,
    play_segments,
    predict_logits,
    segments,
    topk_accuracy,
    train_classifier,
)

CFG = ClassifierConfig(length=8, d_model=32, layers=1, heads=2, ff=64, hidden=32, steps=100, batch=32, lr=3e-3, seed=3)


def _plays(n_players: int, plays_each: int, frames: int, seed: int, signal: float = 1.0):
    """Each player's keyframes: a swing of the player's own frequency and phase in the hand features, plus noise;
    ``signal`` 0 makes every player the same."""
    rng = np.random.default_rng(seed)
    freq = np.linspace(0.3, 1.2, n_players)
    offset = rng.normal(0, 1, (n_players, 27))
    plays, who = [], []
    for p in range(n_players):
        for _ in range(plays_each):
            t = np.arange(frames)[:, None] + rng.uniform(0, 20)
            kf = rng.normal(0, 0.3, (frames, 27)) + signal * (np.sin(freq[p] * t) + 0.5 * offset[p])
            plays.append(kf.astype(np.float32))
            who.append(p)
    return plays, np.array(who)


def test_segments_and_play_segments():
    kf = np.arange(40 * 27, dtype=np.float32).reshape(40, 27)
    s = segments(kf, 16)
    assert s.shape == (2, 16, 27) and (s[1, 0] == kf[16]).all()
    assert segments(kf, 16, stride=8).shape == (4, 16, 27)
    assert segments(kf[:5], 16).shape == (0, 16, 27)
    segs, owner = play_segments([kf, kf[:20], kf[:3]], 8, cap=2, seed=0)
    assert segs.shape == (4, 8, 27) and owner.tolist() == [0, 0, 1, 1]


def test_topk_accuracy_and_chance_by_hand():
    logits = np.array([[3.0, 2.0, 1.0], [1.0, 2.0, 3.0], [0.0, 5.0, 1.0]])
    labels = np.array([0, 0, 2])
    acc = topk_accuracy(logits, labels, ks=(1, 2, 3))
    assert acc == {1: pytest.approx(1 / 3), 2: pytest.approx(2 / 3), 3: 1.0}
    tie = topk_accuracy(np.zeros((1, 3)), np.array([1]), ks=(1, 3))
    assert tie == {1: 0.0, 3: 1.0}  # a tie counts against the true class
    assert chance(4, ks=(1, 2, 8)) == {1: 0.25, 2: 0.5, 8: 1.0}
    keys, votes = group_logits(np.log(np.array([[0.9, 0.1], [0.2, 0.8], [0.6, 0.4]])), np.array([7, 7, 9]))
    assert keys.tolist() == [7, 9] and votes.shape == (2, 2)
    assert votes[0, 0] == pytest.approx((np.log(0.9) + np.log(0.2)) / 2, abs=1e-6)


def test_classifier_learns_separable_players():
    plays, who = _plays(6, 4, 48, seed=0)
    train = [i for i in range(len(plays)) if i % 4 != 3]
    test = [i for i in range(len(plays)) if i % 4 == 3]  # other plays of the same players
    xs, own = play_segments([plays[i] for i in train], CFG.length)
    model = train_classifier(xs, who[train][own], CFG, n_classes=6)
    xt, own_t = play_segments([plays[i] for i in test], CFG.length)
    acc = topk_accuracy(predict_logits(model, xt), who[test][own_t], ks=(1, 3))
    assert acc[1] > 0.8 and acc[3] > 0.95


@pytest.mark.slow
def test_classifier_does_not_find_players_in_noise():
    # the same players without a signature: the classifier cannot beat chance (1/6) by much
    train = [i for i in range(24) if i % 4 != 3]
    test = [i for i in range(24) if i % 4 == 3]
    flat, who_f = _plays(6, 4, 48, seed=1, signal=0.0)
    xf, own_f = play_segments([flat[i] for i in train], CFG.length)
    model_f = train_classifier(xf, who_f[train][own_f], CFG, n_classes=6)
    xft, own_ft = play_segments([flat[i] for i in test], CFG.length)
    assert topk_accuracy(predict_logits(model_f, xft), who_f[test][own_ft], ks=(1,))[1] < 0.45


def test_classifier_is_seeded():
    plays, who = _plays(3, 2, 32, seed=2)
    xs, own = play_segments(plays, CFG.length)
    cfg = ClassifierConfig(**{**CFG.__dict__, "steps": 8})
    a = predict_logits(train_classifier(xs, who[own], cfg), xs)
    b = predict_logits(train_classifier(xs, who[own], cfg), xs)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError):
        train_classifier(xs[:, :4], who[own], cfg)
