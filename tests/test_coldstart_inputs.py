"""Fast checks of the population panel, agent rows in fit, brand-new map inputs and the playtest tables
(no player model; the end-to-end runs are in tests/test_agents.py, marked slow)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import panel_split

from generator.errors import MapError, TableError
from psp.agents import AGENT, agent_pairs, agent_panel
from psp.cli import main
from psp.coldstart import read_new_maps
from psp.experiment import training_rows
from psp.playtest import band_labels
from psp.splits import Split
from psp.tables import select_synthetic
from reports.playtest import band_table, cell_rates, failure_timeline, peak_second


def _split() -> Split:
    return panel_split(20, noise=0.01)


def test_panel_takes_one_main_player_per_skill_stratum():
    split = _split()
    a = agent_panel(split, 4, 0)
    pd.testing.assert_frame_equal(a, agent_panel(split, 4, 0))
    assert list(a["stratum"]) == [0, 1, 2, 3] and a["skill"].is_monotonic_increasing
    strata = np.array_split(np.arange(20), 4)  # players p00..p19 are sorted by skill
    assert [int(p[1:]) in s for p, s in zip(a["player_id"], strata)] == [True] * 4
    assert len(agent_panel(split, 0, 0)) == 0
    with pytest.raises(TableError, match="21 agents asked for, but only 20 players"):
        agent_panel(split, 21, 0)
    pairs = agent_pairs(a, ["n2", "n1"])
    assert len(pairs) == 8 and list(pairs["map_id"][:4]) == ["n1"] * 4


def test_agent_rows_are_selected_apart_and_never_on_a_test_pair():
    split = _split()
    frame = pd.DataFrame(
        {
            "player_id": ["h1", "h2", "p00", "p01", "h2", "p02"],
            "map_id": ["n1", "r1", "n1", "r2", "n2", "elsewhere"],
            "score": 0.5,
            "source": "K",
            "n_ref": 5,
            "n_traj": 32,
            "selection": "best",
            "exemplars": ["own", "own", AGENT, AGENT, AGENT, AGENT],
        }
    )
    assert list(select_synthetic(frame)["player_id"]) == ["h1", "h2"]
    agents = select_synthetic(frame, exemplars=AGENT)
    assert list(agents["player_id"]) == ["p00", "p01", "h2", "p02"]
    rows = training_rows(split, select_synthetic(frame), "K-agents", agents)
    syn = rows[rows["source"] == "K"]
    # the agents' rows on N ∪ R maps; not h2 on n2 (a test pair itself), not a map outside the grid
    assert sorted(map(tuple, syn[["player_id", "map_id"]].to_numpy())) == [("p00", "n1"), ("p01", "r2")]
    paper = training_rows(split, select_synthetic(frame), "K")
    assert set(paper.loc[paper["source"] == "K", "player_id"]) == {"h1", "h2"}
    with pytest.raises(TableError, match="no exemplars column"):
        select_synthetic(frame.drop(columns="exemplars"), exemplars=AGENT)


def _info(root: Path, sets) -> Path:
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
                    for diff in diffs
                ],
            }
            for char, diffs in sets
        ],
    }
    (root / "Info.dat").write_text(json.dumps(info))
    notes = [{"b": 4.0 + i, "x": i % 4, "y": 0, "c": i % 2, "d": 1, "a": 0} for i in range(8)]
    for char, diffs in sets:
        for diff in diffs:
            (root / f"{diff}{char}.dat").write_text(json.dumps({"version": "3.2.0", "colorNotes": notes}))
    return root


def test_new_maps_read_standard_difficulties_and_refuse_bad_folders(tmp_path):
    _info(tmp_path / "ok" / "Song A", [("Standard", ["Hard", "Expert"]), ("360Degree", ["Expert"])])
    maps = read_new_maps(tmp_path / "ok")
    assert [m.difficulty for m in maps] == ["Hard", "Expert"]
    assert maps[0].map_id == f"song-a-{maps[0].song_hash[:6].lower()}-Hard" and len(maps[0].beatmap.notes.time) == 8
    assert [m.difficulty for m in read_new_maps(tmp_path / "ok", "expert")] == ["Expert"]
    with pytest.raises(MapError, match="no difficulty 'Easy' in Standard") as e:
        read_new_maps(tmp_path / "ok", "Easy")
    assert e.value.field == "difficulty"
    _info(tmp_path / "spin" / "s", [("360Degree", ["Expert"])])
    with pytest.raises(MapError, match="360Degree maps rotate the lanes") as e:
        read_new_maps(tmp_path / "spin")
    assert e.value.field == "characteristic" and Path(e.value.file).name == "Info.dat"
    broken = _info(tmp_path / "broken" / "b", [("Standard", ["Expert"])])
    (broken / "Info.dat").write_text("{not json")
    with pytest.raises(MapError, match="invalid JSON") as e:
        read_new_maps(tmp_path / "broken")
    assert Path(e.value.file) == broken / "Info.dat"
    (tmp_path / "empty" / "x").mkdir(parents=True)
    with pytest.raises(MapError, match="no map folder"):
        read_new_maps(tmp_path / "empty")


def test_playtest_bad_map_exits_1_and_writes_nothing(tmp_path, capsys):
    ws = tmp_path / "ws"
    ws.mkdir()
    _info(tmp_path / "spin", [("90Degree", ["Expert"])])
    capsys.readouterr()
    assert main(["playtest", "--workspace", str(ws), "--map", str(tmp_path / "spin"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "90Degree" in err and "Info.dat" in err
    assert [p.name for p in ws.iterdir() if p.name != ".psp.lock"] == []  # the workspace lock (psp.locks) only


def test_playtest_tables_count_failures_per_second_band_and_cell():
    panel = band_labels(
        pd.DataFrame({"player_id": list("abcdefgh"), "skill": np.linspace(0.4, 0.9, 8), "stratum": range(8)})
    )
    assert panel["band"].tolist() == [0, 0, 1, 1, 2, 2, 3, 3]
    assert panel["band_label"].iloc[0].startswith("weakest") and panel["band_label"].iloc[-1].startswith("strongest")
    notes = pd.DataFrame(
        {
            "player_id": ["a", "a", "a", "c", "c", "c"],
            "band": [0, 0, 0, 1, 1, 1],
            "time": [0.5, 3.2, 3.7, 0.5, 3.2, 3.7],
            "x": [0, 1, 1, 0, 1, 1],
            "y": [0, 2, 2, 0, 2, 2],
            "direction": [1, 0, 0, 1, 0, 0],
            "failed": [False, True, True, False, True, False],
        }
    )
    edges, per_band = failure_timeline(notes, 4.0)
    assert list(edges) == [0, 1, 2, 3, 4] and list(per_band[0]) == [0, 0, 0, 2] and list(per_band[1]) == [0, 0, 0, 1]
    assert peak_second(notes, 4.0) == 3
    rates = cell_rates(notes)
    assert rates.shape == (3, 4) and rates[0, 0] == 0 and rates[2, 1] == 0.75 and np.isnan(rates[1, 1])
    scored = panel.assign(score=np.linspace(0.5, 0.8, 8), bombs_hit=0, walls_hit=[0, 2] * 4)
    tbl = band_table(scored)
    assert list(tbl["agents"]) == [2, 2, 2, 2] and list(tbl["walls_hit"]) == [1.0] * 4


def _playtest_data():
    from psp.playtest import PlaytestData

    rng = np.random.default_rng(0)
    panel = band_labels(
        pd.DataFrame({"player_id": [f"p{i}" for i in range(8)], "skill": np.linspace(0.4, 0.9, 8), "stratum": range(8)})
    )
    panel = panel.assign(score=np.linspace(0.5, 0.8, 8), bombs_hit=0, walls_hit=1)
    times = np.sort(rng.uniform(1, 20, 60))
    notes = pd.concat(
        [
            pd.DataFrame(
                {
                    "player_id": p,
                    "band": b,
                    "note": np.arange(60),
                    "time": times,
                    "x": rng.integers(0, 4, 60),
                    "y": rng.integers(0, 3, 60),
                    "direction": rng.integers(0, 9, 60),
                    "failed": rng.random(60) < 0.3,
                }
            )
            for p, b in zip(panel["player_id"], panel["band"])
        ],
        ignore_index=True,
    )
    return PlaytestData(
        "song-abc123-Expert",
        "Song · Expert",
        "Expert",
        20.0,
        panel,
        notes,
        times,
        3,
        2,
        {"difficulty": "Expert", "maps": 10, "denser_than": 0.4, "harder_than": 0.7, "scored_maps": 9},
        1.0,
    )


@pytest.mark.skipif(
    __import__("reports.render.browser", fromlist=["find_chromium"]).find_chromium() is None,
    reason="headless Chromium not installed (apt-get install chromium); .ci/run installs it",
)
def test_playtest_report_loads_in_headless_chromium(tmp_path):
    from reports.build import write_tree
    from reports.playtest import playtest_report
    from reports.render.browser import Chromium

    paths = write_tree(playtest_report(_playtest_data()), {"html": tmp_path / "p.html", "pdf": tmp_path / "p.pdf"})
    with Chromium() as browser:
        page = browser.check(paths["html"])
    assert page.console_errors == [] and len(page.images) == 3
    assert all(img["complete"] and img["naturalWidth"] > 0 for img in page.images), page.images
    assert "Harder than 70%" in paths["html"].read_text() and paths["pdf"].read_bytes()[:5] == b"%PDF-"


def test_panel_selection_follows_k_rows_and_is_skill_matched_without_them(tmp_path):
    """Without K rows a panel keeps skill-matched candidates (psp generate's default): best-of-n would play every
    band near the ceiling. A donor's K rows speak for a workspace without its own; rows from before the
    selection column are best-of-n."""
    from psp.coldstart import workspace_selection
    from psp.donor import ModelHome
    from psp.sources.k import SOURCE as K
    from psp.workspace import Workspace

    ws, donor = Workspace.at(tmp_path / "ws"), Workspace.at(tmp_path / "donor")
    assert workspace_selection(ws) == "skill"
    K.csv(donor).parent.mkdir(parents=True)
    row = {"player_id": "p1", "map_id": "m1", "score": 0.5, "source": "K", "n_ref": 5, "n_traj": 32}
    pd.DataFrame([{**row, "selection": "best"}]).to_csv(K.csv(donor), index=False)
    assert workspace_selection(ws, ModelHome(donor, donor=True)) == "best"
    assert workspace_selection(ws, ModelHome(ws)) == "skill"
    pd.DataFrame([{**row, "selection": "best"}, {**row, "selection": "skill"}]).to_csv(K.csv(donor), index=False)
    assert workspace_selection(donor) == "skill"
    pd.DataFrame([row]).to_csv(K.csv(donor), index=False)
    assert workspace_selection(donor) == "best"
