"""The FM: planted recovery near the noise floor, flag offset recovery, lazy decay, estimator contract."""

from __future__ import annotations

import pickle

import numpy as np
import pandas as pd
import pytest
import torch
from sklearn.base import clone
from sklearn.exceptions import NotFittedError as SkNotFitted

from generator.errors import PspError
from psp.baselines import BiasesBaseline, MeanBaseline
from psp.experiment import TUNED_FM
from psp.fm import FMRegressor, NotFittedError, _LazyAdam
from psp.splits import pairs_split
from psp.tables import planted_tables

FAST = dict(TUNED_FM, max_epochs=60, patience=5, device="cpu")


@pytest.fixture(scope="module")
def planted():
    human, synthetic = planted_tables(n_players=150, n_maps=100, density=0.4, noise=0.05, seed=0)
    split = pairs_split(human, test_fraction=0.15, seed=0)
    test = split.test.merge(human.frame[["player_id", "map_id", "truth"]], on=["player_id", "map_id"])
    return human, synthetic, split, test


@pytest.fixture(scope="module")
def fitted(planted):
    _, _, split, _ = planted
    return FMRegressor(**FAST).fit(split.train)


def test_planted_recovered_near_noise_floor(planted, fitted):
    _, _, split, test = planted
    floor = float(((test.score - test.truth) ** 2).mean())
    mse = float(((fitted.predict(test) - test.score) ** 2).mean())
    bias = BiasesBaseline().fit(split.train).predict(test)
    mse_bias = float(((bias - test.score) ** 2).mean())
    # ~34 training rows per player: estimation error keeps any model above the floor (myFM's Bayesian FM
    # reaches ~1.3x here, ours ~1.5x); the interaction carries ~1/3 of the signal, so biases alone sit far above
    assert mse < 1.7 * floor, (mse, floor)
    assert mse < 0.6 * mse_bias, (mse, mse_bias)


def test_flag_recovers_planted_offset(planted):
    human, synthetic, _, _ = planted
    rows = pd.concat([human.frame, synthetic.frame[synthetic.frame.source == "K"]], ignore_index=True)
    fm = FMRegressor(**FAST).fit(rows)
    pairs = human.frame[["player_id", "map_id"]].iloc[:500]
    shift = fm.predict(pairs.assign(source="K")) - fm.predict(pairs.assign(source="human"))
    assert shift.mean() == pytest.approx(0.1, abs=0.02)  # planted offset of source K


def test_predictions_clipped_and_unknown_ids(fitted):
    X = pd.DataFrame({"player_id": ["p0000", "nobody", "p0001"], "map_id": ["m0000", "m0001", "nomap"]})
    y = fitted.predict(X)
    assert 0 <= y[0] <= 1 and np.isnan(y[1]) and np.isnan(y[2])
    ign = clone(fitted).set_params(unknown="ignore")
    ign.__dict__.update({k: v for k, v in fitted.__dict__.items() if k.endswith("_")})
    y2 = ign.predict(X)
    assert np.isfinite(y2).all() and y2[0] == y[0]


def test_lazy_adam_leaves_absent_rows_alone():
    p = torch.ones(4, 2)
    opt = _LazyAdam({"V": p}, lr=0.1, weight_decay=0.5)
    opt.step("V", p, torch.ones(2, 2), torch.tensor([0, 2]))
    assert torch.equal(p[1], torch.ones(2)) and torch.equal(p[3], torch.ones(2))
    assert (p[0] < 1).all()
    # the first step of Adam moves by lr (sign of grad) and decoupled decay multiplies by 1 - lr * wd
    assert p[0, 0].item() == pytest.approx(1 * (1 - 0.05) - 0.1, abs=1e-5)


def test_dense_decay_shrinks_unseen_rows_lazy_does_not():
    X = pd.DataFrame(
        {
            "player_id": ["a"] * 50 + ["b"],
            "map_id": [f"m{i}" for i in range(50)] + ["m0"],
            "score": np.r_[np.full(50, 0.7), 0.2],
        }
    )
    kw = dict(
        embed_dim=4,
        batch_size=8,
        dropout=0.0,
        lr=1e-2,
        weight_decay=10.0,
        max_epochs=5,
        val_fraction=0,
        init_std=0.5,
        device="cpu",
    )
    lazy, dense = FMRegressor(**kw).fit(X), FMRegressor(**kw, lazy=False).fit(X)
    init = FMRegressor(**dict(kw, max_epochs=0)).fit(X)
    # player "b" has one row, so it is in 1 of 7 batches per epoch
    norm = lambda m: m.params_["E"][m.rows_of("player_id", ["b"])[0], :4].norm()  # noqa: E731
    assert norm(dense) < 0.2 * norm(lazy)
    assert norm(lazy) > 0.4 * norm(init)  # ~5 decays by 0.9 (lazy) vs ~35 (dense)


def test_same_seed_same_model(planted):
    _, _, split, test = planted
    kw = dict(FAST, max_epochs=3)
    a, b = FMRegressor(**kw, seed=1).fit(split.train), FMRegressor(**kw, seed=1).fit(split.train)
    np.testing.assert_array_equal(a.predict(test), b.predict(test))
    assert not np.array_equal(a.predict(test), FMRegressor(**kw, seed=2).fit(split.train).predict(test))


def test_save_load_round_trip(tmp_path, fitted, planted):
    test = planted[3]
    fitted.save(tmp_path / "m.pt")
    back = FMRegressor.load(tmp_path / "m.pt", device="cpu")
    np.testing.assert_allclose(back.predict(test), fitted.predict(test), rtol=0, atol=1e-7)
    assert back.get_params() == fitted.get_params()


def test_numeric_features_used(planted):
    human, _, split, test = planted
    nps = {m: float(i % 7) for i, m in enumerate(human.maps)}
    tr = split.train.assign(nps=split.train.map_id.map(nps))
    fm = FMRegressor(**dict(FAST, max_epochs=3), features=("nps",)).fit(tr)
    assert fm.params_["N"].shape == (1, 17) and np.isfinite(fm.predict(test.assign(nps=1.0))).all()
    with pytest.raises(PspError, match="missing feature column nps"):
        fm.predict(test)


def test_fold_in_learns_a_new_map(planted):
    human, synthetic, _, _ = planted
    f = pd.concat([human.frame, synthetic.frame[synthetic.frame.source == "K"]], ignore_index=True)
    new = f.map_id.isin(["m0098", "m0099"])
    fm = FMRegressor(**FAST).fit(f[~new])
    before = {k: v.clone() for k, v in fm.params_.items()}
    rows = f[new & (f.source == "K")]
    fm.fold_in_maps(rows, max_epochs=150)
    n_old = before["E"].shape[0]
    assert fm.params_["E"].shape[0] == n_old + 2
    assert torch.equal(before["E"], fm.params_["E"][:n_old]) and torch.equal(before["w0"], fm.params_["w0"])
    truth = f[new & (f.source == "human")]
    err = float(((fm.predict(truth) - truth.score) ** 2).mean())
    assert err < 0.5 * float(((truth.score - truth.score.mean()) ** 2).mean())


@pytest.mark.parametrize(
    "make",
    [lambda: FMRegressor(**dict(FAST, max_epochs=2)), MeanBaseline, BiasesBaseline],
    ids=["fm", "mean", "biases"],
)
def test_estimator_contract(make, planted):
    _, _, split, test = planted
    est = make()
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
    np.testing.assert_allclose(clone(est).fit(split.train).predict(test), y, atol=1e-6)
    unknown = pd.DataFrame({"player_id": ["nobody"], "map_id": ["nomap"]})
    out = est.predict(unknown)
    assert np.isnan(out[0]) if not isinstance(est, MeanBaseline) else np.isfinite(out[0])


def test_closed_form_gradients_match_autograd():
    from psp.fm import fm_forward, fm_grad

    gen = torch.Generator().manual_seed(0)
    U, B, F, D, k = 7, 11, 3, 2, 4
    rows = torch.randn(U, k + 1, generator=gen, dtype=torch.float64, requires_grad=True)
    N = torch.randn(D, k + 1, generator=gen, dtype=torch.float64, requires_grad=True)
    w0 = torch.tensor(0.3, dtype=torch.float64, requires_grad=True)
    inv = torch.randint(0, U, (B, F), generator=gen)
    scale = (torch.rand(B, F, k + 1, generator=gen, dtype=torch.float64) > 0.3) / 0.7
    num, y = torch.randn(B, D, generator=gen, dtype=torch.float64), torch.rand(B, generator=gen, dtype=torch.float64)
    g = rows[inv] * scale
    pred = fm_forward(g[..., :k], g[..., k], num, w0, N[:, k], N[:, :k])
    loss = ((pred - y) ** 2).mean() + 0.1 * (g[..., :k] ** 2).sum((1, 2)).mean() + 0.05 * (g[..., k] ** 2).sum(1).mean()
    ref = torch.autograd.grad(loss, [rows, w0, N])
    got = fm_grad(rows.detach(), inv, scale, num, w0.detach(), N.detach(), y, l2=0.1, l2_linear=0.05)
    for a, b in zip(got, ref):
        torch.testing.assert_close(a, b)
