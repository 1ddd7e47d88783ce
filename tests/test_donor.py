"""A player model from elsewhere (psp.donor) and the playtest's observed outcomes (psp.playtest.match_observed):
the fast checks, no player model. The end-to-end run (a leaderboard played by a world's panel) is in
tests/test_donor_e2e.py, marked slow."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from leaderboard_fixtures import write_map

from generator.errors import TableError, WorkspaceError
from psp.donor import DONOR_PREFIX, ModelHome, model_home, record_link, workspace_maps
from psp.playtest import PlaytestData, auroc, band_labels, match_observed, observed_rows, read_observed
from psp.workspace import Workspace


def _ws(root: Path, manifest: dict | None = None) -> Workspace:
    root.mkdir(parents=True, exist_ok=True)
    if manifest is not None:
        (root / "manifest.json").write_text(json.dumps(manifest))
    return Workspace.at(root)


def test_model_home_is_the_named_donor_then_the_link_then_the_workspace(tmp_path):
    lb, donor = _ws(tmp_path / "lb", {"kind": "psp-leaderboard"}), _ws(tmp_path / "world")
    assert model_home(lb) == ModelHome(lb)  # no flag, no link: its own
    home = model_home(lb, donor.root)
    assert home.donor and home.ws.root == donor.root
    assert home.row_id("p00012") == f"{DONOR_PREFIX}p00012" and home.model_id("donor:p00012") == "p00012"
    assert model_home(lb, lb.root) == ModelHome(lb)  # itself named: not a donor
    assert ModelHome(lb).row_id("p1") == "p1" and ModelHome(lb).model_id("donor:p1") == "donor:p1"
    assert record_link(lb, {"workspace": str(donor.root), "checkpoint": "abc"})
    assert json.loads(lb.manifest.read_text())["kind"] == "psp-leaderboard"  # the rest of the manifest kept
    linked = model_home(lb)
    assert linked.donor and linked.ws.root == donor.root
    assert not record_link(_ws(tmp_path / "bare"), {"workspace": "x"})  # no manifest: nothing written
    assert not (tmp_path / "bare" / "manifest.json").exists()


def test_a_missing_donor_is_a_clear_error(tmp_path):
    lb = _ws(tmp_path / "lb", {"kind": "psp-leaderboard"})
    with pytest.raises(WorkspaceError, match="donor workspace folder not found") as e:
        model_home(lb, tmp_path / "nowhere")
    assert e.value.field == "--generator"
    record_link(lb, {"workspace": str(tmp_path / "gone")})
    with pytest.raises(WorkspaceError, match="linked donor workspace") as e:
        model_home(lb)
    assert e.value.field == "generator.workspace" and e.value.file == str(lb.manifest)


def test_workspace_maps_of_a_leaderboard_load_its_folders(tmp_path):
    ws = _ws(tmp_path / "lb", {"kind": "psp-leaderboard"})
    write_map(ws.maps_dir / "song-a", {"Easy": 14, "Expert": 30})
    pd.DataFrame(
        {
            "map_id": ["song-a-Expert", "song-a-Easy"],
            "folder": "song-a",
            "difficulty": ["Expert", "Easy"],
            "characteristic": "Standard",
        }
    ).to_csv(ws.maps_csv, index=False)
    ids, load = workspace_maps(ws)
    assert ids == ["song-a-Easy", "song-a-Expert"]
    assert len(load("song-a-Expert").notes.time) == 30 and len(load("song-a-Easy").notes.time) == 14
    with pytest.raises(WorkspaceError, match="unknown map_id 'nope'"):
        load("nope")
    pd.DataFrame({"map_id": ["x"], "difficulty": ["Easy"]}).to_csv(ws.maps_csv, index=False)
    with pytest.raises(WorkspaceError, match="lacks column 'folder'"):
        workspace_maps(ws)


def test_auroc_by_hand():
    # positives 0.35 and 0.8 against negatives 0.1 and 0.4: 0.8 beats both, 0.35 beats 0.1 → 3 of 4 pairs
    assert auroc([0.1, 0.4, 0.35, 0.8], [0, 0, 1, 1]) == pytest.approx(0.75)
    assert auroc([0.5, 0.5, 0.5], [0, 1, 0]) == pytest.approx(0.5)  # ties count half
    assert auroc([0.9, 0.1], [0, 1]) == pytest.approx(0.0)
    assert auroc([0.2, 0.3], [1, 1]) is None and auroc([], []) is None


def _observed_csv(path: Path, rows: list[tuple], header="map_id,player_id,t,good") -> Path:
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


@pytest.mark.parametrize(
    "rows,header,field,why",
    [
        ([("m", "p", 1.0, 1)], "map_id,player_id,time,good", "t", "missing column 't'"),
        ([("m", "p", -1.0, 1)], None, "t", "row 2: t is not a song time"),
        ([("m", "p", 1.0, 1), ("m", "p", "x", 1)], None, "t", "row 3: t is not"),
        ([("m", "p", 1.0, 2)], None, "good", "row 2: good is not 0 or 1"),
        ([("m", "", 1.0, 1)], None, "player_id", "row 2: an empty player_id"),
    ],
)
def test_bad_observed_rows_name_the_file_row_and_field(tmp_path, rows, header, field, why):
    path = _observed_csv(tmp_path / "obs.csv", rows, header or "map_id,player_id,t,good")
    with pytest.raises(TableError, match=why) as e:
        read_observed(path)
    assert e.value.field == field and e.value.file == str(path)
    with pytest.raises(TableError, match="not found"):
        read_observed(tmp_path / "absent.csv")


def _data() -> PlaytestData:
    """Notes at 1 s, a double at 2 s, 3 s and 4 s; two agents (bands 0 and 1) with known failures."""
    times = np.array([1.0, 2.0, 2.0, 3.0, 4.0])
    failed = {"a": [1, 0, 1, 0, 0], "b": [1, 0, 0, 1, 0]}
    panel = band_labels(pd.DataFrame({"player_id": ["a", "b"], "skill": [0.3, 0.7], "stratum": [0, 1]}), 2)
    notes = pd.concat(
        [
            pd.DataFrame(
                {"player_id": p, "band": b, "note": np.arange(5), "time": times, "failed": np.array(failed[p], bool)}
            )
            for p, b in (("a", 0), ("b", 1))
        ],
        ignore_index=True,
    )
    return PlaytestData("m-Expert", "m", "Expert", 5.0, panel.assign(score=[0.5, 0.6]), notes, times, 0, 0)


def test_observed_rows_match_notes_by_time_and_score_the_failure_share():
    # predicted failure share per time: 1 s → 1.0; 2 s (double: 1 of 4) → 0.25; 3 s → 0.5; 4 s → 0.0
    obs = pd.DataFrame(
        {
            "map_id": "m",
            "player_id": ["x", "x", "x", "x", "y", "y"],
            "t": [1.004, 2.0, 3.0, 4.0, 2.001, 3.5],
            "good": [0, 1, 0, 1, 0, 0],
        }
    )
    out, rows = match_observed(_data(), obs)
    assert out["matched"] == 5 and out["unmatched"] == 1 and out["rows"] == 6  # 3.5 s is no note's time
    assert rows["predicted"].tolist() == pytest.approx([1.0, 0.25, 0.5, 0.0, 0.25])
    assert rows["time"].tolist() == pytest.approx([1.0, 2.0, 3.0, 4.0, 2.0])
    # failures at shares 1.0, 0.5, 0.25 against goods 0.25, 0.0: pairs won 2 + 2 + (1 + 0.5 tie) of 6
    assert out["observed_auroc"] == pytest.approx(5.5 / 6)
    assert out["failures"] == 3 and out["players"] == 2
    bands = list(out["by_band"].values())
    # band 0 is agent a alone: shares 1, 0.5 (its half of the double), 0, 0, 0.5 at the matched rows
    assert bands[0] == pytest.approx(auroc([1, 0.5, 0, 0, 0.5], [1, 0, 1, 0, 1]))
    assert bands[1] == pytest.approx(auroc([1, 0, 1, 0, 0], [1, 0, 1, 0, 1]))


def test_observed_rows_are_chosen_by_map_name_and_difficulty(tmp_path):
    obs = pd.DataFrame(
        {
            "map_id": ["song", "song", "other"],
            "player_id": "p",
            "t": 1.0,
            "good": 1,
            "difficulty": ["Expert", "Hard", "Expert"],
        }
    )
    assert len(observed_rows(obs, ["song-abc123-Expert", "song"], "Expert")) == 1
    assert len(observed_rows(obs[obs["map_id"] == "other"], ["song"], "Expert")) == 1  # the file's only map
    with pytest.raises(TableError, match="no row for this map"):
        observed_rows(obs, ["third"], "Expert")
    with pytest.raises(TableError, match="no row of difficulty 'Easy'"):
        observed_rows(obs, ["song"], "Easy")
    path = _observed_csv(tmp_path / "o.csv", [("song", "p", 1.0, 0, "Expert")], "map_id,player_id,t,good,difficulty")
    assert read_observed(path)["difficulty"].tolist() == ["Expert"]
