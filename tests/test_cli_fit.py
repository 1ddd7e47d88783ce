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
    assert set(metrics["configs"]) == {
        "mean",
        "biases",
        "player_sim:K",
        "player_sim:P",
        "fm:none",
        "fm:K",
        "fm:P",
        "fm:KP",
    }
    assert metrics["meta"]["split"] == "paper" and metrics["meta"]["preset"] == "tuned"
    pred = pd.read_csv(fit / "predictions.csv")
    assert list(pred.columns) == ["player_id", "map_id", "y_true", "y_pred", "model", "seed", "embed"]
    assert (fitted_ws / "splits" / "paper" / "split.json").exists()
    assert (fit / "recommender" / "model_1.pt").exists()
    assert metrics["configs"]["fm:KP"]["mse"] < metrics["configs"]["fm:none"]["mse"]


def test_fit_selected_configs_and_sweep(tmp_path):
    ws = make_workspace(tmp_path / "WS", sources=("K",))
    out = tmp_path / "out"
    rc = main(
        [
            "fit",
            "--workspace",
            str(ws),
            "--synthetic",
            "K",
            "--seeds",
            "1",
            "--sweep",
            "--embed",
            "4",
            "--recommender-seeds",
            "0",
            "--out",
            str(out),
            *FAST,
        ]
    )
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
    rc = main(
        [
            "fit",
            "--scores",
            str(csv),
            "--split",
            "pairs",
            "--test-fraction",
            "0.2",
            "--seeds",
            "1",
            "--recommender-seeds",
            "1",
            "--out",
            str(out),
            *FAST,
        ]
    )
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


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--workspace", "{tmp}/nope"], "workspace folder not found"),
        (["--scores", "{tmp}/x.csv"], "--scores needs --out DIR"),
        (["--scores", "{tmp}/x.csv", "--out", "{tmp}/o"], "file not found"),
        ([], "give exactly one of --workspace WS or --scores FILE"),
    ],
)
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


def test_cli_builds_one_request_and_makes_one_library_call(tmp_path, monkeypatch, capsys):
    import psp.cli.fit as cli_fit
    from psp.fitting import FitRequest, FitResult

    seen = []

    def fake_fit(request):
        seen.append(request)
        return FitResult(
            {"configs": {"mean": dict(mse=0.1, mse_se=0.01, r=None, n=3, fit_seconds=0.0)}},
            "pairs",
            9,
            3,
            tmp_path,
            notes=("note: hello",),
        )

    monkeypatch.setattr(cli_fit, "fit", fake_fit)
    assert (
        main(
            [
                "fit",
                "--scores",
                str(tmp_path / "x.csv"),
                "--out",
                str(tmp_path / "o"),
                "--seeds",
                "2",
                "--split",
                "maps",
                "--test-fraction",
                "0.3",
                "--quiet",
            ]
        )
        == 0
    )
    (req,) = seen
    assert isinstance(req, FitRequest) and req.seeds == 2 and req.split == "maps" and req.test_fraction == 0.3
    assert req.recommender_seeds is None and req.workspace is None and req.quiet
    with pytest.raises(Exception):
        req.seeds = 3  # frozen
    out = capsys.readouterr()
    assert "note: hello" in out.err and "split pairs: 9 training pairs, 3 test pairs" in out.out


def test_leaderboard_scale_defaults(tmp_path, monkeypatch, capsys):
    """From LEADERBOARD_ROWS training rows on: one seed, no recommender by default, and the Bayesian FM runs
    one chain of LEADERBOARD_SWEEPS sweeps (or --iters) with no pilot chain choosing; asked for, the
    recommender's FM has the same settings. Below it the FM's settings are BAYES_FM's, unchanged."""
    import psp.fitting as fitting
    from psp.experiment import BAYES_FM
    from psp.recommend import Ensemble

    assert fitting._scale_defaults(fitting.FitRequest(), fitting.LEADERBOARD_ROWS - 1)[:2] == (5, 3)
    assert fitting._scale_defaults(fitting.FitRequest(seeds=2), fitting.LEADERBOARD_ROWS)[:2] == (2, 0)
    human, _ = planted_tables(n_players=120, n_maps=60, density=0.4, seed=3)
    csv = tmp_path / "t.csv"
    human.frame[["player_id", "map_id", "score"]].to_csv(csv, index=False)
    args = ["fit", "--scores", str(csv), "--embed", "4", "--seeds", "1", "--recommender-seeds", "0", "--quiet"]
    monkeypatch.setattr(fitting, "LEADERBOARD_SWEEPS", 23)  # a count no pilot chain would pick by chance
    assert main([*args, "--out", str(tmp_path / "small")]) == 0  # 2 k training rows: below the scale
    m = json.loads((tmp_path / "small" / "metrics.json").read_text())
    assert m["meta"]["fm_params"] == {k: v for k, v in BAYES_FM.items() if k != "embed_dim"}
    assert "scale" not in m["meta"]
    assert m["configs"]["fm"]["n_epochs"] != [23]
    monkeypatch.setattr(fitting, "LEADERBOARD_ROWS", 1000)
    args = args[:-5] + ["--quiet", "--out"]  # the scale's own defaults for --seeds and --recommender-seeds
    assert main([*args, str(tmp_path / "plain")]) == 0
    m = json.loads((tmp_path / "plain" / "metrics.json").read_text())
    assert m["meta"]["seeds"] == [0] and m["meta"]["scale"]["seeds"] == "default 1"
    params = m["meta"]["fm_params"]
    assert params["max_samples"] == 23 - 23 // 5 and params["tune_fraction"] is None  # every post-burn-in state
    assert params["n_iter"] == 23 and m["configs"]["fm"]["n_epochs"] == [23]
    err = capsys.readouterr().err
    assert not (tmp_path / "plain" / "recommender").exists() and "leaderboard scale" in err and "23 sweeps" in err
    out = tmp_path / "out"
    assert main([*args, str(out), "--recommender-seeds", "1", "--iters", "30"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["configs"]["fm"]["n_epochs"] == [30]
    ens = Ensemble.load(out / "recommender")
    assert len(ens.models) == 1 and ens.models[0].tune_fraction is None and ens.models[0].n_epochs_ == 30
    assert ens.models[0].n_samples_ == 30 - 30 // 5  # every post-burn-in state


def test_fit_scores_maps_split(tmp_path):
    human, _ = planted_tables(n_players=80, n_maps=40, density=0.5, seed=1)
    csv = tmp_path / "mine.csv"
    human.frame[["player_id", "map_id", "score"]].to_csv(csv, index=False)
    out = tmp_path / "out"
    assert (
        main(
            [
                "fit",
                "--scores",
                str(csv),
                "--split",
                "maps",
                "--seeds",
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
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["configs"]) == {"mean", "player_bias", "fm"} and m["meta"]["split"] == "maps"
    test = pd.read_csv(out / "split" / "test.csv", dtype=str)
    assert test["map_id"].nunique() == 8 and not set(test["map_id"]) & set(
        pd.read_csv(out / "split" / "train.csv", dtype=str)["map_id"]
    )
    assert set(m["within_map"]) == {"mean", "player_bias", "fm"}


def _leaderboard_ws(root, n_maps=16):
    """A planted workspace whose maps are real map folders (varying note counts) listed in world/maps.csv,
    and whose K.csv holds agent rows of a 6-player panel on every map."""
    from leaderboard_fixtures import write_map

    ws = make_workspace(root, sources=("K",), n_players=70, n_maps=n_maps)
    levels = ["Easy", "Hard"]
    maps = sorted(pd.read_csv(ws / "scores" / "human.csv", dtype=str)["map_id"].unique())
    rows = []
    for i, m in enumerate(maps):
        write_map(ws / "world" / "maps" / m, {levels[i % 2]: 16 + 4 * i})
        rows.append(dict(map_id=m, folder=m, difficulty=levels[i % 2], characteristic="Standard"))
    pd.DataFrame(rows).to_csv(ws / "world" / "maps.csv", index=False)
    k = pd.read_csv(ws / "synthetic" / "K.csv", dtype={"player_id": str, "map_id": str})
    agents = k[k.player_id.isin(sorted(k.player_id.unique())[:6])].assign(exemplars="agent")
    agents["player_id"] = "agent-" + agents["player_id"]
    pd.concat([k.assign(exemplars="own"), agents]).to_csv(ws / "synthetic" / "K.csv", index=False)
    return ws


def test_fit_workspace_maps_split_names_every_model(tmp_path, capsys):
    ws = _leaderboard_ws(tmp_path / "WS")
    out = tmp_path / "out"
    assert (
        main(
            [
                "fit",
                "--workspace",
                str(ws),
                "--split",
                "maps",
                "--seeds",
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
    names = {"mean", "player_bias", "map_features", "fm:map_features", "fm:K-agents", "fm:K-agents+map_features"}
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["configs"]) == names and set(m["by_difficulty"]) <= {"Easy", "Hard"}
    assert set(pd.read_csv(out / "predictions.csv")["model"]) == names
    assert "within r" in capsys.readouterr().out
    assert (
        main(
            ["fit", "--workspace", str(ws), "--split", "maps", "--synthetic", "K", "--out", str(tmp_path / "o2"), *FAST]
        )
        == 1
    )
    assert "unknown configuration 'K'" in capsys.readouterr().err and not (tmp_path / "o2").exists()
