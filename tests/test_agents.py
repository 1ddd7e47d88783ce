"""Population agents (psp generate --agents-per-map, psp fit's agents-only configurations), cold-start
psp recommend --maps and psp playtest end to end, on the mini world with a micro player model.

Slow (a trained model, K and oracle rows and a fit: about 70 s of CPU); the fast checks of the same rules are in
tests/test_coldstart_inputs.py."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import copy_world, train_micro

from psp.agents import AGENT, agent_panel, agent_training_rows
from psp.cli import main
from psp.experiment import training_rows
from psp.generate import grid_split
from psp.tables import load_synthetic, select_synthetic
from psp.workspace import Workspace

pytestmark = pytest.mark.slow

K_ARGS = ["--n-traj", "4", "--shard-size", "16", "--no-trajectories", "--quiet"]


@pytest.fixture(scope="module")
def fitted(mini_world, tmp_path_factory):
    """Mini world + micro model + K rows with a 3-agent panel + oracle rows with it + a fitted recommender."""
    ws = copy_world(mini_world, tmp_path_factory.mktemp("agents") / "ws")
    train_micro(ws)
    assert main(["generate", "--workspace", str(ws), "--agents-per-map", "3", *K_ARGS]) == 0
    assert main(["generate", "--workspace", str(ws), "--synthetic", "oracle", "--agents-per-map", "3", "--quiet"]) == 0
    assert (
        main(
            [
                "fit",
                "--workspace",
                str(ws),
                "--synthetic",
                "K,K-agents,oracle,oracle-agents",
                "--seeds",
                "1",
                "--recommender-seeds",
                "1",
                "--model",
                "sgd",
                "--epochs",
                "20",
                "--quiet",
            ]
        )
        == 0
    )
    return ws


def test_panel_is_deterministic_spans_skill_and_is_never_held_out(fitted):
    split = grid_split(Workspace.at(fitted))
    a, b = agent_panel(split, 4, 0), agent_panel(split, 4, 0)
    pd.testing.assert_frame_equal(a, b)
    assert list(a["stratum"]) == [0, 1, 2, 3] and a["skill"].is_monotonic_increasing
    assert not set(a["player_id"]) & set(split.holdout_players)
    assert not agent_panel(split, 4, 1)["player_id"].equals(a["player_id"])  # another seed, other draws
    with pytest.raises(Exception, match="agents asked for"):
        agent_panel(split, 10_000, 0)


def test_agent_rows_are_flagged_and_leave_the_paper_rows_alone(fitted):
    ws = Workspace.at(fitted)
    split = grid_split(ws)
    k = pd.read_csv(ws.synthetic_csv("K"), dtype={"player_id": str, "map_id": str})
    panel = json.loads(ws.synthetic_meta("K").read_text())["agents"]
    agents = k[k["exemplars"] == AGENT]
    maps = set(split.test["map_id"]) | set(split.train["map_id"])
    assert set(agents["player_id"]) == set(panel["players"]) and panel["n"] == 3
    assert len(agents) == 3 * len(maps) and set(agents["map_id"]) == maps
    own = select_synthetic(k)
    assert (own["exemplars"] == "own").all()
    assert len(own) == len(split.holdout_pairs.drop_duplicates())
    o = load_synthetic(ws.synthetic_csv("oracle"), "oracle").frame
    assert len(o) == len(split.holdout_pairs.drop_duplicates())
    ag = load_synthetic(ws.synthetic_csv("oracle"), "oracle", exemplars=AGENT).frame
    rows = training_rows(split, o, "oracle-agents", ag)
    syn = rows[rows["source"] == "oracle"]
    test = set(map(tuple, split.test[["player_id", "map_id"]].to_numpy()))
    assert len(syn) == len(ag) and set(syn["player_id"]) == set(panel["players"])
    assert not test & set(map(tuple, syn[["player_id", "map_id"]].to_numpy()))  # no own player of N
    assert len(agent_training_rows(split, None, ("K",))) == 0


def test_fit_reports_agents_only_beside_the_paper_configuration(fitted):
    m = json.loads((Workspace.at(fitted).fit_dir / "metrics.json").read_text())
    for name in ("fm:none", "fm:K", "fm:K-agents", "fm:oracle", "fm:oracle-agents"):
        assert m["configs"][name]["n"] > 0, name
    assert m["configs"]["fm:K-agents"]["mse"] != m["configs"]["fm:K"]["mse"]


def _new_maps(root: Path, seed: int = 5) -> Path:
    from generator.world.mapfiles import write_song
    from generator.world.mapgen import generate_difficulty

    rng = np.random.default_rng(seed)
    for name, level in (("easy-one", 0), ("hard-one", 2)):
        write_song(root / name, [generate_difficulty(name, level, 120.0, 12.0, rng)])
    return root


def _player(ws: Path) -> str:
    return str(pd.read_csv(Workspace.at(ws).splits_dir / "paper" / "test.csv", dtype=str)["player_id"].iloc[0])


def test_cold_start_ranks_new_maps_and_a_second_call_simulates_nothing(fitted, tmp_path, capsys):
    ws = shutil.copytree(fitted, tmp_path / "ws")
    maps = _new_maps(tmp_path / "new")
    args = ["recommend", "--workspace", str(ws), "--player", _player(ws), "--maps", str(maps), "--json"]
    capsys.readouterr()
    assert main(args) == 0
    cold = json.loads(capsys.readouterr().out)
    assert cold["simulated"] == 2 * 4 and cold["agents"] == 3  # (player + 3 agents) × 2 maps
    recs = cold["recommendations"]
    assert len(recs) == 2 and recs[0]["p_band"] >= recs[1]["p_band"]
    assert all(0 <= r["p_band"] <= 1 and r["y_std"] >= 0 for r in recs)
    lo, hi = cold["band"]
    assert 0 <= lo < hi <= 1 and hi - lo >= 0.1 - 1e-9
    assert len(list(Workspace.at(ws).coldstart_dir.glob("*.csv"))) == 2
    assert main(args) == 0
    warm = json.loads(capsys.readouterr().out)
    assert warm["simulated"] == 0
    assert [r["simulated_score"] for r in warm["recommendations"]] == [r["simulated_score"] for r in recs]
    # new maps roll out with the selection of K.csv's prediction rows (skill here); a cache file from before
    # the selection column holds best-of-n rows, which a skill workspace does not reuse
    cached = sorted(Workspace.at(ws).coldstart_dir.glob("*.csv"))
    assert all(set(pd.read_csv(c)["selection"]) == {"skill"} for c in cached)
    pd.read_csv(cached[0]).drop(columns="selection").to_csv(cached[0], index=False)
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["simulated"] == 4
    assert set(pd.read_csv(cached[0])["selection"]) == {"best", "skill"}


def _info(root: Path, sets: list[tuple[str, str]]) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    info = {
        "_version": "2.0.0",
        "_songName": "t",
        "_beatsPerMinute": 120,
        "_difficultyBeatmapSets": [
            {
                "_beatmapCharacteristicName": char,
                "_difficultyBeatmaps": [
                    {
                        "_difficulty": diff,
                        "_beatmapFilename": f"{diff}{char}.dat",
                        "_noteJumpMovementSpeed": 16,
                        "_noteJumpStartBeatOffset": 0,
                    }
                ],
            }
            for char, diff in sets
        ],
    }
    (root / "Info.dat").write_text(json.dumps(info))
    return root


def _dense_map(root: Path) -> Path:
    """120 BPM, 30 s: a note every 2 s, and 8 notes per second from 14 to 18 s."""
    _info(root, [("Standard", "Expert")])
    beats = list(np.arange(4, 60, 4.0)) + list(np.arange(28, 36, 0.25))
    notes = [
        {"b": float(b), "x": int(i % 4), "y": int((i // 4) % 3), "c": int(i % 2), "d": int(i % 2), "a": 0}
        for i, b in enumerate(sorted(set(beats)))
    ]
    (root / "ExpertStandard.dat").write_text(
        json.dumps({"version": "3.2.0", "colorNotes": notes, "bombNotes": [], "obstacles": [], "bpmEvents": []})
    )
    return root


def test_playtest_peak_lies_in_the_dense_section_and_the_report_is_written(fitted, tmp_path):
    from generator.rollout.selection import selection_words
    from psp.playtest import playtest
    from reports.build import write_tree
    from reports.playtest import peak_second, playtest_report

    data = playtest(Workspace.at(fitted), _dense_map(tmp_path / "dense"), n_agents=4, n_traj=4)
    assert len(data.panel) == 4 and data.panel["band"].tolist() == [0, 1, 2, 3]
    assert 14 <= peak_second(data.notes, data.duration) < 18
    paths = write_tree(playtest_report(data), {"html": tmp_path / "p.html", "pdf": tmp_path / "p.pdf"})
    html = paths["html"].read_text()
    assert html.count("<img") >= 3 and "Where players fail" in html
    assert data.n_traj == 4 and f"{selection_words(data.selection, 4)} a chunk" in html
    assert paths["pdf"].read_bytes()[:5] == b"%PDF-"
    best = playtest(Workspace.at(fitted), tmp_path / "dense", n_agents=4, n_traj=4, selection="best")
    assert data.selection == "skill" and best.selection == "best"  # K.csv's prediction rows are skill-matched
    assert best.panel["score"].mean() >= data.panel["score"].mean() - 0.02  # the best of 4 in every chunk


@pytest.mark.parametrize("case", ["unparsable", "rotating", "difficulty", "player"])
def test_bad_input_is_a_clear_error_and_writes_nothing(fitted, tmp_path, capsys, case):
    ws = shutil.copytree(fitted, tmp_path / "ws")
    maps, player, extra = tmp_path / "maps", _player(ws), []
    if case == "unparsable":
        _info(maps / "broken", [("Standard", "Expert")])
        (maps / "broken" / "Info.dat").write_text("{not json")
    elif case == "rotating":
        _info(maps / "spin", [("360Degree", "Expert")])
    elif case == "difficulty":
        _dense_map(maps / "dense")
        extra = ["--difficulty", "Easy"]
    else:
        _dense_map(maps / "dense")
        player = "ghost"
    capsys.readouterr()
    for cmd in (
        ["recommend", "--workspace", str(ws), "--player", player, "--maps", str(maps), *extra],
        ["playtest", "--workspace", str(ws), "--map", str(next(maps.iterdir())), "--agents", "2", "--quiet", *extra],
    ):
        if case == "player" and cmd[0] == "playtest":
            continue
        assert main(cmd) == 1, cmd
        err = capsys.readouterr().err
        want = {
            "unparsable": "Info.dat",
            "rotating": "360Degree",
            "difficulty": "no difficulty 'Easy'",
            "player": "unknown player 'ghost'",
        }[case]
        assert err.startswith("error:") and want in err, err
        assert not Workspace.at(ws).coldstart_dir.exists()
        assert not list(Workspace.at(ws).report_dir.glob("playtest-*"))


def test_a_later_run_without_agents_keeps_the_panel_record(fitted, tmp_path):
    ws = shutil.copytree(fitted, tmp_path / "ws")
    before = json.loads(Workspace.at(ws).synthetic_meta("K").read_text())["agents"]
    assert main(["generate", "--workspace", str(ws), "--grid", "N", "--n-ref", "1", *K_ARGS]) == 0
    assert json.loads(Workspace.at(ws).synthetic_meta("K").read_text())["agents"] == before
    assert main(["generate", "--workspace", str(ws), "--synthetic", "oracle", "--quiet"]) == 0
    assert "agents" not in json.loads(Workspace.at(ws).synthetic_meta("oracle").read_text())
