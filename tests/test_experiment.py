"""Experiments: configurations use the right rows, synthetic rows help on N, outputs are complete, resumable."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from psp.experiment import PRED_COLUMNS, TUNED_FM, run_pairs, run_paper, training_rows
from psp.splits import pairs_split, paper_split
from psp.tables import planted_tables

FAST = dict(TUNED_FM, max_epochs=40, patience=5, device="cpu")


@pytest.fixture(scope="module")
def world():
    human, synthetic = planted_tables(n_players=200, n_maps=150, density=0.4, seed=2)
    split = paper_split(human, seed=0, holdout_maps=0.2, holdout_players=0.2)
    return human, synthetic.frame.drop(columns="truth"), split


@pytest.fixture(scope="module")
def paper_run(world, tmp_path_factory):
    _, synthetic, split = world
    out = tmp_path_factory.mktemp("fit")
    metrics = run_paper(split, synthetic, out, seeds=[0, 1], fm_params=FAST, progress=False)
    return out, metrics


def test_training_rows_per_config(world):
    _, synthetic, split = world
    none, kp = training_rows(split, synthetic, "none"), training_rows(split, synthetic, "KP")
    assert (none.source == "human").all() and len(none) == len(split.train)
    hold = set(zip(split.holdout_pairs.player_id, split.holdout_pairs.map_id))
    syn = kp[kp.source != "human"]
    assert set(syn.source) == {"K", "P"} and set(zip(syn.player_id, syn.map_id)) <= hold
    assert len(syn) == 2 * len(hold)  # every holdout pair has a K and a P row in the planted table
    # N's maps appear only through synthetic rows: no human score of a test map leaks into training
    assert not set(kp[kp.source == "human"].map_id) & set(split.test.map_id)


def test_paper_metrics_and_predictions(paper_run, world):
    out, metrics = paper_run
    _, _, split = world
    names = {"mean", "biases", "player_sim:K", "player_sim:P", "fm:none", "fm:K", "fm:P", "fm:KP"}
    on_disk = json.loads((out / "metrics.json").read_text())
    assert set(on_disk["configs"]) == names
    for m in on_disk["configs"].values():
        assert {"mse", "mse_se", "r", "n", "fit_seconds"} <= set(m) and m["n"] == len(split.test)
    c = metrics["configs"]
    # N's maps have no human rows in R: synthetic rows are what makes them predictable
    assert c["fm:KP"]["mse"] < 0.4 * c["fm:none"]["mse"]
    assert c["fm:K"]["mse"] < c["player_sim:K"]["mse"]  # the flag absorbs K's planted +0.1 offset
    pred = pd.read_csv(out / "predictions.csv")
    assert list(pred.columns) == PRED_COLUMNS
    assert len(pred) == len(split.test) * (4 + 4 * 2)  # 4 baselines once, 4 FM configs x 2 seeds
    assert sorted(pred[pred.model == "fm:KP"].seed.unique()) == [0, 1]
    assert (out / "runs" / "fm_KP" / "e16" / "s1" / "model.pt").exists()
    assert (out / "models" / "biases.pkl").exists()


def test_resume_skips_finished_runs(paper_run, world):
    out, metrics = paper_run
    _, synthetic, split = world
    run_json = out / "runs" / "fm_K" / "e16" / "s0" / "run.json"
    stamp = run_json.stat().st_mtime_ns
    again = run_paper(split, synthetic, out, configs=["none", "K"], seeds=[0, 1], fm_params=FAST, progress=False)
    assert run_json.stat().st_mtime_ns == stamp
    assert again["configs"]["fm:K"]["mse"] == pytest.approx(metrics["configs"]["fm:K"]["mse"])
    # different hyper-parameters: the fingerprint differs, so the run is redone
    run_paper(split, synthetic, out, configs=["K"], seeds=[0], fm_params=dict(FAST, max_epochs=3), progress=False)
    assert run_json.stat().st_mtime_ns != stamp


def test_sweep_and_pairs(world, tmp_path):
    human, synthetic, _ = world
    split = pairs_split(human, test_fraction=0.1, seed=0)
    m = run_pairs(split, None, tmp_path, embeds=(2, 8), main_embed=8, seeds=[0], fm_params=FAST, progress=False)
    assert set(m["configs"]) == {"mean", "biases", "fm"} and set(m["sweep"]["fm"]) == {"2", "8"}
    pred = pd.read_csv(tmp_path / "predictions.csv", dtype={"player_id": str, "map_id": str})
    pairs = {name: set(zip(g.player_id, g.map_id)) for name, g in pred.groupby("model")}
    assert pairs["mean"] == pairs["biases"] == pairs["fm"]  # same test pairs for every model
    assert m["configs"]["fm"]["mse"] < m["configs"]["biases"]["mse"] < m["configs"]["mean"]["mse"]
    assert np.isfinite(pred.y_pred).all()


def test_kp_takes_the_experts_k_rows_beside_their_p_rows(world):
    """KP as the paper builds it: the experts' P rows and the same experts' K rows; KP-own (the earlier
    variant) and P leave the experts' K rows out, K never takes reference rows."""
    _, synthetic, split = world
    maps = sorted(set(split.train.map_id) | set(split.test.map_id))[:6]
    experts = [(p, m) for p in ("x1", "x2") for m in maps]
    refs = pd.concat(
        [pd.DataFrame(experts, columns=["player_id", "map_id"]).assign(score=0.5, source=s) for s in ("P", "K")],
        ignore_index=True,
    )
    by = {c: training_rows(split, synthetic, c, references=refs) for c in ("K", "P", "KP", "KP-own")}
    ref_rows = lambda f, s: f[f.player_id.isin(["x1", "x2"]) & (f.source == s)]  # noqa: E731
    assert len(ref_rows(by["KP"], "K")) == len(ref_rows(by["KP"], "P")) == len(experts)
    assert len(ref_rows(by["KP-own"], "K")) == 0 and len(ref_rows(by["KP-own"], "P")) == len(experts)
    assert len(ref_rows(by["P"], "K")) == 0 and len(ref_rows(by["K"], "K")) == len(ref_rows(by["K"], "P")) == 0
    assert len(by["KP"]) == len(by["KP-own"]) + len(experts)


def test_within_group_r_by_hand():
    from psp.evaluation import within_group_r

    # map a: truth 1, 2, 3 / prediction 2, 2, 5 → deviations (-1, 0, 1), (-1, -1, 2); map b: one pair, left out
    got = within_group_r([1, 2, 3, 9], [2, 2, 5, 1], ["a", "a", "a", "b"])
    assert got["n"] == 3 and got["n_groups"] == 1
    assert got["r"] == pytest.approx(3 / np.sqrt(2 * 6))
    assert np.isnan(within_group_r([1, 2], [3, 3], ["a", "a"])["r"])  # a constant prediction


def test_run_maps_baselines_and_fms_on_the_same_held_out_maps(world, tmp_path):
    from psp.experiment import run_maps
    from psp.splits import maps_split

    human, synthetic, _ = world
    split = maps_split(human, test_fraction=0.2, seed=0)
    maps = sorted(human.frame.map_id.unique())
    truth = human.frame.groupby("map_id")["truth"].mean()
    features = pd.DataFrame(
        {"difficulty_hint": truth.reindex(maps).to_numpy(), "noise": np.arange(len(maps)) % 3},
        index=pd.Index(maps, name="map_id"),
    )
    agents = synthetic[synthetic.source == "K"].drop(
        columns=[c for c in synthetic.columns if c not in ("player_id", "map_id", "score", "source")]
    )
    agents = agents[agents.player_id.isin(sorted(agents.player_id.unique())[:8])]
    level = pd.Series(np.where(np.arange(len(maps)) % 2, "Hard", "Easy"), index=maps)
    m = run_maps(
        split,
        tmp_path,
        map_features=features,
        agents={"K-agents": agents},
        configs=("map_features", "K-agents", "K-agents+map_features"),
        difficulty=level,
        seeds=[0],
        fm_params=FAST,
        progress=False,
    )
    names = {"mean", "player_bias", "map_features", "fm:map_features", "fm:K-agents", "fm:K-agents+map_features"}
    assert set(m["configs"]) == names and set(m["within_map"]) == names
    pred = pd.read_csv(tmp_path / "predictions.csv", dtype={"player_id": str, "map_id": str})
    assert set(pred.map_id) == set(split.holdout_maps) and set(pred.model) == names
    pairs = {n: set(zip(g.player_id, g.map_id)) for n, g in pred.groupby("model")}
    assert len({frozenset(p) for p in pairs.values()}) == 1  # the same test pairs for every model
    c = m["configs"]
    assert c["map_features"]["mse"] < c["player_bias"]["mse"]  # the planted maps' difficulty is a feature
    assert c["fm:K-agents"]["mse"] < c["player_bias"]["mse"]  # the agents played the held-out maps
    assert set(m["by_difficulty"]) <= {"Easy", "Hard"} and all(set(v) == names for v in m["by_difficulty"].values())
    assert np.isnan(m["within_map"]["mean"]["within_map_r"])  # the mean ranks no one on a map
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["meta"]["model_features"]["fm:map_features"] == ["difficulty_hint", "noise"]
    assert on_disk["meta"]["model_features"]["fm:K-agents"] == []
