"""Baselines: Mean of R, ALS biases against a direct least-squares solve, Player Sim lookups."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from generator.errors import TableError
from psp.baselines import BiasesBaseline, MapFeaturesBaseline, MeanBaseline, PlayerBiasBaseline, PlayerSim


def rows():
    return pd.DataFrame(
        {
            "player_id": ["a", "a", "b", "b", "c", "a"],
            "map_id": ["x", "y", "x", "z", "y", "z"],
            "score": [0.9, 0.7, 0.6, 0.3, 0.5, 0.1],
            "source": ["human"] * 5 + ["K"],
        }
    )


def test_mean_uses_human_rows_only():
    assert MeanBaseline().fit(rows()).mean_ == pytest.approx(np.mean([0.9, 0.7, 0.6, 0.3, 0.5]))


def test_biases_match_ridge_least_squares():
    X = rows()[:5]
    reg = 0.5
    est = BiasesBaseline(reg=reg, n_iter=500).fit(X)
    # independent reference: ridge on one-hot player/map columns around the mean
    pl, mp = sorted(X.player_id.unique()), sorted(X.map_id.unique())
    A = np.zeros((5, len(pl) + len(mp)))
    for i, (p, m) in enumerate(zip(X.player_id, X.map_id)):
        A[i, pl.index(p)] = A[i, len(pl) + mp.index(m)] = 1
    y = X.score.to_numpy() - X.score.mean()
    b = np.linalg.solve(A.T @ A + reg * np.eye(A.shape[1]), A.T @ y)
    np.testing.assert_allclose(np.r_[est.player_bias_, est.map_bias_], b, atol=1e-6)


def test_biases_unknown_ids():
    est = BiasesBaseline(unknown="ignore").fit(rows())
    X = pd.DataFrame({"player_id": ["a", "new"], "map_id": ["new", "new"]})
    y = est.predict(X)
    assert y[0] == pytest.approx(est.mean_ + est.player_bias_[0]) and y[1] == pytest.approx(est.mean_)
    assert np.isnan(BiasesBaseline().fit(rows()).predict(X)).all()


def test_player_sim_looks_up_same_pair():
    est = PlayerSim("K").fit(rows())
    y = est.predict(pd.DataFrame({"player_id": ["a", "a"], "map_id": ["z", "x"]}))
    assert y[0] == 0.1 and np.isnan(y[1])


def test_no_human_rows_is_an_error():
    with pytest.raises(TableError, match="no human rows"):
        MeanBaseline().fit(rows()[5:])


# ---------------------------------------------------------------- leaderboard baselines (issue 24)


def board():
    """A balanced board: a scores 0.9 on x and 0.7 on y, b 0.5 and 0.3 (mean 0.6, players ±0.2, maps ±0.1)."""
    return pd.DataFrame(
        {
            "player_id": ["a", "a", "b", "b"],
            "map_id": ["x", "y", "x", "y"],
            "score": [0.9, 0.7, 0.5, 0.3],
            "source": "human",
        }
    )


def test_player_bias_by_hand():
    """Balanced, so the map biases sum to zero and ridge with reg 2 gives b_a = (0.3 + 0.1) / (2 + 2) = 0.1,
    b_b = −0.1 (the maps' ±0.05 never enter a prediction)."""
    est = PlayerBiasBaseline(reg=2.0).fit(board())
    np.testing.assert_allclose(est.player_bias_, [0.1, -0.1], atol=1e-12)
    np.testing.assert_allclose(est.map_bias_, [0.05, -0.05], atol=1e-12)
    new = pd.DataFrame({"player_id": ["a", "b", "nobody"], "map_id": ["new", "x", "new"]})
    # a new map has no bias; b on x leaves x's bias out too; an unknown player is the mean
    np.testing.assert_allclose(est.predict(new), [0.7, 0.5, 0.6], atol=1e-12)
    assert np.isnan(PlayerBiasBaseline(unknown="nan").fit(board()).predict(new)[2])


def test_map_features_baseline_by_hand():
    """Player biases ±0.1 as above; map targets (mean residuals): x (0.2 + 0.0) / 2 = 0.1, y −0.1, two plays
    each. nps x 2, y 4 standardise to −1, +1; a weighted ridge (alpha 1) gives slope (2·−1·0.1 + 2·1·−0.1) /
    (2 + 2 + 1) = −0.08 per sd and intercept 0, so g(nps) = −0.08 · (nps − 3)."""
    feats = pd.DataFrame({"nps": [2.0, 4.0, 3.0, 6.0]}, index=pd.Index(["x", "y", "new", "hard"], name="map_id"))
    est = MapFeaturesBaseline(features=feats, regressor="ridge", reg=2.0).fit(board())
    np.testing.assert_allclose(est.map_effect(["x", "y", "new", "hard"]), [0.08, -0.08, 0.0, -0.24], atol=1e-12)
    got = est.predict(pd.DataFrame({"player_id": ["a", "b", "nobody"], "map_id": ["new", "hard", "x"]}))
    np.testing.assert_allclose(got, [0.7, 0.6 - 0.1 - 0.24, 0.6 + 0.08], atol=1e-12)


def test_map_features_baseline_errors_and_seed():
    X = board()
    feats = pd.DataFrame({"nps": [2.0, 4.0, 6.0]}, index=["x", "y", "z"])
    with pytest.raises(TableError, match="no map features for map 'w'"):
        MapFeaturesBaseline(features=feats).fit(X).predict(pd.DataFrame({"player_id": ["a"], "map_id": ["w"]}))
    with pytest.raises(TableError, match="needs map features"):
        MapFeaturesBaseline().fit(X)
    with pytest.raises(TableError, match="unknown regressor"):
        MapFeaturesBaseline(features=feats, regressor="svm").fit(X)
    a = MapFeaturesBaseline(features=feats, regressor="hgb", seed=1).fit(X).predict(X)
    b = MapFeaturesBaseline(features=feats, regressor="hgb", seed=1).fit(X).predict(X)
    np.testing.assert_array_equal(a, b)
