"""The leaderboard report section's numbers (issue 24, item 6) on predictions whose answers are known by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from leaderboard_fixtures import write_map

from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard
from psp.workspace import Workspace
from reports.describe import describe
from reports.inputs import load_inputs
from reports.leaderboard import leaderboard_answer, leaderboard_section
from reports.structure import structure


def _pred():
    """Two maps (m1 Easy, m2 Hard), two players each. 'mean' predicts 0.5 everywhere; 'map_features' knows each
    map's mean but not the players; 'fm:K-agents' is exact on m1 and off by ±0.1 on m2, two seeds that average to
    it; its embed 8 beats embed 4 (which is off everywhere)."""
    truth = {("a", "m1"): 0.9, ("b", "m1"): 0.7, ("a", "m2"): 0.4, ("b", "m2"): 0.2}
    rows = []
    for (p, m), t in truth.items():
        rows.append(dict(player_id=p, map_id=m, y_true=t, y_pred=0.5, model="mean", seed=0, embed=np.nan))
        rows.append(
            dict(
                player_id=p,
                map_id=m,
                y_true=t,
                y_pred=0.8 if m == "m1" else 0.3,
                model="map_features",
                seed=0,
                embed=np.nan,
            )
        )
        off = 0.0 if m == "m1" else (0.1 if p == "a" else -0.1)
        for seed, jitter in ((0, 0.05), (1, -0.05)):
            rows.append(
                dict(player_id=p, map_id=m, y_true=t, y_pred=t + off + jitter, model="fm:K-agents", seed=seed, embed=8)
            )
        rows.append(dict(player_id=p, map_id=m, y_true=t, y_pred=t + 0.3, model="fm:K-agents", seed=0, embed=4))
    return pd.DataFrame(rows)


def test_answer_by_hand():
    maps = pd.DataFrame({"map_id": ["m1", "m2"], "difficulty": ["Easy", "Hard"]})
    a = leaderboard_answer(_pred(), maps)
    m = a.models.set_index("model")
    assert list(m.index) == ["mean", "map_features", "fm:K-agents"]  # the house order of model names
    assert m.loc["mean", "mse"] == pytest.approx(np.mean([0.16, 0.04, 0.01, 0.09]))
    assert m.loc["map_features", "mse"] == pytest.approx(0.01)
    assert m.loc["fm:K-agents", "embed"] == 8 and m.loc["fm:K-agents", "seeds"] == 2
    assert m.loc["fm:K-agents", "mse"] == pytest.approx(np.mean([0, 0, 0.01, 0.01]))  # seeds averaged first
    # within-map: map_features predicts one value per map, so nothing to order -> NaN. The FM: demeaned truth
    # (+.1, −.1) on both maps, demeaned predictions (+.1, −.1) and (+.2, −.2): r = .06 / sqrt(.04 · .10)
    assert np.isnan(m.loc["map_features", "within_r"])
    assert m.loc["fm:K-agents", "within_r"] == pytest.approx(0.06 / np.sqrt(0.04 * 0.10))
    t = a.tests.set_index(["model", "baseline"])
    assert ("map_features", "mean") in t.index and ("mean", "map_features") not in t.index
    assert t.loc[("fm:K-agents", "map_features"), "mse_baseline"] == pytest.approx(0.01)
    d = a.per_difficulty.set_index(["difficulty", "model"])
    assert d.loc[("Easy", "fm:K-agents"), "mse"] == pytest.approx(0.0, abs=1e-12)
    assert d.loc[("Hard", "fm:K-agents"), "mse"] == pytest.approx(0.01)
    pm = a.per_map.set_index("map_id")
    assert pm.loc["m1", "observed"] == pytest.approx(0.8) and pm.loc["m2", "map_features"] == pytest.approx(0.3)
    assert pm.loc["m1", "difficulty"] == "Easy" and pm.loc["m1", "plays"] == 2
    keys = [b.key for b in leaderboard_section(a).blocks if hasattr(b, "key")]
    assert keys == ["leaderboard_models", "leaderboard_tests", "leaderboard_difficulty", "leaderboard_maps"]


def test_without_difficulties_says_so():
    a = leaderboard_answer(_pred(), None)
    assert a.per_difficulty is None and any("no difficulty" in n for n in a.notes)


def test_report_of_a_leaderboard_workspace_has_the_section(tmp_path):
    """A leaderboard workspace made by the ingest, a held-out-maps fit's predictions written by hand: psp's
    report (describe → structure) puts the leaderboard section first, with difficulties from maps.csv."""
    maps = tmp_path / "maps"
    for name, diff in (("alpha", "Hard"), ("beta", "Expert"), ("gamma", "Easy")):
        write_map(maps / name, {diff: 20})
    scores = tmp_path / "s.csv"
    scores.write_text(
        "player_id,map_id,score\n"
        + "".join(
            f"{p},{m},{0.5 + 0.1 * i - 0.05 * j}\n"
            for i, p in enumerate("abc")
            for j, m in enumerate(["alpha", "beta", "gamma"])
        )
    )
    ws = Workspace.at(ingest_leaderboard(LeaderboardRequest(scores, [maps], tmp_path / "ws")).workspace)
    human = pd.read_csv(ws.human_csv)
    test = human[human.map_id.isin(["beta", "gamma"])]
    rows = [
        test.assign(y_true=test.score, y_pred=test.score + off, model=model, seed=0, embed=np.nan)
        for model, off in (("mean", 0.2), ("player_bias", 0.1), ("map_features", 0.05))
    ]
    ws.fit_dir.mkdir()
    pd.concat(rows)[["player_id", "map_id", "y_true", "y_pred", "model", "seed", "embed"]].to_csv(
        ws.fit_dir / "predictions.csv", index=False
    )
    inp = load_inputs(ws.root)
    st = describe(inp, n_boot=10)
    assert st.leaderboard is not None
    assert list(st.leaderboard.per_difficulty["difficulty"].unique()) == ["Easy", "Expert"]
    report = structure(st, inp)
    assert report.sections[0].key == "leaderboard"


def test_the_headline_names_the_best_result_and_the_world_motion_panel_apart():
    from reports.leaderboard import _headline

    m = pd.DataFrame(
        {
            "model": ["map_features", "fm:K-agents", "fm:oracle-agents"],
            "mse": [0.02, 0.015, 0.01],
            "mse_se": [0.001, 0.001, 0.001],
            "within_r": [0.5, 0.6, 0.7],
            "maps": 9,
            "pairs": 40,
        }
    )
    text = _headline(m)
    assert "Lowest MSE: fm:K-agents (0.015" in text and "its within-map r is 0.600" in text
    assert "donor world's own motion model gives fm:oracle-agents 0.01" in text
    assert "own motion model" not in _headline(m.assign(mse=[0.02, 0.015, 0.03]))  # not lower: not said
