"""reports.stats against scipy.stats.wilcoxon, statsmodels' multipletests and hand computations."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from statsmodels.stats.multitest import multipletests

from reports import stats as S
from reports.metrics import DegenerateWarning


@pytest.mark.parametrize("n", [6, 15, 25])
def test_exact_wilcoxon_matches_scipy(n):
    d = np.random.default_rng(n).normal(0.3, 1, n)
    got = S.wilcoxon_signed_rank(d)
    ref = stats.wilcoxon(d, method="exact")
    assert got.method == "exact"
    assert got.statistic == pytest.approx(ref.statistic)
    assert got.p == pytest.approx(ref.pvalue, rel=1e-10)


@pytest.mark.parametrize("rounding", [None, 1])
def test_normal_wilcoxon_matches_scipy_with_ties_and_zeros(rounding):
    d = np.random.default_rng(11).normal(0.15, 1, 80)
    if rounding is not None:
        d = np.round(d, rounding)  # ties and exact zeros
    got = S.wilcoxon_signed_rank(d)
    ref = stats.wilcoxon(d, method="approx", zero_method="wilcox", correction=False)
    assert got.method == "normal"
    assert got.statistic == pytest.approx(ref.statistic)
    assert got.p == pytest.approx(ref.pvalue, rel=1e-9)
    assert got.n == int((d != 0).sum())


def test_rank_biserial_by_hand():
    # d = [1, -2, 3, 4, -5]: |d| ranks 1..5; T+ = 1 + 3 + 4 = 8, T- = 2 + 5 = 7; r = (8 - 7) / 15
    got = S.wilcoxon_signed_rank([1, -2, 3, 4, -5])
    assert (got.t_plus, got.t_minus) == (8, 7)
    assert got.effect == pytest.approx(1 / 15)
    assert S.wilcoxon_signed_rank([1, 2, 3]).effect == pytest.approx(1.0)
    # ties: |d| = [1, 1, 2] → ranks 1.5, 1.5, 3; signs +, -, - → T+ = 1.5, T- = 4.5
    assert S.wilcoxon_signed_rank([1, -1, -2]).effect == pytest.approx((1.5 - 4.5) / 6)


def test_paired_squared_errors_direction():
    t = np.linspace(0, 1, 40)
    good = t + 0.01 * np.sin(np.arange(40))
    bad = t + 0.2 * np.cos(np.arange(40))
    res = S.wilcoxon_paired(t, bad, good)
    assert res.effect > 0.9 and res.p < 1e-6  # A (bad) has larger errors on nearly every pair
    assert S.wilcoxon_paired(t, good, bad).effect == pytest.approx(-res.effect)
    with pytest.raises(ValueError, match="equal lengths"):
        S.wilcoxon_paired(t, good[:-1], bad)


def test_all_zero_differences_are_degenerate():
    with pytest.warns(DegenerateWarning):
        res = S.wilcoxon_signed_rank([0.0, 0.0])
    assert math.isnan(res.p) and res.n == 0


def test_benjamini_hochberg_matches_statsmodels():
    p = np.random.default_rng(2).uniform(0, 0.3, 40)
    p[:5] = [1e-6, 0.001, 0.01, 0.04, 0.049]
    want = multipletests(p, method="fdr_bh")[1]
    np.testing.assert_allclose(S.benjamini_hochberg(p), want, rtol=1e-12)
    with_nan = np.append(p, np.nan)
    got = S.benjamini_hochberg(with_nan)
    assert math.isnan(got[-1])
    np.testing.assert_allclose(got[:-1], want, rtol=1e-12)  # NaN does not count as a test
    with pytest.raises(ValueError):
        S.benjamini_hochberg([0.5, 1.5])


def test_paired_frame_matches_on_pairs_and_averages_seeds():
    pred = pd.DataFrame(
        {
            "player_id": ["a", "a", "b", "a", "a", "b", "c"],
            "map_id": ["x", "x", "y", "x", "x", "y", "z"],
            "y_true": [0.5] * 7,
            "y_pred": [0.4, 0.6, 0.7, 0.1, 0.1, 0.2, 0.9],
            "model": ["fm", "fm", "fm", "mean", "mean", "mean", "mean"],
            "seed": [0, 1, 0, 0, 0, 0, 0],
            "embed": [8, 8, 8, np.nan, np.nan, np.nan, np.nan],
        }
    )
    pf = S.paired_frame(pred, {"model": "fm", "embed": 8}, {"model": "mean", "embed": np.nan})
    assert len(pf) == 2  # pair (c, z) only exists for one model
    row = pf.set_index(["player_id", "map_id"]).loc[("a", "x")]
    assert row["pred_a"] == pytest.approx(0.5) and row["pred_b"] == pytest.approx(0.1)


def test_benjamini_hochberg_properties():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    @settings(max_examples=60, deadline=None)
    @given(st.lists(st.floats(0, 1), min_size=1, max_size=30))
    def check(ps):
        p = np.array(ps)
        adj = S.benjamini_hochberg(p)
        assert np.all(adj >= p - 1e-12) and np.all(adj <= 1)
        order = np.argsort(p, kind="stable")
        assert np.all(np.diff(adj[order]) >= -1e-12)  # same order as the raw p-values
        np.testing.assert_allclose(adj, multipletests(p, method="fdr_bh")[1], rtol=1e-10, atol=1e-12)

    check()
