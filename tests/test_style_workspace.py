"""psp report's model analyses end to end on a mini world with a micro player model: the skill ranks (the shortcut
baseline's quantiles) and the oracle player classifier on real and generated segments."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from conftest import copy_world, train_micro

from psp.cli import main
from psp.report_files import ranks_path, style_path
from psp.workspace import Workspace


@pytest.mark.slow
def test_skill_ranks_and_style_recognition_on_a_trained_workspace(mini_world, tmp_path, capsys):
    root = copy_world(mini_world, tmp_path / "ws")
    train_micro(root)
    assert (
        main(
            [
                "generate",
                "--workspace",
                str(root),
                "--synthetic",
                "K",
                "--n-ref",
                "0,5",
                "--n-traj",
                "32",
                "--selection",
                "best,skill",
                "--preset",
                "micro",
                "--max-jobs",
                "24",
                "--quiet",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "report",
                "--workspace",
                str(root),
                "--format",
                "html",
                "--bootstrap",
                "20",
                "--skill-ranks",
                "--style",
                "--style-steps",
                "20",
            ]
        )
        == 0
    )
    ws = Workspace.at(root)
    ranks = pd.read_csv(ranks_path(ws), dtype={"player_id": str, "map_id": str})
    k = pd.read_csv(ws.synthetic_csv("K"), dtype={"player_id": str, "map_id": str})
    own = k[k["exemplars"] == "own"][["player_id", "map_id"]].drop_duplicates()
    assert len(ranks) == len(own) and ranks["rank"].between(0, 1).all()
    style = json.loads(style_path(ws).read_text())
    kinds = {s["kind"] for s in style["sets"]}
    assert {"train", "real", "generated"} <= kinds and style["players"] >= 2
    assert all(0 <= v <= 1 for s in style["sets"] if s.get("topk") for v in s["topk"].values())
    doc = json.loads((root / "report" / "questions.json").read_text())
    assert doc["q3_style"]["available"]

    # a rerun keeps the answer of unchanged inputs; other classifier settings train again
    before = style_path(ws).read_bytes()
    again = ["report", "--workspace", str(root), "--format", "html", "--bootstrap", "20", "--style"]
    assert main([*again, "--style-steps", "20"]) == 0
    assert "its inputs are unchanged" in capsys.readouterr().out and style_path(ws).read_bytes() == before
    assert main([*again, "--style-steps", "21"]) == 0
    assert json.loads(style_path(ws).read_text())["config"]["steps"] == 21
