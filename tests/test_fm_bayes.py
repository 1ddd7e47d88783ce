"""The Bayesian (Gibbs-sampled) FM: planted recovery, flag offset, conditionals, estimator contract, persistence."""

from __future__ import annotations

import pickle

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError as SkNotFitted

from generator.errors import PspError
from psp.baselines import BiasesBaseline
from psp.fm_bayes import BayesianFMRegressor, NotFittedError
from psp.splits import pairs_split
from psp.tables import leaderboard_table, planted_tables, top_per_map

FAST = dict(embed_dim=8, n_iter=60)


@pytest.fixture(scope="module")
def planted():
    human, synthetic = planted_tables(n_players=150, n_maps=100, density=0.4, noise=0.05, seed=0)
    split = pairs_split(human, test_fraction=0.15, seed=0)
    test = split.test.merge(human.frame[["player_id", "map_id", "truth"]], on=["player_id", "map_id"])
    return human, synthetic, split, test


@pytest.fixture(scope="module")
def fitted(planted):
    return BayesianFMRegressor(**FAST).fit(planted[2].train)


def test_planted_recovered_near_noise_floor(planted, fitted):
    _, _, split, test = planted
    floor = float(((test.score - test.truth) ** 2).mean())
    mse = float(((fitted.predict(test) - test.score) ** 2).mean())
    mse_bias = float(((BiasesBaseline().fit(split.train).predict(test) - test.score) ** 2).mean())
    # ~34 training rows per player keep any model above the floor; myFM's Gibbs FM reaches ~1.3x here (the SGD FM
    # test allows 1.7x). Biases alone miss the interaction (~1/3 of the signal).
    assert mse < 1.4 * floor, (mse, floor)
    assert mse < 0.6 * mse_bias, (mse, mse_bias)
    # the posterior noise variance 1/α estimates the planted noise (0.05² = 0.0025) up to in-sample overfit
    assert 0.5 * 0.0025 < fitted.residual_var_ < 1.2 * 0.0025


def test_predictive_spread_is_calibrated(planted, fitted):
    """Held-out scores fall inside mean ± z·sqrt(posterior var + noise var) about as often as a Gaussian says
    (what `psp recommend --band` relies on). 887 test pairs: a binomial SE of ~0.7 pts at 95 %, ~1.6 at 68 %."""
    test = planted[3]
    mean, std = fitted.predict_dist(test)
    z = np.abs(test.score - mean) / np.sqrt(std**2 + fitted.residual_var_)
    assert 0.93 < float((z < 1.96).mean()) < 0.975
    assert 0.63 < float((z < 1.0).mean()) < 0.74


def test_flag_recovers_planted_offset(planted):
    human, synthetic, _, _ = planted
    rows = pd.concat([human.frame, synthetic.frame[synthetic.frame.source == "K"]], ignore_index=True)
    fm = BayesianFMRegressor(**FAST).fit(rows)
    pairs = human.frame[["player_id", "map_id"]].iloc[:500]
    shift = fm.predict(pairs.assign(source="K")) - fm.predict(pairs.assign(source="human"))
    assert shift.mean() == pytest.approx(0.1, abs=0.01)  # planted offset of source K
    assert fm.active_.tolist() == [True, True, True]


def test_single_level_field_is_fixed_at_zero(fitted):
    # every training row is human: the flag is redundant with w0 and stays zero in every sample
    assert fitted.active_.tolist() == [True, True, False]
    flag_rows = fitted.rows_of("source", fitted.sources_)
    assert np.all(fitted.samples_["E"][:, flag_rows] == 0)


def test_conditional_update_is_exact_on_a_tiny_problem():
    """One-parameter check of the Gaussian full conditional: with the embeddings fixed near zero (huge prior
    precision via a tiny init and k = 1), the posterior mean of w0 + w_player + w_map on a noiseless table
    reproduces the table — the linear part alone must fit an additive table exactly."""
    rng = np.random.default_rng(0)
    bp, bm = rng.normal(0, 0.1, 20), rng.normal(0, 0.1, 15)
    P, M = np.meshgrid(np.arange(20), np.arange(15), indexing="ij")
    X = pd.DataFrame(
        {
            "player_id": [f"p{i}" for i in P.ravel()],
            "map_id": [f"m{j}" for j in M.ravel()],
            "score": 0.5 + bp[P.ravel()] + bm[M.ravel()],
        }
    )
    fm = BayesianFMRegressor(embed_dim=1, n_iter=200, init_std=1e-4).fit(X)
    np.testing.assert_allclose(fm.predict(X), X.score, atol=0.01)


def test_small_table_is_not_swamped_by_the_noise_prior(monkeypatch):
    """The noise prior's rate is β0·var(y), so on a ~30-row table it does not claim a huge noise: with the plain
    libFM β0 = 1 the posterior noise variance is ~0.1 on a table whose noise is 0.0025, and the fit is poor."""
    import psp.fm_bayes as fb

    human, _ = planted_tables(n_players=30, n_maps=20, density=0.07, noise=0.05, seed=0)
    f = human.frame
    fm = BayesianFMRegressor(n_iter=60).fit(f)
    assert fm.residual_var_ < 0.02 and float(((fm.predict(f) - f.truth) ** 2).mean()) < 0.25 * f.score.var()
    # the same fit with libFM's unscaled β0 = 1 is what the scaling prevents
    monkeypatch.setattr(fb, "_noise_rate", lambda y: fb.B0)
    plain = BayesianFMRegressor(n_iter=60).fit(f)
    assert plain.residual_var_ > 0.05


def test_leaderboard_table_shape():
    """The planted leaderboard looks like the real one it stands for: near-ceiling scores, few plays per player."""
    t = leaderboard_table(seed=0).frame
    plays = t.player_id.value_counts()
    assert len(t) == 2000 and t.map_id.nunique() == 200 and (t.groupby("map_id").size() == 10).all()
    assert 200 < t.player_id.nunique() < 500 and 0.4 < (plays <= 2).mean() < 0.8
    assert t.score.min() > 0.7 and 0.02 < t.score.std() < 0.05
    cut = top_per_map(pd.concat([t, t.assign(score=t.score - 1.0, player_id=t.player_id + "x")]), 10).frame
    assert len(cut) == 2000 and not cut.player_id.str.endswith("x").any()


def test_default_holds_on_a_near_ceiling_leaderboard():
    """On a sparse top-10 leaderboard (sd 0.034, half the players with <= 2 plays) the default FM beats player +
    map biases on MSE and r. With libFM's unit-scale precision priors and a fixed init sd of 0.1, 16 free
    dimensions per one-play player fitted noise: 1.5x the biases' MSE and a lower r (benchmarks/fm_peers.py)."""
    t = leaderboard_table(seed=1).frame
    split = pairs_split(t, test_fraction=0.1, seed=0)
    y = split.test.score.to_numpy()
    fm = BayesianFMRegressor(seed=0, unknown="ignore").fit(split.train)
    bias = BiasesBaseline(unknown="ignore").fit(split.train).predict(split.test)
    pred = fm.predict(split.test)
    assert float(np.mean((pred - y) ** 2)) < 0.6 * float(np.mean((bias - y) ** 2))
    assert np.corrcoef(pred, y)[0, 1] > np.corrcoef(bias, y)[0, 1]


def test_priors_and_init_follow_the_targets_scale():
    """Scaling the targets by c scales the precision hyper-prior rates by c (embeddings) and c² (linear weights),
    and the automatic initial embedding sd by √c: the sampler starts from the same state in standardised units."""
    import psp.fm_bayes as fb

    rng = np.random.default_rng(0)
    y = rng.normal(0, 0.2, 500)
    players, maps = rng.integers(1, 40, 500), rng.integers(50, 90, 500)
    r1, r2 = fb._precision_rates(y, 4), fb._precision_rates(0.25 * y, 4)
    assert np.allclose(r2[:4] / r1[:4], 0.25) and np.isclose(r2[4] / r1[4], 0.0625)
    i1, i2 = fb._auto_init_std(y, players, maps, 4), fb._auto_init_std(0.25 * y, players, maps, 4)
    assert np.isclose(i2 / i1, 0.5)
    f = planted_tables(n_players=30, n_maps=20, density=0.5, seed=0)[0].frame
    assert BayesianFMRegressor(embed_dim=2, n_iter=5).fit(f).init_std_ > 0
    assert BayesianFMRegressor(embed_dim=2, n_iter=5, init_std=0.3).fit(f).init_std_ == 0.3
    with pytest.raises(ValueError, match="init_std"):
        BayesianFMRegressor(init_std=0.0).fit(f)


def test_chain_starts_at_the_biases(planted, monkeypatch):
    """The linear weights start at the ridge biases, so two sweeps already predict as well as biases do; started
    at zero (libFM), their first prior precision draw is huge and pins them there (1.7x the biases' MSE here)."""
    import psp.fm_bayes as fb

    _, _, split, test = planted
    y = test.score.to_numpy()
    bias = float(np.mean((BiasesBaseline().fit(split.train).predict(test) - y) ** 2))
    kw = dict(FAST, n_iter=2, tune_fraction=None)
    assert float(np.mean((BayesianFMRegressor(**kw).fit(split.train).predict(test) - y) ** 2)) < 1.05 * bias
    start = fb._initial_state
    monkeypatch.setattr(fb, "_initial_state", lambda *a: (np.zeros_like(start(*a)[0]), start(*a)[1]))
    assert float(np.mean((BayesianFMRegressor(**kw).fit(split.train).predict(test) - y) ** 2)) > 1.5 * bias


def _additive_heavy_tailed(seed=0):
    """400 players x 300 maps, ~3 400 pairs: score = 0.6 + player + map biases + t(3) noise, no interactions."""
    rng = np.random.default_rng(seed)
    bp, bm = rng.normal(0, 0.1, 400), rng.normal(0, 0.1, 300)
    f = pd.DataFrame({"p": rng.integers(0, 400, 4000), "m": rng.integers(0, 300, 4000)}).drop_duplicates()
    return pd.DataFrame(
        {
            "player_id": "p" + f.p.astype(str),
            "map_id": "m" + f.m.astype(str),
            "score": np.clip(0.6 + bp[f.p] + bm[f.m] + 0.05 * rng.standard_t(3, len(f)), 0, 1),
        }
    )


def test_pilot_chain_chooses_fewer_sweeps_where_the_posterior_overfits():
    """With no interactions to find and heavy-tailed noise, the posterior's 16 dimensions slowly fit noise (its
    noise sd falls from 0.058 at 40 sweeps to 0.033 at 150; the true sd is 0.087), so more sweeps are worse.
    The pilot chain stops earlier and predicts better than a fixed 150 sweeps."""
    t = _additive_heavy_tailed()
    split = pairs_split(t, test_fraction=0.15, seed=0)
    y = split.test.score.to_numpy()
    fixed = BayesianFMRegressor(n_iter=150, tune_fraction=None, unknown="ignore").fit(split.train)
    tuned = BayesianFMRegressor(n_iter=150, unknown="ignore").fit(split.train)
    assert fixed.n_epochs_ == 150 and fixed.pilot_mse_ is None and np.isnan(fixed.val_mse_)
    assert tuned.n_epochs_ < 150
    assert float(np.mean((tuned.predict(split.test) - y) ** 2)) < float(np.mean((fixed.predict(split.test) - y) ** 2))
    # the choice is the argmin of the pilot's held-out MSE per sweep count; counts below n_iter // 5 are not tried
    assert len(tuned.pilot_mse_) == 151 and np.isinf(tuned.pilot_mse_[:30]).all()
    assert tuned.n_epochs_ == int(np.argmin(tuned.pilot_mse_)) and tuned.val_mse_ == tuned.pilot_mse_.min()


def test_pilot_needs_enough_held_out_rows():
    """Below MIN_TUNE_ROWS held-out rows (here a 1 200-row table, 120 held out) the given n_iter is used."""
    import psp.fm_bayes as fb

    f = planted_tables(n_players=60, n_maps=40, density=0.5, seed=0)[0].frame
    fm = BayesianFMRegressor(embed_dim=2, n_iter=30).fit(f)
    assert 0.1 * len(f) < fb.MIN_TUNE_ROWS and fm.n_epochs_ == 30 and fm.pilot_mse_ is None
    with pytest.raises(ValueError, match="tune_fraction"):
        BayesianFMRegressor(tune_fraction=1.0).fit(f)


def test_predictions_clipped_and_unknown_ids(fitted):
    X = pd.DataFrame({"player_id": ["p0000", "nobody", "p0001"], "map_id": ["m0000", "m0001", "nomap"]})
    y = fitted.predict(X)
    assert 0 <= y[0] <= 1 and np.isnan(y[1]) and np.isnan(y[2])
    mean, std = fitted.predict_dist(X)
    assert std[0] > 0 and np.isnan(std[1])
    ign = clone(fitted).set_params(unknown="ignore")
    ign.__dict__.update({k: v for k, v in fitted.__dict__.items() if k.endswith("_")})
    y2 = ign.predict(X)
    assert np.isfinite(y2).all() and y2[0] == y[0]
    far = pd.DataFrame({"player_id": ["p0000"], "map_id": ["m0000"], "source": ["human"]})
    assert 0 <= fitted.predict(far)[0] <= 1


def test_same_seed_same_model(planted):
    _, _, split, test = planted
    kw = dict(FAST, n_iter=10)
    a, b = BayesianFMRegressor(**kw, seed=1).fit(split.train), BayesianFMRegressor(**kw, seed=1).fit(split.train)
    np.testing.assert_array_equal(a.predict(test), b.predict(test))
    assert not np.array_equal(a.predict(test), BayesianFMRegressor(**kw, seed=2).fit(split.train).predict(test))


def test_save_load_round_trip(tmp_path, fitted, planted):
    test = planted[3]
    fitted.save(tmp_path / "m.pt")
    back = BayesianFMRegressor.load(tmp_path / "m.pt", device="cpu")
    np.testing.assert_array_equal(back.predict(test), fitted.predict(test))
    assert back.get_params() == fitted.get_params()
    assert back.residual_var_ == fitted.residual_var_


def test_thinning_caps_stored_samples(planted):
    fm = BayesianFMRegressor(embed_dim=2, n_iter=50, burn_in=10, max_samples=7, tune_fraction=None)
    fm.fit(planted[2].train)
    assert fm.n_samples_ == 7 and fm.samples_["E"].shape[0] == 7  # 40 kept sweeps, every 6th stored
    with pytest.raises(ValueError, match="burn_in"):
        BayesianFMRegressor(n_iter=5, burn_in=5).fit(planted[2].train)


def test_numeric_features_used(planted):
    human, _, split, test = planted
    nps = {m: float(i % 7) for i, m in enumerate(human.maps)}
    tr = split.train.assign(nps=split.train.map_id.map(nps))
    fm = BayesianFMRegressor(embed_dim=4, n_iter=10, features=("nps",)).fit(tr)
    assert fm.samples_["N"].shape[1:] == (1, 5) and np.isfinite(fm.predict(test.assign(nps=1.0))).all()
    with pytest.raises(PspError, match="missing feature column nps"):
        fm.predict(test)


def test_numeric_feature_effect_recovered():
    """A dense feature with a planted linear effect: its posterior weight (in standardised units) matches."""
    rng = np.random.default_rng(1)
    P, M = np.meshgrid(np.arange(30), np.arange(20), indexing="ij")
    diff = rng.normal(0, 1, 20)
    X = pd.DataFrame(
        {"player_id": [f"p{i}" for i in P.ravel()], "map_id": [f"m{j}" for j in M.ravel()], "diff": diff[M.ravel()]}
    )
    X["score"] = 0.6 - 0.1 * X["diff"] + rng.normal(0, 0.01, len(X))
    fm = BayesianFMRegressor(embed_dim=2, n_iter=100, features=("diff",)).fit(X)
    assert float(((fm.predict(X) - X.score) ** 2).mean()) < 2 * 0.01**2


def test_fold_in_learns_a_new_map(planted):
    human, synthetic, _, _ = planted
    f = pd.concat([human.frame, synthetic.frame[synthetic.frame.source == "K"]], ignore_index=True)
    new = f.map_id.isin(["m0098", "m0099"])
    fm = BayesianFMRegressor(**FAST).fit(f[~new])
    before = {k: v.copy() for k, v in fm.samples_.items()}
    fm.fold_in_maps(f[new & (f.source == "K")], n_iter=10)
    n_old = before["E"].shape[1]
    assert fm.samples_["E"].shape[1] == n_old + 2
    assert np.array_equal(before["E"], fm.samples_["E"][:, :n_old]) and np.array_equal(before["w0"], fm.samples_["w0"])
    truth = f[new & (f.source == "human")]
    err = float(((fm.predict(truth) - truth.score) ** 2).mean())
    assert err < 0.5 * float(((truth.score - truth.score.mean()) ** 2).mean())


def test_estimator_contract(planted):
    _, _, split, test = planted
    est = BayesianFMRegressor(embed_dim=2, n_iter=5)
    params = est.get_params()
    assert not [k for k in vars(est) if k.endswith("_")]
    with pytest.raises(NotFittedError):
        est.predict(test)
    with pytest.raises(SkNotFitted):
        est.predict(test)
    assert est.fit(split.train) is est
    assert est.get_params() == params
    y = est.predict(test)
    np.testing.assert_allclose(pickle.loads(pickle.dumps(est)).predict(test), y)
    np.testing.assert_allclose(clone(est).fit(split.train).predict(test), y)
    with pytest.raises(PspError, match="missing column"):
        est.fit(split.train.drop(columns="map_id"))


# ----- integration: experiments, recommender, CLI -----


def test_experiment_with_bayes_model(planted, tmp_path):
    from psp.experiment import run_pairs

    human, _, split, test = planted
    m = run_pairs(split, None, tmp_path, seeds=[0], fm_params=dict(FAST, n_iter=30), model="bayes", progress=False)
    assert m["meta"]["fm_model"] == "bayes" and m["configs"]["fm"]["mse"] < m["configs"]["biases"]["mse"]
    back = BayesianFMRegressor.load(tmp_path / "runs" / "fm" / "e16" / "s0" / "model.pt")
    assert back.get_params()["n_iter"] == 30
    with pytest.raises(PspError, match="unknown FM model 'als'; expected one of sgd, bayes"):
        run_pairs(split, None, tmp_path / "x", seeds=[0], model="als", progress=False)


def test_recommender_with_bayes_model(planted, tmp_path):
    from psp.recommend import Ensemble, fit_recommender, recommend

    human, _, _, _ = planted
    rows = human.frame.drop(columns="truth")
    ens = fit_recommender(
        rows[rows.player_id != "p0003"]
        .iloc[::2]
        .pipe(lambda r: pd.concat([r, rows[rows.player_id == "p0003"].iloc[:10]])),
        seeds=[0],
        fm_params=dict(FAST, n_iter=30),
        model="bayes",
    )
    top = recommend(ens, "p0003", top=5, band=(0.5, 0.8))
    # one Bayesian model still gives an uncertainty: its posterior spread
    assert len(top) == 5 and (top.y_std > 0).all() and top.p_band.between(0, 1).all()
    back = Ensemble.load(ens.save(tmp_path / "rec"))
    assert isinstance(back.models[0], BayesianFMRegressor)
    pd.testing.assert_frame_equal(recommend(back, "p0003", top=5, band=(0.5, 0.8)), top)


def test_cli_model_choice(tmp_path):
    import json

    from psp.cli import main

    human, _ = planted_tables(n_players=60, n_maps=40, density=0.5, seed=3)
    csv = tmp_path / "mine.csv"
    human.frame[["player_id", "map_id", "score"]].to_csv(csv, index=False)
    for model, extra in (("sgd", ["--epochs", "5"]), ("bayes", ["--iters", "20"])):
        out = tmp_path / model
        assert (
            main(
                [
                    "fit",
                    "--scores",
                    str(csv),
                    "--model",
                    model,
                    "--seeds",
                    "1",
                    "--recommender-seeds",
                    "1",
                    "--out",
                    str(out),
                    "--quiet",
                    *extra,
                ]
            )
            == 0
        )
        meta = json.loads((out / "metrics.json").read_text())["meta"]
        assert meta["fm_model"] == model
        assert json.loads((out / "recommender" / "ensemble.json").read_text())["model"] == model
    assert main(["fit", "--scores", str(csv), "--iters", "1", "--out", str(tmp_path / "bad")]) == 1
    assert not (tmp_path / "bad").exists()
