"""The report's answers to the paper's four questions: statistics against scipy and hand computations,
questions.json, and graceful degradation when the generator's or the fit's tables are absent."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from scipy import stats

from reports import build
from reports import questions as Q
from reports.describe import describe
from reports.figures import synthetic
from reports.inputs import load_inputs
from reports.metrics import DegenerateWarning, gain_share, within_pearson_r
from reports.sample import write_sample_workspace
from reports.stats import paired_bootstrap_within_r

SMALL = dict(n_players=16, n_maps=12, embeds=(2, 4), seeds=(0, 1))
PAIR = ["player_id", "map_id"]


def _strict_json(path):
    def no_nan(token):
        raise AssertionError(f"questions.json holds {token}: not strict JSON")

    return json.loads(path.read_text(), parse_constant=no_nan)


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = write_sample_workspace(tmp_path_factory.mktemp("q") / "ws", seed=5, **SMALL)
    paths = build.write_report(root, n_boot=20, formats="html")
    return root, paths, load_inputs(root)


@pytest.fixture(scope="module")
def answers(ws):
    return describe(ws[2], n_boot=20, calibration_boot=300).questions


# --------------------------------------------------------------------------- statistics


def test_within_map_r_by_hand():
    # two maps where the hard map drags both scores down: pooled r is high, within each map the order flips
    f = pd.DataFrame(
        {
            "map_id": ["a", "a", "a", "b", "b", "b", "c"],
            "human": [0.9, 0.8, 0.7, 0.4, 0.3, 0.2, 0.5],
            "sim": [0.7, 0.8, 0.9, 0.2, 0.3, 0.4, 0.1],
        }
    )
    got = within_pearson_r(f["human"], f["sim"], f["map_id"])
    assert got.n == 6 and got.n_groups == 2  # map c has one pair: left out
    assert got.value == pytest.approx(-1.0)
    assert stats.pearsonr(f["human"][:6], f["sim"][:6])[0] > 0.8
    # random frame: demean by groupby-transform and let scipy correlate
    rng = np.random.default_rng(2)
    g = pd.DataFrame({"map_id": rng.integers(0, 15, 120).astype(str), "h": rng.normal(size=120)})
    g["s"] = 0.5 * g["h"] + rng.normal(size=120) + g["map_id"].astype(int) * 0.4
    big = g[g.groupby("map_id")["h"].transform("size") >= 2]
    hand = stats.pearsonr(
        big["h"] - big.groupby("map_id")["h"].transform("mean"), big["s"] - big.groupby("map_id")["s"].transform("mean")
    )[0]
    w = within_pearson_r(g["h"], g["s"], g["map_id"])
    assert w.value == pytest.approx(hand, abs=1e-12) and w.n == len(big)
    with pytest.warns(DegenerateWarning):
        assert math.isnan(within_pearson_r([1, 2], [1, 2], ["a", "b"]).value)


def test_paired_bootstrap_equals_a_plain_loop():
    rng = np.random.default_rng(0)
    n = 50
    maps = rng.integers(0, 10, n)
    t = rng.normal(size=n) + 0.3 * maps
    a, b = t + rng.normal(size=n), rng.normal(size=n) + 0.3 * maps
    got = paired_bootstrap_within_r(t, a, b, maps, n_boot=60, seed=7, chunk=16)  # chunks must not matter
    keep = pd.Series(maps).map(pd.Series(maps).value_counts()).to_numpy() >= 2
    t, a, b, maps = t[keep], a[keep], b[keep], maps[keep]
    draws = np.random.default_rng(7).integers(0, t.size, size=(60, t.size))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateWarning)
        d = np.array(
            [within_pearson_r(t[i], a[i], maps[i]).value - within_pearson_r(t[i], b[i], maps[i]).value for i in draws]
        )
    assert got.diff == pytest.approx(within_pearson_r(t, a, maps).value - within_pearson_r(t, b, maps).value)
    assert got.se == pytest.approx(d.std(ddof=1))
    assert (got.lo, got.hi) == pytest.approx(tuple(np.quantile(d, [0.025, 0.975])))
    assert got.p_one_sided == pytest.approx((1 + (d <= 0).sum()) / 61)
    assert got.diff > 0 and got.p_one_sided < 0.05  # A carries the personal signal, B does not
    again = paired_bootstrap_within_r(t, a, b, maps, n_boot=60, seed=7)
    assert again.se == pytest.approx(got.se)  # seeded


def test_gain_share_formula():
    assert gain_share(0.010, 0.008, 0.006) == pytest.approx(0.5)
    assert gain_share(0.010, 0.011, 0.006) == pytest.approx(-0.25)  # K hurts
    with pytest.warns(DegenerateWarning):
        assert math.isnan(gain_share(0.010, 0.008, math.nan))  # no oracle
    with pytest.warns(DegenerateWarning):
        assert math.isnan(gain_share(0.010, 0.008, 0.012))  # the oracle gains nothing


def test_variant_rows_read_missing_columns_as_main():
    k = pd.DataFrame(
        {
            "player_id": ["p", "p", "p", "e"],
            "map_id": ["m"] * 4,
            "score": [0.5, 0.6, 0.4, 0.9],
            "n_ref": [5, 0, 5, 5],
            "n_traj": [32, 32, 1, 32],
            "selection": ["best", "best", "argmax", "best"],
            "exemplars": ["own", "own", "own", "elite"],
        }
    )
    assert Q.main_rows(k)["score"].tolist() == [0.5]
    assert Q.variant_rows(k, n_ref=0)["score"].tolist() == [0.6]
    assert Q.variant_rows(k, selection="argmax", n_traj=None)["score"].tolist() == [0.4]
    assert Q.variant_rows(k, exemplars="elite")["player_id"].tolist() == ["e"]
    legacy = k[["player_id", "map_id", "score"]]
    assert len(Q.main_rows(legacy)) == 4 and len(Q.variant_rows(legacy, n_ref=0)) == 0


# --------------------------------------------------------------------------- the four answers on a sample


def test_q1_percentiles_match_scipy(ws, answers):
    root, _, inp = ws
    k = pd.read_csv(root / "synthetic" / "K.csv", dtype={"player_id": str, "map_id": str})
    elite = k[k["exemplars"] == "elite"]
    human = pd.read_csv(root / "scores" / "human.csv", dtype={"player_id": str, "map_id": str})
    per_map = answers.q1.tables["per_map"].set_index("map_id")
    assert set(per_map.index) == set(elite["map_id"]) == set(inp.split.test["map_id"])
    for _, row in elite.iterrows():
        want = stats.percentileofscore(human.loc[human["map_id"] == row["map_id"], "score"], row["score"], kind="mean")
        assert per_map.loc[row["map_id"], "percentile"] == pytest.approx(want)
    diff = pd.read_csv(root / "world" / "maps.csv", dtype={"map_id": str}).set_index("map_id")["difficulty"]
    by = answers.q1.tables["by_difficulty"].set_index("difficulty")
    med = per_map["percentile"].groupby(per_map.index.map(diff)).median()
    assert by["median_percentile"].to_dict() == pytest.approx(med.to_dict())
    assert list(by.index) == Q.order_difficulty(by.index)


def test_q2_selection_against_argmax_matches_scipy(ws, answers):
    root, _, inp = ws
    k = pd.read_csv(root / "synthetic" / "K.csv", dtype={"player_id": str, "map_id": str})
    n = inp.split.test[PAIR]
    own5 = k[(k["n_ref"] == 5) & (k["exemplars"] == "own")]
    arg = own5[own5["selection"] == "argmax"].merge(n, on=PAIR)
    b32 = own5[(own5["selection"] == "best") & (own5["n_traj"] == 32)].merge(n, on=PAIR)
    both = b32.merge(arg, on=PAIR, suffixes=("_b", "_a"))
    d = (both["score_b"] - both["score_a"]).to_numpy()
    tbl = answers.q2.tables["variants"].set_index("variant")
    assert list(tbl.index) == ["best of 1", "best of 4", "best of 16", "best of 32", "argmax"]
    assert (tbl["pairs"] == len(n)).all()  # the same pairs for every variant: N only
    assert tbl.loc["best of 32", "mean"] == pytest.approx(both["score_b"].mean())
    assert tbl.loc["argmax", "mean"] == pytest.approx(both["score_a"].mean())
    ref = stats.wilcoxon(d, method="exact" if len(d) <= 25 else "approx", correction=False)
    assert tbl.loc["best of 32", "p"] == pytest.approx(ref.pvalue, rel=1e-9)
    ranks = stats.rankdata(np.abs(d))
    rb = (ranks[d > 0].sum() - ranks[d < 0].sum()) / ranks.sum()
    assert tbl.loc["best of 32", "effect_rb"] == pytest.approx(rb)
    assert answers.q2.numbers["best32_vs_argmax"]["p"] == pytest.approx(ref.pvalue, rel=1e-9)
    assert tbl["p"].notna().sum() == 4 and math.isnan(tbl.loc["argmax", "p"])


def test_q3_within_map_r_equals_a_hand_computation(ws, answers):
    root, _, inp = ws
    k = pd.read_csv(root / "synthetic" / "K.csv", dtype={"player_id": str, "map_id": str})
    human = pd.read_csv(root / "scores" / "human.csv", dtype={"player_id": str, "map_id": str})
    nr = pd.concat([pd.read_csv(root / "splits" / "paper" / f, dtype=str)[PAIR] for f in ("test.csv", "train.csv")])
    tbl = answers.q3.tables["variants"].set_index("variant")
    for n_ref in (0, 1, 5):
        sim = k[(k["n_ref"] == n_ref) & (k["n_traj"] == 32) & (k["selection"] == "best") & (k["exemplars"] == "own")]
        f = sim.merge(human, on=PAIR, suffixes=("_s", "_h")).merge(nr, on=PAIR)
        f = f[f.groupby("map_id")["map_id"].transform("size") >= 2]
        hand = stats.pearsonr(
            f["score_h"] - f.groupby("map_id")["score_h"].transform("mean"),
            f["score_s"] - f.groupby("map_id")["score_s"].transform("mean"),
        )[0]
        row = tbl.loc[f"K N_ref={n_ref}"]
        assert row["within_r"] == pytest.approx(hand, abs=1e-10) and row["within_pairs"] == len(f)
        assert row["pooled_r"] == pytest.approx(stats.pearsonr(f["score_h"], f["score_s"])[0], abs=1e-10)
        assert answers.q3.numbers["within_r"][f"K N_ref={n_ref}"] == pytest.approx(hand, abs=1e-10)
    assert tbl.loc["oracle (diagnostic)", "diagnostic"]
    bd = answers.q3.numbers["bootstrap_nref5_vs_nref0"]
    assert bd["diff"] == pytest.approx(tbl.loc["K N_ref=5", "within_r"] - tbl.loc["K N_ref=0", "within_r"])
    assert bd["n_boot"] == 300 and 0 < bd["p_one_sided"] <= 1


def test_q4_models_tests_and_gain_share(ws, answers):
    root, _, inp = ws
    tbl = answers.q4.tables["models"].set_index("model")
    assert list(tbl.index) == [
        "fm:K",
        "fm:none",
        "player_sim:K",
        "biases",
        "mean",
        "fm:oracle (diagnostic)",
        "player_sim:oracle (diagnostic)",
    ]
    m = answers.q4.numbers["mse"]
    assert answers.q4.numbers["gain_share"] == pytest.approx(
        (m["fm:none"] - m["fm:K"]) / (m["fm:none"] - m["fm:oracle"])
    )
    assert m["fm:K"] == pytest.approx(tbl.loc["fm:K", "mse"])
    pred = inp.predictions

    def pair_pred(model, embed):
        sel = pred[(pred["model"] == model) & ((pred["embed"] == embed) if pd.notna(embed) else pred["embed"].isna())]
        return sel.groupby(PAIR, as_index=False)[["y_true", "y_pred"]].mean()

    k_cfg = tbl.loc["fm:K", "config"]
    a = pair_pred("fm:K", float(k_cfg.split("k=")[1]))
    b = pair_pred("mean", np.nan).merge(a, on=PAIR, suffixes=("", "_k"))
    d = (b["y_pred_k"] - b["y_true"]) ** 2 - (b["y_pred"] - b["y_true"]) ** 2
    ref = stats.wilcoxon(d, method="exact" if len(d) <= 25 else "approx", correction=False)
    assert tbl.loc["mean", "p"] == pytest.approx(ref.pvalue, rel=1e-9)
    assert tbl.loc["mean", "effect_rb"] < 0  # fm:K's errors are smaller than the Mean's
    assert math.isnan(tbl.loc["fm:K", "p"])
    assert set(answers.q4.plot["density"]) == set(tbl.index)


# --------------------------------------------------------------------------- questions.json and the report


def test_questions_json_has_the_answers(ws):
    root, paths, _ = ws
    assert paths["questions"] == paths["html"].parent / "questions.json"
    doc = _strict_json(paths["questions"])
    assert {"schema", "oracle_is_diagnostic", "q1", "q2", "q3", "q4"} <= set(doc)
    assert all(doc[q]["available"] and doc[q]["headline"] for q in ("q1", "q2", "q3", "q4"))
    assert {"median_percentile", "n_maps", "by_difficulty", "per_map"} <= set(doc["q1"])
    assert {"n_pairs", "variants", "best32_vs_argmax"} <= set(doc["q2"])
    assert {"p", "effect_rb", "diff", "n"} <= set(doc["q2"]["best32_vs_argmax"])
    assert {"pooled_r", "within_r", "variants", "bootstrap_nref5_vs_nref0"} <= set(doc["q3"])
    assert set(doc["q3"]["within_r"]) == {"K N_ref=0", "K N_ref=1", "K N_ref=5", "oracle"}
    assert {"mse", "gain_share", "models"} <= set(doc["q4"])
    assert isinstance(doc["q4"]["gain_share"], float) and doc["q4"]["gain_share_note"] is None
    assert doc["q4"]["models"][0]["p"] is None  # fm:K against itself: NaN stored as null
    html = paths["html"].read_text()
    for key in ("q1", "q2", "q3", "q4"):
        assert f'id="{key}"' in html
    for fig in ("percentiles", "selection", "calibration", "q4_density", "q4_errors"):
        assert f'data-key="{fig}"' in html
    assert "world-only diagnostic upper bound" in html and "within-map r" in html


def test_report_with_human_scores_only(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", fit=False, synthetic=False, **SMALL)
    (root / "splits" / "paper" / "split.json").unlink()
    paths = build.write_report(root, n_boot=20, formats="html")
    html = paths["html"].read_text()
    assert html.count("<img ") == 1  # the human score distribution only
    doc = _strict_json(paths["questions"])
    assert not any(doc[q]["available"] for q in ("q1", "q2", "q3", "q4"))
    assert all(doc[q]["notes"] for q in ("q1", "q2", "q3", "q4"))
    assert "no Robo-Saber K scores" in html and "No paper split" in html and "no fit predictions" in html
    (tmp_path / "bare" / "splits").mkdir(parents=True)  # a workspace holding nothing usable: still answered
    paths = build.write_report(tmp_path / "bare", formats="html")
    assert _strict_json(paths["questions"])["q1"]["available"] is False


def test_without_oracle_or_variant_rows(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", oracle=False, extras=False, **SMALL)
    st = describe(load_inputs(root), n_boot=20, calibration_boot=50)
    q = st.questions
    assert not q.q1.available and "elite" in q.q1.notes[0]
    assert not q.q2.available and "selection variants" in q.q2.notes[0]
    assert list(q.q3.tables["variants"]["variant"]) == ["K N_ref=5"]  # a 4-column K.csv is all main rows
    assert "bootstrap_nref5_vs_nref0" not in q.q3.numbers and any("oracle" in n for n in q.q3.notes)
    assert math.isnan(q.q4.numbers["gain_share"]) and "fm:oracle" in q.q4.numbers["gain_share_note"]
    assert "fm:oracle (diagnostic)" not in set(q.q4.tables["models"]["model"])
    assert st.reference == "player_sim:K"
    paths = build.write_report(root, n_boot=20, formats="html")
    doc = _strict_json(paths["questions"])
    assert doc["q4"]["gain_share"] is None and "undefined" in " ".join(doc["q4"]["notes"])


def test_oracle_is_never_the_reference(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", **SMALL)
    st = describe(load_inputs(root), n_boot=20, calibration_boot=50)
    cfg = st.configs.set_index("config")
    assert cfg.loc["player_sim:oracle", "mse"] < cfg.loc["player_sim:K", "mse"]  # the better one ...
    assert st.reference == "player_sim:K"  # ... is a diagnostic, not the reference
    assert "oracle (diagnostic)" in st.score_groups and "Robo-Saber K elite" in st.score_groups


def test_question_figures_are_labelled():
    rng = np.random.default_rng(0)
    tbl = pd.DataFrame(
        {
            "selection": ["best"] * 4 + ["argmax"],
            "n_traj": [1, 4, 16, 32, 1],
            "mean": [0.6, 0.62, 0.65, 0.66, 0.58],
            "se": [0.01] * 5,
        }
    )
    f = pd.DataFrame({"human": rng.uniform(0, 1, 40), "sim": rng.uniform(0, 1, 40)})
    f["human_w"], f["sim_w"] = f["human"] - 0.5, f["sim"] - 0.5
    for fig in (
        synthetic.ntraj_vs_argmax(tbl),
        synthetic.calibration_pairs({"K N_ref=5": f, "oracle": f}),
        synthetic.percentile_by_difficulty(
            pd.DataFrame(
                {"difficulty": ["Hard", "Easy"] * 5, "variant": "elite", "percentile": rng.uniform(0, 100, 10)}
            ),
            points=True,
        ),
    ):
        assert isinstance(fig, Figure)
        assert all(ax.get_xlabel() and ax.get_ylabel() for ax in fig.axes)
    ax = synthetic.ntraj_vs_argmax(tbl).axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "argmax (most likely chunk)",
        "best of N_traj (TorchSaber)",
    ]
