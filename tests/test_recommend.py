"""Recommendations: ranking unplayed maps, ensemble spread, band probabilities, cold start and fold-in."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm, spearmanr

from generator.errors import PspError, TableError
from psp.experiment import TUNED_FM
from psp.recommend import Ensemble, band_probability, fit_recommender, fold_in, map_status, recommend
from psp.tables import planted_tables

FAST = dict(TUNED_FM, max_epochs=40, patience=5, device="cpu")
PLAYER = "p0003"


@pytest.fixture(scope="module")
def setup():
    human, synthetic = planted_tables(n_players=120, n_maps=80, density=0.5, seed=4)
    h = human.frame
    hidden = h[(h.player_id == PLAYER)].iloc[::2]  # half of this player's maps become "unplayed"
    rows = h.drop(hidden.index)
    new_map = rows.map_id.isin(["m0079"])  # a map the model never sees (for fold-in)
    syn_new = synthetic.frame[synthetic.frame.map_id == "m0079"]
    ens = fit_recommender(rows[~new_map], seeds=[0, 1, 2], fm_params=FAST)
    return ens, hidden[hidden.map_id != "m0079"], syn_new, rows


def test_ranks_unplayed_maps_by_truth(setup):
    ens, hidden, _, rows = setup
    recs = recommend(ens, PLAYER, top=None)
    played = set(rows[rows.player_id == PLAYER].map_id)
    assert not set(recs.map_id) & played and set(hidden.map_id) <= set(recs.map_id)
    assert list(recs.columns) == ["map_id", "y_pred", "y_std", "p_band"]
    assert recs.y_pred.is_monotonic_decreasing and recs.p_band.isna().all()
    got = recs.set_index("map_id").loc[hidden.map_id, "y_pred"]
    assert spearmanr(got, hidden.truth).statistic > 0.7
    assert (recs.y_std > 0).all()  # three seeds disagree a little
    assert len(recommend(ens, PLAYER, top=5)) == 5


def test_band_probability_matches_gaussian():
    mean, var = np.array([0.5, 0.7, 0.95]), np.array([0.01, 0.04, 0.0025])
    ref = norm.cdf(0.8, mean, np.sqrt(var)) - norm.cdf(0.6, mean, np.sqrt(var))
    np.testing.assert_allclose(band_probability(mean, var, 0.6, 0.8), ref, atol=1e-9)
    # an edge at 1 is open: scores clip there, so P(score >= 0.9) counts everything above 0.9
    np.testing.assert_allclose(band_probability(mean, var, 0.9, 1.0), 1 - norm.cdf(0.9, mean, np.sqrt(var)))


def test_band_column_and_validation(setup):
    ens = setup[0]
    recs = recommend(ens, PLAYER, top=10, band=(0.6, 0.8))
    assert recs.p_band.between(0, 1).all() and recs.p_band.is_monotonic_decreasing
    by_score = recommend(ens, PLAYER, top=None, band=(0.6, 0.8), by="score")
    assert by_score.y_pred.is_monotonic_decreasing and by_score.p_band.notna().all()
    with pytest.raises(TableError, match="band"):
        recommend(ens, PLAYER, band=(0.8, 0.6))
    with pytest.raises(TableError, match="without a band"):
        recommend(ens, PLAYER, by="band")


def test_band_ranking_lands_in_the_band_more_often_than_score_ranking():
    """Over many players, the map ranked first by P(score in band) has its true (held-out) score in the band
    more often than the map ranked first by predicted score, which is the easiest map."""
    human, _ = planted_tables(n_players=120, n_maps=80, density=0.5, seed=7)
    h = human.frame
    hidden = h.sample(frac=1 / 3, random_state=0)
    ens = fit_recommender(h.drop(hidden.index), seeds=[0], fm_params=FAST)
    lo, hi = np.quantile(h.score, [0.4, 0.6])
    truth = hidden.set_index(["player_id", "map_id"])["score"]
    hits = {"band": 0, "score": 0}
    players = sorted(hidden.player_id.unique())[:60]
    for p in players:
        cands = hidden.loc[hidden.player_id == p, "map_id"]
        for by in hits:
            top = recommend(ens, p, top=1, band=(lo, hi), maps=cands, by=by).map_id.iloc[0]
            hits[by] += lo <= truth[(p, top)] <= hi
    assert hits["band"] > hits["score"] + 0.1 * len(players), hits


def test_unknown_player_and_map(setup):
    ens = setup[0]
    with pytest.raises(TableError, match="unknown player 'nobody'") as exc:
        recommend(ens, "nobody")
    assert "p0000" in exc.value.hint
    with pytest.raises(TableError, match="unknown map 'm0079'"):
        recommend(ens, PLAYER, maps=["m0079"])


def test_cold_start_status_and_fold_in(setup, tmp_path):
    ens, _, syn_new, rows = setup
    st = map_status(ens, ["m0001", "m0079", "brand-new"], syn_new)
    assert st.status.tolist() == ["known", "fold_in", "needs_simulation"]
    ens.save(tmp_path / "rec")
    loaded = Ensemble.load(tmp_path / "rec", device="cpu")
    fold_in(loaded, syn_new[syn_new.source == "K"])
    recs = recommend(loaded, PLAYER, maps=["m0079", "m0001"], include_played=True)
    assert set(recs.map_id) == {"m0079", "m0001"}
    # the folded-in map's predictions for all players track its planted truth
    truth = rows[rows.map_id == "m0079"]
    mean, _, _ = loaded.predict(truth[["player_id", "map_id"]].assign(source="human"))
    assert np.corrcoef(mean, truth.truth)[0, 1] > 0.7
    # the saved ensemble on disk is untouched by the in-memory fold-in
    assert "m0079" not in set(Ensemble.load(tmp_path / "rec", device="cpu").maps)


def test_missing_model_folder(tmp_path):
    with pytest.raises(PspError, match="no recommender model here"):
        Ensemble.load(tmp_path)
