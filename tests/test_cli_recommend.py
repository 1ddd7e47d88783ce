"""`psp recommend`: table and JSON output, bands, unknown players, cold-start map folders."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from test_cli_fit import FAST, make_workspace

from psp.cli import main


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = make_workspace(tmp_path_factory.mktemp("ws") / "WS")
    h = pd.read_csv(root / "scores" / "human.csv")
    k = pd.read_csv(root / "synthetic" / "K.csv")
    # m0099 becomes a map nobody has played: no human rows, no synthetic rows
    h[h.map_id != "m0099"].to_csv(root / "scores" / "human.csv", index=False)
    k[k.map_id != "m0099"].to_csv(root / "synthetic" / "K.csv", index=False)
    (root / "synthetic" / "P.csv").unlink()
    assert main(["fit", "--workspace", str(root), "--seeds", "1", "--recommender-seeds", "2", *FAST]) == 0
    return root


def test_table_output(ws, capsys):
    capsys.readouterr()
    assert main(["recommend", "--workspace", str(ws), "--player", "p0001", "--top", "3", "--band", "0.5,0.7"]) == 0
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert lines[0] == "recommendations for p0001, ranked by P(score in [0.50, 0.70])"
    assert "P(in band)" in lines[1] and len(lines) == 5


def test_json_output(ws, capsys):
    capsys.readouterr()
    assert main(["recommend", "--workspace", str(ws), "--player", "p0001", "--json", "--band", "0.5,0.7"]) == 0
    doc = json.loads(capsys.readouterr().out)
    recs = doc["recommendations"]
    assert len(recs) == 10 and set(recs[0]) == {"map_id", "y_pred", "y_std", "p_band"}
    assert doc["ranked_by"] == "band" and doc["band"] == [0.5, 0.7]
    p = [r["p_band"] for r in recs]
    assert p == sorted(p, reverse=True) and 0 <= p[-1] <= p[0] <= 1


def test_default_band_is_the_players_middle_half(ws, capsys):
    """Without --band the ranking target is the middle half of the player's own human scores (psp.coldstart)."""
    from psp.coldstart import default_band
    from psp.workspace import Workspace

    lo, hi = default_band(Workspace.at(ws), "p0001")
    capsys.readouterr()
    assert main(["recommend", "--workspace", str(ws), "--player", "p0001", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["band"] == [lo, hi] and hi - lo >= 0.1
    p = [r["p_band"] for r in doc["recommendations"]]
    assert p == sorted(p, reverse=True)
    assert main(["recommend", "--workspace", str(ws), "--player", "p0001"]) == 0
    assert "(default band: the middle half of their scores)" in capsys.readouterr().out


def test_by_score_ranks_by_predicted_score(ws, capsys):
    capsys.readouterr()
    assert main(["recommend", "--workspace", str(ws), "--player", "p0001", "--json", "--by", "score"]) == 0
    doc = json.loads(capsys.readouterr().out)
    y = [r["y_pred"] for r in doc["recommendations"]]
    assert doc["band"] is None and doc["ranked_by"] == "score" and y == sorted(y, reverse=True)
    assert main(["recommend", "--workspace", str(ws), "--player", "p0001", "--by", "score"]) == 0
    assert "ranked by predicted score" in capsys.readouterr().out.splitlines()[0]


def test_unknown_player(ws, capsys):
    assert main(["recommend", "--workspace", str(ws), "--player", "ghost"]) == 1
    err = capsys.readouterr().err
    assert "unknown player 'ghost'" in err and "hint: known players look like" in err


def test_bad_band(ws, capsys):
    assert main(["recommend", "--workspace", str(ws), "--player", "p0001", "--band", "0.9"]) == 1
    assert "--band: expected LO,HI" in capsys.readouterr().err


def test_maps_without_a_map_folder_is_a_clear_error(ws, tmp_path, capsys):
    """--maps simulates brand-new map folders (tests/test_agents.py); folders without Info.dat are no maps."""
    maps = tmp_path / "maps"
    for name in ("m0099", "never-simulated"):
        (maps / name).mkdir(parents=True)
    capsys.readouterr()
    assert main(["recommend", "--workspace", str(ws), "--player", "p0002", "--maps", str(maps)]) == 1
    err = capsys.readouterr().err
    assert "no map folder (with Info.dat) or .zip here" in err and str(maps) in err


def test_no_model_yet(tmp_path, capsys):
    root = make_workspace(tmp_path / "WS")
    assert main(["recommend", "--workspace", str(root), "--player", "p0001"]) == 1
    assert "run `psp fit --workspace WS` first" in capsys.readouterr().err
