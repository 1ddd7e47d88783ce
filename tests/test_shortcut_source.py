"""The shortcut source (psp.sources.shortcut): each grid pair's row is the agent panel's K scores on its map read
at the pair's skill quantile, checked against a hand-computed linear quantile on a planted workspace; missing
inputs are refused naming the command to run; psp fit fits fm:shortcut beside fm:K; the report's Q3-by-rule
answer compares their MSE on N (a paired Wilcoxon against scipy)."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from test_cli_fit import make_workspace

from generator.errors import TableError, WorkspaceError
from psp.cli import main
from psp.generate import GenerateRequest, generate, grid_pairs
from psp.report_files import ranks_path
from psp.shortcut import AGENTS_COMMAND, RANKS_COMMAND
from psp.sources.registry import diagnostic, fit_configs, get
from psp.splits import paper_split, split_fingerprint, write_split
from psp.tables import load_scores
from psp.workspace import Workspace
from reports.selection_questions import _q4_shortcut

PAIR = ["player_id", "map_id"]
FAST = ["--iters", "6", "--seeds", "1", "--recommender-seeds", "0", "--quiet"]


def _read(path) -> pd.DataFrame:
    return pd.read_csv(path, dtype={"player_id": str, "map_id": str})


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    """A planted workspace with its paper split, K's own rows, an agent panel of 6 on every grid map but one (the
    ``dropped`` map), the main panel rows plus off-main rows (n_ref 0) the shortcut must not read, and two seeds
    of skill ranks for every grid pair."""
    ws = Workspace.at(make_workspace(tmp_path_factory.mktemp("short") / "WS", sources=("K",), n_players=120, n_maps=80))
    split = paper_split(load_scores(ws.human_csv).human, seed=0)
    write_split(split, ws.splits_dir / "paper")
    rng = np.random.default_rng(4)
    grid = grid_pairs(split, ("N", "R"))[PAIR]
    maps = sorted(grid["map_id"].unique())
    dropped = maps[0]
    panel = pd.DataFrame([(f"a{i}", m) for i in range(6) for m in maps[1:]], columns=PAIR)
    agents = [
        panel.assign(score=rng.uniform(0.2, 0.95, len(panel)), source="K", n_ref=n, exemplars="agent") for n in (5, 0)
    ]
    own = _read(ws.synthetic_csv("K")).assign(n_ref=5, exemplars="own")
    pd.concat([own, *agents], ignore_index=True).to_csv(ws.synthetic_csv("K"), index=False)
    ranks = pd.concat([grid.assign(seed=s, rank=rng.uniform(0, 1, len(grid)), n_exemplars=5) for s in (0, 1)])
    ws.synthetic_runs("K").mkdir(parents=True, exist_ok=True)
    ranks.to_csv(ranks_path(ws), index=False)
    return ws, split, grid, agents[0], ranks, dropped


def _linear_quantile(values, q: float) -> float:
    """The q-quantile by hand: linear between the order statistics at q·(n − 1)."""
    s = sorted(values)
    pos = q * (len(s) - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (pos - lo) * (s[hi] - s[lo])


def test_the_rows_are_the_panel_read_at_each_pairs_quantile(planted, capsys):
    ws, split, grid, agents, ranks, dropped = planted
    assert get("shortcut").csv(ws) == ws.synthetic_csv("shortcut") and "shortcut" in diagnostic()
    assert main(["generate", "--workspace", str(ws.root), "--synthetic", "shortcut", "--quiet"]) == 0
    out = capsys.readouterr()
    left = int((grid["map_id"] == dropped).sum())
    assert f"left out {left} pairs whose map has no agent rows" in out.err
    rows = _read(ws.synthetic_csv("shortcut"))
    assert list(rows.columns) == ["player_id", "map_id", "score", "source"] and set(rows["source"]) == {"shortcut"}
    assert len(rows) == len(grid) - left and dropped not in set(rows["map_id"])
    q = ranks.groupby(PAIR)["rank"].mean()
    by_map = agents.groupby("map_id")["score"].apply(list)  # the main panel rows only (n_ref 5)
    want = [_linear_quantile(by_map[m], q[(p, m)]) for p, m in zip(rows["player_id"], rows["map_id"])]
    assert np.allclose(rows["score"], want, rtol=0, atol=1e-12)
    meta = json.loads(ws.synthetic_meta("shortcut").read_text())
    assert meta["split"] == split_fingerprint(split) and meta["left_out"]["no_agent_rows"] == left


def test_missing_inputs_and_rollout_flags_are_refused(tmp_path, planted):
    ws0 = planted[0]
    ws = Workspace.at(tmp_path / "WS")
    (ws.root / "synthetic").mkdir(parents=True)
    (ws.root / "splits").mkdir()
    (ws.root / "scores").mkdir()
    for rel in ("scores/human.csv", "splits/paper"):
        src = ws0.root / rel
        if src.is_dir():
            (ws.root / rel).mkdir()
            for f in src.iterdir():
                (ws.root / rel / f.name).write_bytes(f.read_bytes())
        else:
            (ws.root / rel).write_bytes(src.read_bytes())
    with pytest.raises(WorkspaceError, match="skill quantile") as err:
        generate(ws, GenerateRequest(source="shortcut"))
    assert err.value.hint == RANKS_COMMAND
    ws.synthetic_runs("K").mkdir(parents=True)
    ranks_path(ws).write_bytes(ranks_path(ws0).read_bytes())
    with pytest.raises(WorkspaceError, match="agent panel's K rows") as err:
        generate(ws, GenerateRequest(source="shortcut"))
    assert err.value.hint == AGENTS_COMMAND
    own = _read(ws0.synthetic_csv("K"))
    own[own["exemplars"] == "own"].to_csv(ws.synthetic_csv("K"), index=False)
    with pytest.raises(WorkspaceError, match="K.csv has none") as err:
        generate(ws, GenerateRequest(source="shortcut"))
    assert err.value.hint == AGENTS_COMMAND
    with pytest.raises(TableError, match="--agents-per-map belongs to a rollout run"):
        generate(ws, GenerateRequest(source="shortcut", agents_per_map=8))
    assert not ws.synthetic_csv("shortcut").exists()


def test_the_fit_picks_it_up_beside_k(planted):
    ws = planted[0]
    if not ws.synthetic_csv("shortcut").exists():
        assert main(["generate", "--workspace", str(ws.root), "--synthetic", "shortcut", "--quiet"]) == 0
    assert fit_configs()["shortcut"].sources == ("shortcut",)
    out = ws.root / "fit-short"
    assert main(["fit", "--workspace", str(ws.root), "--synthetic", "K,shortcut", "--out", str(out), *FAST]) == 0
    pred = _read(out / "predictions.csv")
    assert {"fm:none", "fm:K", "fm:shortcut"} <= set(pred["model"])
    assert not np.allclose(
        pred.loc[pred["model"] == "fm:shortcut", "y_pred"], pred.loc[pred["model"] == "fm:none", "y_pred"]
    )
    assert "shortcut" in json.loads((out / "metrics.json").read_text())["meta"]["synthetic"]


def test_q3_rules_compares_fm_shortcut_with_fm_k_and_none_on_n():
    rng = np.random.default_rng(0)
    pairs = pd.DataFrame({"player_id": [f"p{i}" for i in range(30)], "map_id": [f"m{i % 6}" for i in range(30)]})
    y = rng.uniform(0.3, 0.9, len(pairs))
    noise = {"fm:shortcut": 0.05, "fm:K": 0.03, "fm:none": 0.1}
    pred = pd.concat(
        [
            pairs.assign(y_true=y, y_pred=y + rng.normal(0, s, len(y)), model=m, seed=seed, embed=8)
            for m, s in noise.items()
            for seed in (0, 1)
        ],
        ignore_index=True,
    )
    tbl, notes = _q4_shortcut(SimpleNamespace(predictions=pred, split=None))
    assert notes == [] and list(tbl["model"]) == ["fm:shortcut", "fm:K", "fm:none"]
    by = tbl.set_index("model")
    per = {m: g.groupby(PAIR)[["y_true", "y_pred"]].mean() for m, g in pred.groupby("model")}
    for m in noise:
        g = pred[pred["model"] == m]
        assert by.loc[m, "mse"] == pytest.approx(((g["y_true"] - g["y_pred"]) ** 2).mean())
    sq = {m: (f["y_pred"] - f["y_true"]) ** 2 for m, f in per.items()}
    for m in ("fm:K", "fm:none"):
        assert by.loc[m, "p"] == pytest.approx(
            stats.wilcoxon(sq[m] - sq["fm:shortcut"], method="approx", correction=False).pvalue
        )
    assert math.isnan(by.loc["fm:shortcut", "p"])
    none, notes = _q4_shortcut(SimpleNamespace(predictions=pred[pred["model"] != "fm:shortcut"], split=None))
    assert none is None and "psp generate --workspace WS --synthetic shortcut" in notes[0]
