"""`psp fit` end to end on planted workspaces and tables; bad input exits 1 and writes nothing."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from psp.cli import main
from psp.tables import planted_tables

FAST = ["--epochs", "20", "--quiet"]


def make_workspace(root, seed=0, sources=("K", "P"), n_players=150, n_maps=100):
    """A workspace of planted tables: scores/human.csv and synthetic/<source>.csv for each of ``sources``."""
    human, synthetic = planted_tables(n_players=n_players, n_maps=n_maps, density=0.4, seed=seed)
    (root / "scores").mkdir(parents=True)
    (root / "synthetic").mkdir()
    human.frame.drop(columns="truth").to_csv(root / "scores" / "human.csv", index=False)
    s = synthetic.frame.drop(columns="truth")
    for src in sources:
        s[s.source == src].to_csv(root / "synthetic" / f"{src}.csv", index=False)
    return root


@pytest.fixture(scope="module")
def fitted_ws(tmp_path_factory):
    ws = make_workspace(tmp_path_factory.mktemp("ws") / "WS")
    rc = main(["fit", "--workspace", str(ws), "--seeds", "2", "--recommender-seeds", "2", *FAST])
    assert rc == 0
    return ws


def test_fit_workspace_outputs(fitted_ws, capsys):
    fit = fitted_ws / "fit"
    metrics = json.loads((fit / "metrics.json").read_text())
    assert set(metrics["configs"]) == {"mean", "biases", "player_sim:K", "player_sim:P",
                                       "fm:none", "fm:K", "fm:P", "fm:KP"}
    assert metrics["meta"]["split"] == "paper" and metrics["meta"]["preset"] == "tuned"
    pred = pd.read_csv(fit / "predictions.csv")
    assert list(pred.columns) == ["player_id", "map_id", "y_true", "y_pred", "model", "seed", "embed"]
    assert (fitted_ws / "splits" / "paper" / "split.json").exists()
    assert (fit / "recommender" / "model_1.pt").exists()
    assert metrics["configs"]["fm:KP"]["mse"] < metrics["configs"]["fm:none"]["mse"]


def test_fit_selected_configs_and_sweep(tmp_path):
    ws = make_workspace(tmp_path / "WS", sources=("K",))
    out = tmp_path / "out"
    rc = main(["fit", "--workspace", str(ws), "--synthetic", "K", "--seeds", "1", "--sweep", "--embed", "4",
               "--recommender-seeds", "0", "--out", str(out), *FAST])
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"fm:none", "fm:K", "player_sim:K"} <= set(metrics["configs"]) and "fm:P" not in metrics["configs"]
    assert set(metrics["sweep"]["fm:K"]) == {"1", "2", "4", "8", "16", "32", "64"}
    assert metrics["configs"]["fm:K"]["embed"] == 4


def test_fit_scores_pairs(tmp_path):
    human, _ = planted_tables(n_players=80, n_maps=50, density=0.4, seed=1)
    csv = tmp_path / "mine.csv"
    human.frame[["player_id", "map_id", "score"]].to_csv(csv, index=False)  # no source column: all human
    out = tmp_path / "out"
    rc = main(["fit", "--scores", str(csv), "--split", "pairs", "--test-fraction", "0.2", "--seeds", "1",
               "--recommender-seeds", "1", "--out", str(out), *FAST])
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["configs"]) == {"mean", "biases", "fm"}
    pred = pd.read_csv(out / "predictions.csv")
    assert pred.groupby("model").size().nunique() == 1 and (out / "split" / "test.csv").exists()


def test_bad_table_exits_1_and_writes_nothing(tmp_path, capsys):
    ws = make_workspace(tmp_path / "WS")
    f = pd.read_csv(ws / "scores" / "human.csv")
    f.loc[41, "score"] = 1.7
    f.to_csv(ws / "scores" / "human.csv", index=False)
    assert main(["fit", "--workspace", str(ws), *FAST]) == 1
    err = capsys.readouterr().err
    assert "human.csv: score: row 42 (line 43): score 1.7 outside [0, 1]" in err
    assert not (ws / "fit").exists() and not (ws / "splits").exists()


@pytest.mark.parametrize("argv, words", [
    (["--workspace", "{tmp}/nope"], "workspace folder not found"),
    (["--scores", "{tmp}/x.csv"], "--scores needs --out DIR"),
    (["--scores", "{tmp}/x.csv", "--out", "{tmp}/o"], "file not found"),
    ([], "give exactly one of --workspace WS or --scores FILE"),
])
def test_usage_errors(tmp_path, capsys, argv, words):
    assert main(["fit", *[a.format(tmp=tmp_path) for a in argv], *FAST]) == 1
    assert words in capsys.readouterr().err


def test_missing_synthetic_source(tmp_path, capsys):
    ws = make_workspace(tmp_path / "WS", sources=("K",))
    assert main(["fit", "--workspace", str(ws), "--synthetic", "P", *FAST]) == 1
    err = capsys.readouterr().err
    assert "missing synthetic table P" in err and "P.csv" in err
    assert not (ws / "fit").exists()


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["fit", "--help"])
    assert exc.value.code == 0 and "examples:" in capsys.readouterr().out


def test_unavailable_device_fails_before_writing(tmp_path, capsys, monkeypatch):
    import torch
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    ws = make_workspace(tmp_path / "WS")
    assert main(["fit", "--workspace", str(ws), "--device", "cuda", *FAST]) == 1
    assert "CUDA was requested but is not available" in capsys.readouterr().err
    assert not (ws / "splits").exists() and not (ws / "fit").exists()
