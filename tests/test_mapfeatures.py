"""Map features (issue 24, item 4) against maps whose features are known by hand; the workspace cache."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from leaderboard_fixtures import write_map

from generator.beatmap import load_beatmap
from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard
from psp.mapfeatures import (
    FEATURES,
    beatmap_features,
    map_features,
    workspace_beatmap,
    workspace_map_features,
    workspace_maps,
)
from psp.workspace import Workspace


def test_flowing_map_by_hand(tmp_path):
    """20 notes, a hand every half beat at 120 BPM (0.25 s apart), each hand down, up, down, ... in its own lane."""
    bm = load_beatmap(write_map(tmp_path / "flow", {"Hard": 20}, njs=10.0, bombs=2, walls=1), "Hard")
    f = beatmap_features(bm)
    assert f["n_notes"] == 20 and f["difficulty_rank"] == 2 and f["njs"] == 10.0 and f["bpm"] == 120.0
    assert f["nps"] == pytest.approx(20 / bm.song_duration)
    assert f["peak_nps"] == pytest.approx(16 / 4.0)  # 16 notes in any 4 s (0.25 s apart)
    assert f["swing_angle_mean"] == pytest.approx(180.0) and f["reset_share"] == 0.0
    assert f["hand_travel_mean"] == 0.0 and f["hand_gap_median_s"] == pytest.approx(0.5)
    assert f["crossover_share"] == 0.0 and f["double_share"] == 0.0 and f["dot_share"] == 0.0
    assert f["n_bombs"] == 2 and f["n_walls"] == 1
    assert f["wall_share"] == pytest.approx(0.25 / bm.song_duration)  # a half-beat wall at 120 BPM
    assert f["reaction_time_s"] == pytest.approx(bm.jump_duration / 2)


def test_patterns_by_hand(tmp_path):
    """Left hand: down at lane 0, down again at lane 3 (a reset, travel 3, and right of the right hand's lane 1:
    crossed), then a dot. Right hand: one down note at lane 1 together with the first left note (a double)."""
    folder = write_map(tmp_path / "pat", {"Expert": 1})
    notes = [
        {"_time": 4, "_lineIndex": 0, "_lineLayer": 0, "_type": 0, "_cutDirection": 1},
        {"_time": 4, "_lineIndex": 1, "_lineLayer": 0, "_type": 1, "_cutDirection": 1},
        {"_time": 6, "_lineIndex": 3, "_lineLayer": 0, "_type": 0, "_cutDirection": 1},
        {"_time": 8, "_lineIndex": 3, "_lineLayer": 2, "_type": 0, "_cutDirection": 8},
    ]
    (folder / "ExpertStandard.dat").write_text(
        json.dumps({"_version": "2.0.0", "_notes": notes, "_obstacles": [], "_events": []})
    )
    f = beatmap_features(load_beatmap(folder, "Expert"))
    assert f["n_notes"] == 4 and f["difficulty_rank"] == 3
    assert f["swing_angle_mean"] == 0.0 and f["reset_share"] == 1.0  # the one arrow pair: down, down
    assert f["hand_travel_mean"] == pytest.approx((3 + 2) / 2)  # lane 0→3, then layer 0→2
    assert f["hand_gap_median_s"] == pytest.approx(1.0)  # 2 beats at 120 BPM
    assert f["double_share"] == pytest.approx(2 / 4)
    assert f["crossover_share"] == pytest.approx(2 / 4)  # the left notes at lane 3
    assert f["dot_share"] == pytest.approx(1 / 4)


def test_map_features_frame_and_real_map(tmp_path, real_data):
    bms = {
        "b": load_beatmap(real_data / "maps" / "king-for-a-day", "ExpertPlus"),
        "a": load_beatmap(real_data / "maps" / "as-it-was", "Easy"),
    }
    f = map_features(bms)
    assert list(f.index) == ["a", "b"] and list(f.columns) == FEATURES and f.index.name == "map_id"
    assert f.loc["b", "n_notes"] == 1330 and f.loc["b", "nps"] > f.loc["a", "nps"]
    assert f.loc["b", "difficulty_rank"] == 4 and np.isfinite(f.to_numpy(float)).all()


def test_workspace_cache(tmp_path):
    maps = tmp_path / "maps"
    write_map(maps / "alpha", {"Hard": 20})
    write_map(maps / "beta", {"Expert": 30})
    scores = tmp_path / "s.csv"
    scores.write_text("player_id,map_id,score\na,alpha,0.5\na,beta,0.4\n")
    ws = Workspace.at(ingest_leaderboard(LeaderboardRequest(scores, [maps], tmp_path / "ws")).workspace)
    f = workspace_map_features(ws)
    assert list(f.index) == ["alpha", "beta"] and ws.map_features_csv.is_file()
    cached = pd.read_csv(ws.map_features_csv)
    cached.loc[0, "n_notes"] = -1  # a cache is read back as is (proves it is used) ...
    cached.to_csv(ws.map_features_csv, index=False)
    assert workspace_map_features(ws).loc["alpha", "n_notes"] == -1
    assert workspace_map_features(ws, refresh=True).loc["alpha", "n_notes"] == 20  # ... and rebuilt on demand
    cached = pd.read_csv(ws.map_features_csv)
    cached.drop(index=1).to_csv(ws.map_features_csv, index=False)  # stale: a map missing
    assert list(workspace_map_features(ws).index) == ["alpha", "beta"]


def test_world_workspace_maps_match_the_worlds_table(mini_world):
    """A world's maps load through workspace_maps (read only here: the shared fixture is not written to)."""
    ws = Workspace.at(mini_world)
    world = pd.read_csv(ws.maps_csv).set_index("map_id")
    rows = workspace_maps(ws)
    assert len(rows) == len(world) and set(rows["characteristic"]) == {"Standard"}
    f = map_features({r["map_id"]: workspace_beatmap(r) for _, r in rows.head(6).iterrows()})
    assert (f["n_notes"] == world.loc[f.index, "n_notes"]).all()
    assert (f["difficulty_rank"] == world.loc[f.index, "level"]).all()
    assert np.allclose(f["njs"], world.loc[f.index, "njs"])
