"""The report's Q5 (physics tracking), Q6 (does physics help PSP), Q3 by selection rule with the skill-quantile
shortcut, and Q3 style recognition: numbers against scipy and hand computations on a sample workspace with
P rows, skill-matched and agent rows, skill ranks, a P/KP sweep and a classifier answer; "not run" without them."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from generator.io import write_csv_atomic, write_json_atomic
from psp.report_files import plan_rows_path, ranks_path, style_path
from psp.workspace import Workspace
from reports import build
from reports.describe import describe
from reports.inputs import load_inputs
from reports.selection_questions import partial_within_r, shortcut_baseline

SMALL = dict(n_players=16, n_maps=12, embeds=(2, 4, 8), seeds=(0, 1, 2))
PAIR = ["player_id", "map_id"]
LEVEL_DROP = {"Easy": 0.01, "Normal": 0.03, "Hard": 0.08, "Expert": 0.15, "ExpertPlus": 0.2}


def _read(path) -> pd.DataFrame:
    return pd.read_csv(path, dtype={"player_id": str, "map_id": str})


def _add_physics(root, rng) -> None:
    """Expert K rows + P.csv tracked from them (paper plan), and the world's plays tracked as the control."""
    ws = Workspace.at(root)
    maps = _read(root / "world" / "maps.csv")
    split_maps = pd.concat([_read(root / "splits" / "paper" / f) for f in ("test.csv", "train.csv")])["map_id"].unique()
    experts = ["p0000", "p0001", "p0002"]
    grid = pd.DataFrame([(p, m) for p in experts for m in sorted(split_maps)], columns=PAIR)
    k = _read(ws.synthetic_csv("K"))
    ek = grid.assign(
        score=rng.uniform(0.6, 0.95, len(grid)),
        source="K",
        n_ref=5,
        n_traj=32,
        selection="best",
        exemplars="expert",
        seed=5,
    )
    write_csv_atomic(ws.synthetic_csv("K"), pd.concat([k, ek], ignore_index=True))
    level = grid["map_id"].map(maps.set_index("map_id")["difficulty"])
    drop = level.map(LEVEL_DROP).to_numpy() + rng.normal(0, 0.02, len(grid))
    good = rng.integers(40, 120, len(grid)).astype(float)
    p = ek.assign(
        score=ek["score"] - drop,
        source="P",
        origin="K",
        mode="paper",
        hand_cm=rng.uniform(1, 6, len(grid)),
        head_cm=rng.uniform(0.5, 2, len(grid)),
        blade_deg=rng.uniform(2, 9, len(grid)),
        saturated=rng.uniform(0, 0.1, len(grid)),
        effort=1.0,
        energy=2.0,
        orig_score=ek["score"] + 0.001,
        good_orig=good,
        good_kept=np.floor(good * rng.uniform(0.7, 1.0, len(grid))),
    )
    write_csv_atomic(ws.synthetic_csv("P"), p)
    ctrl = p.assign(origin="human", orig_score=rng.uniform(0.5, 0.9, len(grid))).drop(
        columns=["n_ref", "n_traj", "selection", "exemplars"]
    )
    ctrl["score"] = ctrl["orig_score"] - 0.01
    ws.synthetic_runs("P").mkdir(parents=True, exist_ok=True)
    write_csv_atomic(plan_rows_path(ws, "human", "paper"), ctrl)


def _add_rules(root, rng) -> None:
    """Skill-matched own rows (N_ref 0, 5), an agent panel on every held-out map, the pairs' skill ranks."""
    ws = Workspace.at(root)
    k = _read(ws.synthetic_csv("K"))
    human = _read(root / "scores" / "human.csv")
    own = k[(k["exemplars"] == "own") & (k["n_ref"] == 5) & (k["n_traj"] == 32) & (k["selection"] == "best")]
    pairs = own[PAIR].drop_duplicates().merge(human[PAIR + ["score"]], on=PAIR)
    rank = pairs.groupby("map_id")["score"].rank(pct=True).to_numpy()
    skill = [
        pairs.assign(
            score=np.clip(pairs["score"] + rng.normal(0, s, len(pairs)), 0, 1),
            source="K",
            n_ref=n,
            n_traj=32,
            selection="skill",
            exemplars="own",
            seed=5,
        )
        for n, s in ((5, 0.02), (0, 0.2))
    ]
    maps = pairs["map_id"].unique()
    agents = pd.DataFrame([(f"a{i}", m) for i in range(6) for m in maps], columns=PAIR)
    agents = agents.assign(
        score=rng.uniform(0.4, 0.95, len(agents)),
        source="K",
        n_ref=5,
        n_traj=32,
        selection="skill",
        exemplars="agent",
        seed=5,
    )
    write_csv_atomic(ws.synthetic_csv("K"), pd.concat([k, *skill, agents], ignore_index=True))
    ws.synthetic_runs("K").mkdir(parents=True, exist_ok=True)
    ranks = pairs[PAIR].assign(seed=5, rank=np.clip(rank + rng.normal(0, 0.1, len(pairs)), 0, 1), n_exemplars=5)
    write_csv_atomic(ranks_path(ws), ranks)


def _add_sweep(root, rng) -> None:
    """fm:P and fm:KP predictions at every embedding size and seed of the sample's fit."""
    pred = _read(root / "fit" / "predictions.csv")
    base = pred[pred["model"] == "fm:K"]
    extra = [
        base.assign(model=m, y_pred=base["y_true"] + rng.normal(0, s, len(base)))
        for m, s in (("fm:P", 0.05), ("fm:KP", 0.044))
    ]
    write_csv_atomic(root / "fit" / "predictions.csv", pd.concat([pred, *extra], ignore_index=True))


STYLE = {
    "players": 8,
    "chance": {str(k): k / 8 for k in range(1, 11)},
    "train_segments": 400,
    "config": {"steps": 10},
    "sets": [
        {
            "set": "real, held-out maps",
            "kind": "real",
            "segments": 90,
            "trajectories": 30,
            "topk": {str(k): min(1, 0.3 + 0.07 * k) for k in range(1, 11)},
            "topk_trajectory": {str(k): min(1, 0.4 + 0.06 * k) for k in range(1, 11)},
        },
        {
            "set": "K N_ref=0 (best)",
            "kind": "generated",
            "n_ref": 0,
            "selection": "best",
            "segments": 120,
            "trajectories": 40,
            "topk": {str(k): k / 8 for k in range(1, 11)},
            "topk_trajectory": {str(k): min(1, k / 8 + 0.025) for k in range(1, 11)},
        },
        {
            "set": "K N_ref=5 (best)",
            "kind": "generated",
            "n_ref": 5,
            "selection": "best",
            "segments": 120,
            "trajectories": 40,
            "topk": {str(k): min(1, 0.2 + k / 8) for k in range(1, 11)},
            "topk_trajectory": {str(k): min(1, 0.25 + k / 8) for k in range(1, 11)},
        },
    ],
}


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    from reports.sample import write_sample_workspace

    root = write_sample_workspace(tmp_path_factory.mktemp("q56") / "ws", seed=3, **SMALL)
    rng = np.random.default_rng(0)
    _add_physics(root, rng)
    _add_rules(root, rng)
    _add_sweep(root, rng)
    write_json_atomic(style_path(Workspace.at(root)), STYLE)
    inp = load_inputs(root)
    return root, inp, describe(inp, n_boot=20, calibration_boot=200).questions


def test_q5_percentiles_tests_and_good_cuts(full):
    root, inp, q = full
    p, human = _read(root / "synthetic" / "P.csv"), _read(root / "scores" / "human.csv")
    diff = _read(root / "world" / "maps.csv").set_index("map_id")["difficulty"]
    k = _read(root / "synthetic" / "K.csv")
    k = k[k["exemplars"] == "expert"][PAIR + ["score"]].rename(columns={"score": "k"})
    m = p.merge(k, on=PAIR)

    def pct(map_id, s):
        return stats.percentileofscore(human.loc[human["map_id"] == map_id, "score"], s, kind="mean")

    m["kp"] = [pct(a, b) for a, b in zip(m["map_id"], m["k"])]
    m["pp"] = [pct(a, b) for a, b in zip(m["map_id"], m["score"])]
    m = m[m["map_id"].isin(human["map_id"])]
    m["level"] = m["map_id"].map(diff)
    by = q.q5.tables["by_level"].set_index("difficulty")
    levels = ("Easy", "Normal", "Hard", "Expert", "ExpertPlus")
    assert list(by.index[:-1]) == [d for d in levels if d in set(m["level"])]
    for lv, g in m.groupby("level"):
        assert by.loc[lv, "K_median_pct"] == pytest.approx(g["kp"].median())
        assert by.loc[lv, "P_median_pct"] == pytest.approx(g["pp"].median())
        assert by.loc[lv, "good_cuts_kept"] == pytest.approx(g["good_kept"].sum() / g["good_orig"].sum())
        assert by.loc[lv, "hand_cm"] == pytest.approx(g["hand_cm"].mean())
    per = q.q5.tables["per_rollout"].merge(m, on=PAIR)
    assert per["k_pct"].to_numpy() == pytest.approx(per["kp"].to_numpy())
    assert per["p_pct"].to_numpy() == pytest.approx(per["pp"].to_numpy())
    d = (per["p_pct"] - per["k_pct"]).to_numpy()  # the answer's own percentiles: float ties as it sees them
    d = d[d != 0]
    ref = stats.wilcoxon(d, method="approx", correction=False)
    assert by.loc["all", "p"] == pytest.approx(ref.pvalue, rel=1e-6) and by.loc["all", "effect_rb"] < 0
    assert by.loc["all", "rollouts"] == len(m)
    assert "control_by_level" in q.q5.tables and q.q5.headline.startswith("Q5:")
    ctrl = q.q5.tables["control_by_level"].set_index("difficulty")
    assert ctrl.loc["all", "P_score"] < ctrl.loc["all", "world_score"]  # the control's original is the world play


def test_q6_sweep_and_tests(full):
    root, inp, q = full
    pred = inp.predictions
    tbl = q.q6.tables["sweep"]
    row = tbl[(tbl["model"] == "fm:KP") & (tbl["embed"] == 4)].iloc[0]
    per = [
        ((g["y_true"] - g["y_pred"]) ** 2).mean()
        for _, g in pred[(pred["model"] == "fm:KP") & (pred["embed"] == 4)].groupby("seed")
    ]
    assert row["mse"] == pytest.approx(np.mean(per))
    assert row["mse_se"] == pytest.approx(np.std(per, ddof=1) / math.sqrt(3))
    assert row["seeds"] == 3 and q.q6.numbers["embeds"] == [2, 4, 8]
    best = q.q6.tables["best"].set_index("model")
    tests = q.q6.tables["tests"].set_index("comparison")

    def pairs(model):
        e = best.loc[model, "embed"]
        return pred[(pred["model"] == model) & (pred["embed"] == e)].groupby(PAIR)[["y_true", "y_pred"]].mean()

    a, b = pairs("fm:KP"), pairs("fm:K")
    d = ((a["y_pred"] - a["y_true"]) ** 2 - (b["y_pred"] - b["y_true"]) ** 2).to_numpy()
    ref = stats.wilcoxon(d, method="exact" if len(d) <= 25 else "approx", correction=False)
    assert tests.loc["fm:KP vs fm:K", "p"] == pytest.approx(ref.pvalue, rel=1e-6)
    assert set(q.q6.numbers["best_mse"]) == {"fm:none", "fm:K", "fm:P", "fm:KP"}


def test_partial_within_r_by_hand():
    rng = np.random.default_rng(1)
    g = np.repeat(np.arange(10), 6)
    z = rng.normal(size=60)
    x = z + rng.normal(size=60) + g
    y = 0.5 * x + z + rng.normal(size=60) - g
    r, n, k, p = partial_within_r(y, x, z, g)
    D = np.eye(10)[g]  # map dummies: the same as removing map means
    X = np.c_[D, z]
    res = [v - X @ np.linalg.lstsq(X, v, rcond=None)[0] for v in (y, x)]
    assert r == pytest.approx(np.corrcoef(*res)[0, 1]) and (n, k) == (60, 10)
    t = r * math.sqrt((60 - 10 - 2) / (1 - r * r))
    assert p == pytest.approx(2 * stats.t.sf(abs(t), 48))
    base = shortcut_baseline(
        pd.DataFrame({"player_id": ["a", "a", "b"], "map_id": ["m", "m", "m"], "rank": [0.2, 0.4, 1.0]}),
        pd.DataFrame({"map_id": ["m"] * 3, "score": [0.5, 0.7, 0.9]}),
        pd.DataFrame({"player_id": ["a", "b"], "map_id": ["m", "m"]}),
    )
    assert base.set_index("player_id")["baseline"].to_dict() == pytest.approx({"a": 0.62, "b": 0.9})


def test_q3_rules_both_rules_and_shortcut(full):
    root, inp, q = full
    a = q.q3_rules
    calib = a.tables["calibration"]
    assert {"K N_ref=5 (paper: best of 32)", "K N_ref=5 (psp extra: skill-matched)"} <= set(calib["variant"])
    assert calib.loc[calib["rule"] == "skill", "extra"].all() and not calib.loc[calib["rule"] == "best", "extra"].any()
    assert set(a.tables["bootstrap"]["rule"]) == {"best", "skill"}
    sh = a.tables["shortcut"]
    assert sh["predictor"].iloc[0].startswith("skill quantile")
    # the baseline by hand on N ∪ R (N pairs each map with one player: no within-map r on N alone): agents'
    # scores on the map at the pair's rank
    k, human = _read(root / "synthetic" / "K.csv"), _read(root / "scores" / "human.csv")
    split = root / "splits" / "paper"
    grid = pd.concat([_read(split / "test.csv")[PAIR], _read(split / "train.csv")[PAIR]]).drop_duplicates()
    ranks = _read(ranks_path(Workspace.at(root)))
    ag = k[k["exemplars"] == "agent"]
    f = ranks.merge(grid, on=PAIR).merge(human[PAIR + ["score"]], on=PAIR)
    f = f[f["map_id"].isin(set(ag["map_id"]))]
    f["b"] = [np.quantile(ag.loc[ag["map_id"] == m, "score"], r) for m, r in zip(f["map_id"], f["rank"])]
    f = f[f.groupby("map_id")["map_id"].transform("size") >= 2]

    def dm(c):
        return f[c] - f.groupby("map_id")[c].transform("mean")

    assert sh["within_r"].iloc[0] == pytest.approx(np.corrcoef(dm("score"), dm("b"))[0, 1])
    assert sh["partial_within_r"].iloc[1:].notna().all()
    # the paper's rule first in Q3 itself, psp's rows marked as an extra
    names = list(q.q3.tables["variants"]["variant"])
    assert names.index("K N_ref=5") < names.index("K N_ref=5, skill-matched (psp extra)")
    assert "paper's rule" in q.q3.headline


def test_q3_style_reads_the_classifier_answer(full):
    _, _, q = full
    a = q.q3_style
    tbl = a.tables["topk"].set_index(["set", "k"])
    row = tbl.loc[("K N_ref=5 (best)", 5)]
    assert row["acc_trajectory"] == pytest.approx(0.25 + 5 / 8) and row["chance"] == pytest.approx(5 / 8)
    hits = int(round(row["acc_trajectory"] * 40))
    assert row["p_vs_chance"] == pytest.approx(stats.binomtest(hits, 40, 5 / 8, alternative="greater").pvalue)
    t = a.tables["nref_tests"].set_index("k")
    h0 = int(round((1 / 8 + 0.025) * 40))
    h5 = int(round((0.25 + 1 / 8) * 40))
    assert t.loc[1, "p_one_sided"] == pytest.approx(
        stats.fisher_exact([[h5, 40 - h5], [h0, 40 - h0]], alternative="greater")[1]
    )


def test_report_has_the_new_sections_and_strict_json(full, tmp_path):
    root, _, _ = full
    paths = build.write_report(root, n_boot=20, formats="html", out=tmp_path)
    doc = json.loads(paths["questions"].read_text(), parse_constant=lambda t: pytest.fail(f"{t} in JSON"))
    for key in ("q3_rules", "q3_style", "q5", "q6"):
        assert doc[key]["available"] and doc[key]["headline"], key
    assert {"by_level", "per_rollout", "control_by_level"} <= set(doc["q5"])
    html = paths["html"].read_text()
    for fig in ("q5_percentiles", "q5_tracking", "q6_sweep", "q3_rules", "q3_style", "q3_density", "q3_differences"):
        assert f'data-key="{fig}"' in html, fig


def test_not_run_notes_without_inputs(tmp_path):
    from reports.sample import write_sample_workspace

    root = write_sample_workspace(tmp_path / "ws", seed=1, n_players=12, n_maps=10, embeds=(2,), seeds=(0,))
    q = describe(load_inputs(root), n_boot=20, calibration_boot=20).questions
    assert not q.q5.available and q.q5.notes[0].startswith("not run: psp generate")
    assert not q.q6.available and any("not run: psp fit" in n for n in q.q6.notes)
    assert not q.q3_style.available and q.q3_style.notes[0].startswith("not run: psp report")
    assert any("--skill-ranks" in n for n in q.q3_rules.notes)
    assert any("--selection best,skill" in n for n in q.q3_rules.notes)


def test_q5_finds_the_k_rows_kept_when_a_control_plan_replaced_p_csv(full, tmp_path):
    import shutil

    root = shutil.copytree(full[0], tmp_path / "ws")
    ws = Workspace.at(root)
    p = _read(ws.synthetic_csv("P"))
    write_csv_atomic(plan_rows_path(ws, "K", "paper"), p)
    write_csv_atomic(ws.synthetic_csv("P"), _read(plan_rows_path(ws, "human", "paper")))  # the latest plan: human
    q5 = describe(load_inputs(root), n_boot=20, calibration_boot=20).questions.q5
    by, before = q5.tables["by_level"], full[2].q5.tables["by_level"]
    pd.testing.assert_frame_equal(by, before)
    assert "control_by_level" in q5.tables


def test_q4_per_rule_reads_another_rules_fit(full, tmp_path):
    import shutil

    root = shutil.copytree(full[0], tmp_path / "ws")
    shutil.copytree(root / "fit", root / "fit-skill")  # a fit of the skill rows, beside the main one
    q = describe(load_inputs(root), n_boot=20, calibration_boot=20).questions
    tbl = q.q3_rules.tables["q4_by_rule"].set_index("rule")
    assert list(tbl.index) == ["skill"] and tbl.loc["skill", "label"] == "psp extra: skill-matched"
    assert tbl.loc["skill", "mse_fm_K"] == pytest.approx(q.q6.numbers["best_mse"]["fm:K"])
    assert tbl.loc["skill", "mse_fm_none"] == pytest.approx(q.q6.numbers["best_mse"]["fm:none"])
