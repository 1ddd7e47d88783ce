"""The Bayesian FM's optimisations change no bit: the overlapped pilot + final chains give the samples of pilot
then final, the field gathers equal the segment repeats they replaced, and one gather serves ŷ and q."""

from __future__ import annotations

import numpy as np
import pytest

import psp.fm_bayes as fm_bayes
from psp.fm_bayes import BayesianFMRegressor, _Field
from psp.tables import planted_tables


@pytest.fixture(scope="module")
def rows():
    human, synthetic = planted_tables(n_players=120, n_maps=80, density=0.4, seed=4)
    return human.frame.drop(columns="truth")


def _same(a: BayesianFMRegressor, b: BayesianFMRegressor) -> None:
    assert a.n_epochs_ == b.n_epochs_ and a.n_samples_ == b.n_samples_
    for key in a.samples_:
        np.testing.assert_array_equal(a.samples_[key], b.samples_[key], err_msg=key)
    assert a.train_rmse_ == b.train_rmse_ and a.residual_var_ == b.residual_var_
    np.testing.assert_array_equal(a.pilot_mse_, b.pilot_mse_)


@pytest.mark.parametrize(
    "params",
    [
        dict(embed_dim=4, n_iter=40),
        dict(embed_dim=3, n_iter=30, burn_in=5),
        dict(embed_dim=2, n_iter=47, max_samples=7),
    ],
)
def test_overlapped_chains_give_the_sequential_samples(rows, params):
    seq = BayesianFMRegressor(**params, seed=2, overlap=False).fit(rows)
    both = BayesianFMRegressor(**params, seed=2, overlap=True).fit(rows)
    assert seq.pilot_mse_ is not None and seq.n_epochs_ < params["n_iter"]  # the final chain is cut short
    _same(seq, both)
    np.testing.assert_array_equal(seq.predict(rows), both.predict(rows))


def test_overlap_when_the_pilot_is_skipped(rows):
    """Too few held-out rows: the pilot returns n_iter at once and the final chain runs them all."""
    small = rows.iloc[:600]
    a = BayesianFMRegressor(embed_dim=3, n_iter=25, seed=1, overlap=False).fit(small)
    b = BayesianFMRegressor(embed_dim=3, n_iter=25, seed=1, overlap=True).fit(small)
    assert a.pilot_mse_ is None and b.n_epochs_ == 25
    for key in a.samples_:
        np.testing.assert_array_equal(a.samples_[key], b.samples_[key])


def test_overlap_default_follows_the_table_size(monkeypatch):
    fm = BayesianFMRegressor()
    monkeypatch.setattr(fm_bayes.os, "sched_getaffinity", lambda pid: {0, 1})
    assert not fm._overlaps(fm_bayes.OVERLAP_ROWS - 1) and fm._overlaps(fm_bayes.OVERLAP_ROWS)
    monkeypatch.setattr(fm_bayes.os, "sched_getaffinity", lambda pid: {0})
    assert not fm._overlaps(10 * fm_bayes.OVERLAP_ROWS)
    assert not BayesianFMRegressor(tune_fraction=None, overlap=True)._overlaps(10)


def test_a_failing_pilot_stops_the_final_chain(rows, monkeypatch):
    def boom(*args):
        raise RuntimeError("pilot failed")

    fm = BayesianFMRegressor(embed_dim=2, n_iter=20, overlap=True)
    monkeypatch.setattr(fm, "_tune_sweeps", boom)
    with pytest.raises(RuntimeError, match="pilot failed"):
        fm.fit(rows)


def test_field_gather_equals_the_segment_repeat():
    rng = np.random.default_rng(0)
    local = np.sort(rng.integers(0, 50, 400))
    local[local == 7] = 8  # a level with no rows
    fd = _Field(local, 50, sorted_rows=True)
    a = rng.standard_normal(50).astype(np.float32)
    present = np.flatnonzero(fd.counts > 0)
    np.testing.assert_array_equal(fd.expand(a), np.repeat(a[present], fd.counts[present].astype(int)))
    v = rng.standard_normal(400).astype(np.float32)
    ref = np.zeros(50)
    np.add.at(ref, local, v.astype(np.float64))
    np.testing.assert_allclose(fd.sum(v), ref, rtol=1e-5, atol=1e-5)


def test_state_parts_q_is_the_sum_of_the_gathered_embeddings():
    rng = np.random.default_rng(1)
    E, Nf = rng.standard_normal((30, 5)), rng.standard_normal((2, 5))
    idx, num = rng.integers(0, 30, (100, 3)), rng.standard_normal((100, 2))
    pred, q = BayesianFMRegressor._state_parts(E, Nf, 0.3, idx, num)
    np.testing.assert_array_equal(q, sum(E[idx[:, c], :4] for c in range(3)) + num @ Nf[:, :4])
    np.testing.assert_array_equal(pred, BayesianFMRegressor._predict_state(E, Nf, 0.3, idx, num))
    x = idx[:5]
    v = E[:, :4]
    brute = [
        0.3
        + sum(E[i, 4] for i in r)
        + num[j] @ Nf[:, 4]
        + sum(
            (v[r[a]] if a < 3 else num[j, a - 3] * Nf[a - 3, :4])
            @ (v[r[b]] if b < 3 else num[j, b - 3] * Nf[b - 3, :4])
            for a in range(5)
            for b in range(a + 1, 5)
        )
        for j, r in enumerate(x)
    ]
    np.testing.assert_allclose(pred[:5], brute, rtol=1e-10)
