"""Synthetic tables with generator variants side by side: which rows count as the source's predictions, the
oracle diagnostic in `psp fit`, and `--n-ref`."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from test_cli_fit import make_workspace

from generator.errors import TableError
from psp.cli import main
from psp.sources.oracle import ORACLE
from psp.tables import load_scores, load_synthetic, select_synthetic, synthetic_meta

FAST = ["--iters", "6", "--seeds", "1", "--quiet"]
# (n_ref, n_traj, selection, exemplars) -> offset added to the planted K score; only (5, 32, best, own) is K's
# prediction, every other variant is far off so that a wrong choice or an average shows in the numbers
VARIANTS = {
    (5, 32, "best", "own"): 0.0,
    (5, 16, "best", "own"): -0.3,
    (1, 32, "best", "own"): -0.2,
    (0, 32, "best", "own"): -0.4,
    (5, 1, "argmax", "own"): -0.5,
    (5, 32, "best", "elite"): +0.3,
}


def variant_frame(k: pd.DataFrame) -> pd.DataFrame:
    """Every variant of every K row, in the generator's K.csv layout."""
    out = []
    for (n_ref, n_traj, sel, ex), off in VARIANTS.items():
        out.append(
            k.assign(
                score=np.clip(k["score"] + off, 0, 1), n_ref=n_ref, n_traj=n_traj, selection=sel, exemplars=ex, seed=0
            )
        )
    return pd.concat(out, ignore_index=True)


def tiny() -> pd.DataFrame:
    base = pd.DataFrame({"player_id": ["p1", "p2"], "map_id": ["m1", "m1"], "score": [0.5, 0.6], "source": "K"})
    return variant_frame(base)


def test_select_keeps_exactly_the_prediction_rows():
    got = select_synthetic(tiny())
    assert len(got) == 2
    variants = got[["n_ref", "n_traj", "selection", "exemplars"]].drop_duplicates().values.tolist()
    assert variants == [[5, 32, "best", "own"]]
    assert got["score"].tolist() == [0.5, 0.6]
    one = select_synthetic(tiny(), n_ref=1)
    assert one["score"].round(6).tolist() == [0.3, 0.4] and set(one["n_traj"]) == {32}


def test_largest_n_traj_present_is_taken():
    frame = tiny()
    frame = frame[~((frame.n_traj == 32) & (frame.n_ref == 5))]  # now 16 is the largest at n_ref 5
    got = select_synthetic(frame)
    assert set(got["n_traj"]) == {16} and got["score"].round(6).tolist() == [0.2, 0.3]


def test_old_tables_pass_through():
    old = tiny()[["player_id", "map_id", "score", "source"]]
    assert select_synthetic(old).equals(old.reset_index(drop=True))


def test_missing_n_ref_names_the_field_and_values(tmp_path):
    path = tmp_path / "K.csv"
    tiny().to_csv(path, index=False)
    with pytest.raises(TableError) as exc:
        load_synthetic(path, "K", n_ref=3)
    assert exc.value.field == "n_ref" and exc.value.file == str(path)
    assert "no rows with n_ref 3; n_ref values present: 0, 1, 5" in exc.value.message()


def test_variants_are_not_averaged(tmp_path):
    path = tmp_path / "K.csv"
    frame = tiny()
    # a second seed of the chosen variant is a repeat: averaged with the first, and nothing else
    extra = frame[(frame.n_ref == 5) & (frame.n_traj == 32) & (frame.exemplars == "own")].assign(
        seed=1, score=[0.7, 0.8]
    )
    pd.concat([frame, extra]).to_csv(path, index=False)
    with pytest.warns(UserWarning, match="averaged 4 repeated rows into 2"):
        table = load_synthetic(path, "K")
    assert table.frame.sort_values("player_id")["score"].round(6).tolist() == [0.6, 0.7]
    assert synthetic_meta(table) == {"rows": 2, "n_ref": 5, "n_traj": 32, "selection": "best"}


def test_skill_rows_are_the_predictions_where_present(tmp_path):
    path = tmp_path / "K.csv"
    frame = tiny()
    best = frame[(frame.n_ref == 5) & (frame.n_traj == 32) & (frame.exemplars == "own") & (frame.selection == "best")]
    skill = best.assign(selection="skill", score=[0.11, 0.22])
    pd.concat([frame, skill]).to_csv(path, index=False)
    table = load_synthetic(path, "K")
    assert sorted(table.frame["score"].round(6)) == [0.11, 0.22]
    assert synthetic_meta(table)["selection"] == "skill"
    forced = load_synthetic(path, "K", selection="best")
    assert sorted(forced.frame["score"].round(6)) == sorted(best["score"].round(6))
    frame.to_csv(path, index=False)  # no skill rows: best-of-n, or a clear error when named
    assert synthetic_meta(load_synthetic(path, "K"))["selection"] == "best"
    with pytest.raises(TableError) as exc:
        load_synthetic(path, "K", selection="skill")
    assert exc.value.field == "selection" and "no rows with selection 'skill'" in exc.value.message()


def test_oracle_rejected_in_human_tables_and_other_sources_in_oracle_csv(tmp_path):
    human = tmp_path / "human.csv"
    pd.DataFrame(
        {"player_id": ["p1", "p2"], "map_id": ["m1", "m1"], "score": [0.5, 0.6], "source": ["human", ORACLE]}
    ).to_csv(human, index=False)
    with pytest.raises(TableError) as exc:
        load_scores(human)
    assert exc.value.field == "source"
    assert "row 2 (line 3): unknown source 'oracle'; allowed: human, K, P" in str(exc.value)
    with pytest.raises(TableError) as exc:
        load_synthetic(human, ORACLE)
    assert "unknown source 'human'; allowed: oracle" in str(exc.value)


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = make_workspace(tmp_path_factory.mktemp("ws") / "WS", sources=("K",))
    k = pd.read_csv(root / "synthetic" / "K.csv", dtype={"player_id": str, "map_id": str})
    variant_frame(k).to_csv(root / "synthetic" / "K.csv", index=False)
    # the oracle: two seeds per pair (averaged), far from K so a mix-up shows
    h = pd.read_csv(root / "scores" / "human.csv", dtype={"player_id": str, "map_id": str})
    o = pd.concat(
        [h.assign(source=ORACLE, seed=s, score=np.clip(h["score"] + d, 0, 1)) for s, d in ((0, 0.01), (1, 0.03))],
        ignore_index=True,
    )
    o[["player_id", "map_id", "score", "source", "seed"]].to_csv(root / "synthetic" / "oracle.csv", index=False)
    return root, k, h


@pytest.fixture(scope="module")
def fitted(ws):
    root, _, _ = ws
    with pytest.warns(UserWarning, match="oracle.csv: averaged"):
        assert (
            main(["fit", "--workspace", str(root), "--synthetic", "K,oracle", "--recommender-seeds", "1", *FAST]) == 0
        )
    return root


def _player_sim(fit_dir, name) -> pd.DataFrame:
    pred = pd.read_csv(fit_dir / "predictions.csv", dtype={"player_id": str, "map_id": str})
    return pred[pred.model == name][["player_id", "map_id", "y_pred"]]


def test_fit_k_and_oracle_in_one_run(ws, fitted):
    _, k, h = ws
    metrics = json.loads((fitted / "fit" / "metrics.json").read_text())
    assert set(metrics["configs"]) == {
        "fm:none",
        "fm:K",
        "fm:oracle",
        "player_sim:K",
        "player_sim:oracle",
        "biases",
        "mean",
    }
    assert metrics["meta"]["synthetic"] == {
        "K": {"rows": len(k), "n_ref": 5, "n_traj": 32, "selection": "best"},
        "oracle": {"rows": len(h), "n_ref": None, "n_traj": None, "selection": None},
    }
    # Player Sim K predicts exactly the n_ref-5 / n_traj-32 / best / own scores (no other variant, no average)
    ps = _player_sim(fitted / "fit", "player_sim:K").merge(k, on=["player_id", "map_id"], how="left")
    assert len(ps) == metrics["configs"]["player_sim:K"]["n"] > 0
    np.testing.assert_allclose(ps["y_pred"], ps["score"], atol=1e-9)
    po = _player_sim(fitted / "fit", "player_sim:oracle").merge(h, on=["player_id", "map_id"], how="left")
    np.testing.assert_allclose(
        po["y_pred"], np.clip(po["score"] + 0.01, 0, 1) / 2 + np.clip(po["score"] + 0.03, 0, 1) / 2, atol=1e-9
    )
    # the recommender learns from predictions only: no oracle flag in its FM
    from psp.recommend import Ensemble

    ens = Ensemble.load(fitted / "fit" / "recommender")
    assert list(ens.models[0].sources_) == ["human", "K", "P"]


def test_n_ref_1_uses_those_rows(ws, tmp_path):
    root, k, _ = ws
    out = tmp_path / "out"
    assert (
        main(
            [
                "fit",
                "--workspace",
                str(root),
                "--synthetic",
                "K",
                "--n-ref",
                "1",
                "--recommender-seeds",
                "0",
                "--out",
                str(out),
                *FAST,
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["configs"]) == {"fm:none", "fm:K", "player_sim:K", "biases", "mean"}
    assert metrics["meta"]["synthetic"] == {"K": {"rows": len(k), "n_ref": 1, "n_traj": 32, "selection": "best"}}
    ps = _player_sim(out, "player_sim:K").merge(k, on=["player_id", "map_id"], how="left")
    np.testing.assert_allclose(ps["y_pred"], np.clip(ps["score"] - 0.2, 0, 1), atol=1e-9)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--synthetic", "Koracle"], "configuration 'Koracle' combines oracle with other sources"),
        (["--synthetic", "K,bogus"], "unknown configuration 'bogus'; expected some of K,P,KP,oracle"),
        (["--synthetic", "K", "--n-ref", "3"], "K.csv: n_ref: no rows with n_ref 3; n_ref values present: 0, 1, 5"),
        (["--synthetic", "P"], "missing synthetic table P"),
        (["--synthetic", "oracle", "--split", "pairs"], "the oracle diagnostic is compared only in the paper protocol"),
    ],
)
def test_errors_exit_1_and_write_nothing(ws, tmp_path, capsys, argv, words):
    root, _, _ = ws
    out = tmp_path / "out"
    assert main(["fit", "--workspace", str(root), *argv, "--out", str(out), *FAST]) == 1
    assert words in capsys.readouterr().err
    assert not out.exists()


def test_human_table_with_oracle_rows_exits_1(tmp_path, capsys):
    root = make_workspace(tmp_path / "WS", sources=("K",))
    h = pd.read_csv(root / "scores" / "human.csv")
    h.loc[4, "source"] = ORACLE
    h.to_csv(root / "scores" / "human.csv", index=False)
    assert main(["fit", "--workspace", str(root), *FAST]) == 1
    assert "human.csv: source: row 5 (line 6): unknown source 'oracle'" in capsys.readouterr().err
    assert not (root / "fit").exists()


def test_help_examples(capsys):
    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    out = capsys.readouterr().out
    for example in ("psp fit --workspace WS --synthetic K ", "--synthetic K,oracle", "--n-ref 1"):
        assert example in out
