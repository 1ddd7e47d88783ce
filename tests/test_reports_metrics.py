"""reports.metrics against independent computations (numpy, scipy, sklearn) on fixed data."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from reports import metrics as M


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(7)
    t = rng.uniform(0.2, 1.0, 300)
    p = t + rng.normal(0, 0.08, t.size)
    maps = rng.integers(0, 25, t.size)
    return t, p, maps


def test_mse_and_se_match_numpy(data):
    t, p, _ = data
    est = M.mse_se(t, p)
    sq = (p - t) ** 2
    assert est.value == pytest.approx(sq.mean(), rel=1e-12)
    assert est.se == pytest.approx(sq.std(ddof=1) / math.sqrt(sq.size), rel=1e-12)
    assert est.n == t.size


def test_pearson_and_spearman_match_scipy(data):
    t, p, _ = data
    assert M.pearson_r(t, p) == pytest.approx(stats.pearsonr(t, p).statistic, abs=1e-12)
    tied = np.round(t, 1)  # many ties: average ranks must be used
    assert M.spearman_rho(tied, p) == pytest.approx(stats.spearmanr(tied, p).statistic, abs=1e-12)


def test_fisher_ci_matches_scipy_and_hand_formula(data):
    t, p, _ = data
    est = M.pearson_fisher_ci(t, p, level=0.95)
    ci = stats.pearsonr(t, p).confidence_interval(0.95)  # scipy uses the Fisher transform too
    assert (est.lo, est.hi) == pytest.approx((ci.low, ci.high), abs=1e-10)
    z = math.atanh(est.value)
    half = 1.959963984540054 / math.sqrt(t.size - 3)
    assert est.lo == pytest.approx(math.tanh(z - half), abs=1e-12)


def test_cluster_bootstrap_is_seeded_and_brackets_point(data):
    t, p, maps = data
    a = M.mse_cluster_ci(t, p, maps, n_boot=300, seed=1)
    b = M.mse_cluster_ci(t, p, maps, n_boot=300, seed=1)
    c = M.mse_cluster_ci(t, p, maps, n_boot=300, seed=2)
    assert a == b and a != c
    assert a.lo < a.value < a.hi
    r = M.pearson_bootstrap_ci(t, p, maps, n_boot=300, seed=1)
    assert r.lo < r.value < r.hi <= 1


def test_vectorised_bootstraps_equal_the_generic_loop(data):
    # same seed → same map draws: the sufficient-statistics shortcut must give the loop's replicates
    t, p, maps = data
    for fast, stat in ((M.mse_cluster_ci, M._mse), (M.pearson_bootstrap_ci, M.pearson_r)):
        a = fast(t, p, maps, n_boot=200, seed=5)
        b = M.cluster_bootstrap(stat, maps, t, p, n_boot=200, seed=5)
        assert (a.value, a.lo, a.hi, a.se) == pytest.approx((b.value, b.lo, b.hi, b.se), rel=1e-9)


def _coverage(n_maps, reps, n_boot, cluster=True, level=0.9, seed=123):
    """Share of CIs covering the true population MSE when errors share a per-map effect."""
    rng = np.random.default_rng(seed)
    per, sa, se = 6, 0.06, 0.05
    truth = sa**2 + se**2
    maps = np.repeat(np.arange(n_maps), per)
    hits = 0
    for rep in range(reps):
        err = rng.normal(0, sa, n_maps)[maps] + rng.normal(0, se, maps.size)
        groups = maps if cluster else np.arange(maps.size)
        ci = M.mse_cluster_ci(np.zeros(maps.size), err, groups, n_boot=n_boot, level=level, seed=rep)
        hits += ci.lo <= truth <= ci.hi
    return hits / reps


def test_cluster_bootstrap_covers_at_nominal_rate():
    # Nominal 90 %. With 50 maps a percentile bootstrap of a skewed statistic (a mean of squared errors,
    # dominated by squared map effects) is known to run a little low: ~0.86-0.89 expected (bootstrap
    # variance uses 1/n, z instead of t quantiles, skew). 200 replications give a Monte-Carlo SE of
    # ~0.024, so [0.80, 0.96] is the expectation ± ~3 SE. Ignoring the clusters (resampling pairs) must
    # undercover badly: pairs on one map share its effect, so the naive CI is far too narrow.
    cov = _coverage(n_maps=50, reps=200, n_boot=200)
    assert 0.80 <= cov <= 0.96, cov
    naive = _coverage(n_maps=50, reps=100, n_boot=100, cluster=False)
    assert naive < 0.75, naive


@pytest.mark.slow
def test_cluster_bootstrap_coverage_tight():
    # 150 maps, 800 replications: MC SE ~0.011; expected ~0.89 → accept [0.86, 0.93].
    cov = _coverage(n_maps=150, reps=800, n_boot=400)
    assert 0.86 <= cov <= 0.93, cov


def test_degenerate_input_gives_nan_and_warning():
    with pytest.warns(M.DegenerateWarning):
        assert math.isnan(M.pearson_r([1, 2], [1, 2]))
    with pytest.warns(M.DegenerateWarning):
        assert math.isnan(M.pearson_r([1, 1, 1, 1], [1, 2, 3, 4]))
    with pytest.warns(M.DegenerateWarning):
        assert math.isnan(M.mse_se([], []).value)
    with pytest.warns(M.DegenerateWarning):
        assert math.isnan(M.ndcg_at_k([0, 0, 0], [1, 2, 3]))
    with pytest.warns(M.DegenerateWarning):
        assert math.isnan(M.hit_rate_in_band([0.5], [0.1], (0.6, 0.8)))
    with pytest.warns(M.DegenerateWarning):
        est = M.mse_cluster_ci([1, 2, 3], [1, 2, 4], ["m", "m", "m"], n_boot=20)
    assert math.isnan(est.lo) and est.value == pytest.approx(1 / 3)


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="equal length"):
        M.mse_se([1, 2, 3], [1, 2])
    with pytest.raises(ValueError, match="k >= 1"):
        M.ndcg_at_k([1, 2], [1, 2], k=0)
    with pytest.raises(ValueError, match="lo <= hi"):
        M.hit_rate_in_band([1], [1], (0.9, 0.1))


def test_ndcg_matches_sklearn():
    from sklearn.metrics import ndcg_score

    rng = np.random.default_rng(3)
    for k in (1, 3, 10):
        rel = rng.uniform(0, 1, 15)
        pred = rel + rng.normal(0, 0.3, 15)
        assert M.ndcg_at_k(rel, pred, k) == pytest.approx(ndcg_score([rel], [pred], k=k), abs=1e-12)
    assert M.ndcg_at_k([3, 2, 1], [30, 20, 10]) == pytest.approx(1.0)


def test_hit_rate_in_band_by_hand():
    t = np.array([0.65, 0.9, 0.7, 0.2, 0.75])
    p = np.array([0.79, 0.78, 0.61, 0.7, 0.95])  # inside [0.6, 0.8]: items 0, 1, 2, 3
    # top-2 by prediction inside the band: items 0 (true 0.65 in band) and 1 (true 0.9 out): 1/2
    assert M.hit_rate_in_band(t, p, (0.6, 0.8), k=2) == pytest.approx(0.5)
    # all four inside: 0 and 2 hit, 1 and 3 miss
    assert M.hit_rate_in_band(t, p, (0.6, 0.8), k=10) == pytest.approx(0.5)


def test_ranking_and_group_breakdowns():
    frame = pd.DataFrame(
        {
            "player_id": ["a"] * 4 + ["b"] * 4,
            "y_true": [0.1, 0.2, 0.3, 0.4] * 2,
            "y_pred": [0.1, 0.2, 0.3, 0.4, 0.4, 0.3, 0.2, 0.1],
            "difficulty": ["E", "H"] * 4,
        }
    )
    rk = M.ranking_metrics(frame, k=4).set_index("player_id")
    assert rk.loc["a", "spearman"] == pytest.approx(1.0) and rk.loc["b", "spearman"] == pytest.approx(-1.0)
    assert rk.loc["a", "ndcg@4"] == pytest.approx(1.0) and rk.loc["b", "ndcg@4"] < 1.0
    g = M.per_group(frame, "difficulty").set_index("difficulty")
    e = frame[frame["difficulty"] == "E"]
    assert g.loc["E", "mse"] == pytest.approx(((e["y_pred"] - e["y_true"]) ** 2).mean())
    assert g.loc["E", "n"] == 4


def test_percentile_matches_scipy():
    human = pd.DataFrame({"map_id": ["x"] * 5 + ["y"] * 3, "score": [0.1, 0.2, 0.2, 0.5, 0.9, 0.3, 0.4, 0.5]})
    syn = pd.DataFrame({"map_id": ["x", "x", "y", "z"], "score": [0.2, 0.95, 0.35, 0.5]})
    got = M.percentile_vs_humans(syn, human).to_numpy()
    want = [
        stats.percentileofscore([0.1, 0.2, 0.2, 0.5, 0.9], 0.2, kind="mean"),
        stats.percentileofscore([0.1, 0.2, 0.2, 0.5, 0.9], 0.95, kind="mean"),
        stats.percentileofscore([0.3, 0.4, 0.5], 0.35, kind="mean"),
    ]
    np.testing.assert_allclose(got[:3], want)
    assert math.isnan(got[3])  # map z has no human scores


def test_player_calibration_means():
    human = pd.DataFrame({"player_id": ["a", "a", "b"], "map_id": ["x", "y", "x"], "score": [0.5, 0.7, 0.2]})
    syn = pd.DataFrame(
        {"player_id": ["a", "a", "b", "b"], "map_id": ["x", "y", "x", "q"], "score": [0.6, 0.8, 0.3, 0.9]}
    )
    cal = M.player_calibration(syn, human).set_index("player_id")
    assert cal.loc["a", "synthetic"] == pytest.approx(0.7) and cal.loc["a", "human"] == pytest.approx(0.6)
    assert cal.loc["b", "n_maps"] == 1  # map q has no human score for b


def test_percentile_random_against_scipy():
    rng = np.random.default_rng(4)
    human = pd.DataFrame(
        {"map_id": rng.integers(0, 20, 600).astype(str), "score": np.round(rng.uniform(0, 1, 600), 2)}
    )  # ties
    syn = pd.DataFrame({"map_id": rng.integers(0, 24, 200).astype(str), "score": np.round(rng.uniform(0, 1, 200), 2)})
    got = M.percentile_vs_humans(syn, human).to_numpy()
    for m, v, g in zip(syn["map_id"], syn["score"], got):
        ref = human.loc[human["map_id"] == m, "score"]
        if len(ref):
            assert g == pytest.approx(stats.percentileofscore(ref, v, kind="mean"), abs=1e-9)
        else:
            assert math.isnan(g)
