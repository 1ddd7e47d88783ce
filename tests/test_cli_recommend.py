"""`psp recommend`: table and JSON output, bands, unknown players, cold-start map folders."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from psp.cli import main
from test_cli_fit import FAST, make_workspace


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
    assert lines[0] == "recommendations for p0001" and "P(in 0.5,0.7)" in lines[1] and len(lines) == 5


def test_json_output(ws, capsys):
    capsys.readouterr()
    assert main(["recommend", "--workspace", str(ws), "--player", "p0001", "--json", "--band", "0.5,0.7"]) == 0
    doc = json.loads(capsys.readouterr().out)
    recs = doc["recommendations"]
    assert len(recs) == 10 and set(recs[0]) == {"map_id", "y_pred", "y_std", "p_band"}
    assert recs[0]["y_pred"] >= recs[-1]["y_pred"] and 0 <= recs[0]["p_band"] <= 1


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
