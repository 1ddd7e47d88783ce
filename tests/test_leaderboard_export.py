"""A world exported as a leaderboard and ingested back (issue 24, item 2): the same plays, scores and map ids,
per-note outcomes that add up to the world's good-cut counts, no motion."""

from __future__ import annotations

import pandas as pd
import pytest

from generator.errors import WorkspaceError
from generator.executor import Backend
from psp.leaderboard.export import export_leaderboard
from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard, read_leaderboard_notes
from psp.tables import load_scores
from psp.workspace import Workspace


@pytest.fixture(scope="module")
def micro_world(tmp_path_factory):
    """The micro world (6 songs, 12 players, ≈ 50 plays; a few seconds)."""
    from generator.world import build_world, preset

    root = tmp_path_factory.mktemp("lbworld") / "ws"
    build_world(preset("micro"), 0, Workspace.at(root).world_paths(), workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def exported(micro_world, tmp_path_factory):
    return export_leaderboard(micro_world, tmp_path_factory.mktemp("lbexport") / "board", seed=3)


def test_export_holds_scores_maps_notes_and_no_motion(micro_world, exported):
    world = Workspace.at(micro_world)
    files = {p.relative_to(exported.out).parts[0] for p in exported.out.rglob("*")}
    assert files == {"scores.csv", "maps", "notes.csv", "export.json"}
    assert not list(exported.out.rglob("*.npz"))  # no plays, no motion
    scores = pd.read_csv(exported.scores)
    assert list(scores.columns) == ["player_id", "map_id", "difficulty", "score"]
    world_maps = pd.read_csv(world.maps_csv)
    assert sorted(p.name for p in exported.maps_dir.iterdir()) == sorted(world_maps["folder"].unique())
    notes = pd.read_csv(exported.notes)
    human = pd.read_csv(world.human_csv)
    # one row per colour note of every play; the good cuts add up to the world's own counts
    good = notes.groupby(["player_id", "map_id", "difficulty"])["good"].sum().rename("good").reset_index()
    good["map_id"] = good["map_id"] + "-" + good["difficulty"]
    both = human.merge(good, on=["player_id", "map_id"], validate="one_to_one")
    assert len(both) == len(human) and (both["good"] == both["n_good"]).all()
    n_notes = human.merge(world_maps[["map_id", "n_notes"]], on="map_id")["n_notes"].sum()
    assert len(notes) == n_notes == exported.n_notes


def test_round_trip_same_plays_and_scores(micro_world, exported, tmp_path):
    res = ingest_leaderboard(LeaderboardRequest(exported.scores, [exported.maps_dir], tmp_path / "lb", exported.notes))
    world, lb = Workspace.at(micro_world), Workspace.at(res.workspace)
    key = ["player_id", "map_id"]
    a = load_scores(world.human_csv).frame[key + ["score"]].sort_values(key).reset_index(drop=True)
    b = load_scores(lb.human_csv).frame[key + ["score"]].sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b)  # same ids, same floats
    wm = pd.read_csv(world.maps_csv).set_index("map_id")
    lm = pd.read_csv(lb.maps_csv).set_index("map_id")
    assert set(lm.index) == set(wm.index)  # unplayed maps come back as maps nobody has scored
    assert (lm.loc[wm.index, "n_notes"] == wm["n_notes"]).all()
    assert res.summary["maps_without_scores"]["count"] == len(wm) - wm.index.isin(a["map_id"]).sum()
    notes = read_leaderboard_notes(lb)
    assert len(notes) == exported.n_notes and res.summary["skipped_rows"] == {"scores": {}, "notes": {}}
    # every play's rows matched its map's notes one to one (doubles included)
    per_play = notes.groupby(["player_id", "map_id"])["note"]
    assert per_play.apply(lambda s: s.is_unique and s.min() == 0 and s.max() == len(s) - 1).all()


def test_export_seed_shuffles_rows_only_and_top_cuts(micro_world, tmp_path):
    a = export_leaderboard(micro_world, tmp_path / "a", seed=1, notes=False)
    b = export_leaderboard(micro_world, tmp_path / "b", seed=2, notes=False, top=2)
    sa, sb = pd.read_csv(a.scores), pd.read_csv(b.scores)
    assert a.notes is None and not (tmp_path / "a" / "notes.csv").exists()
    assert sb.groupby(["map_id", "difficulty"]).size().max() == 2
    best = sa.sort_values("score", ascending=False).groupby(["map_id", "difficulty"]).head(2)
    key = ["player_id", "map_id", "difficulty"]
    assert sorted(map(tuple, best[key].to_numpy())) == sorted(map(tuple, sb[key].to_numpy()))
    c = export_leaderboard(micro_world, tmp_path / "c", seed=1, notes=False)
    pd.testing.assert_frame_equal(sa, pd.read_csv(c.scores))  # the seed decides the order
    with pytest.raises(WorkspaceError, match="not empty"):
        export_leaderboard(micro_world, tmp_path / "a", seed=1, notes=False)


@pytest.mark.slow
def test_notes_by_two_workers_are_the_same(micro_world, exported, tmp_path):
    """Forked workers (one job per map) write the same notes as one process (slow: a second regeneration)."""
    two = export_leaderboard(micro_world, tmp_path / "two", seed=3, backend=Backend(workers=2))
    pd.testing.assert_frame_equal(pd.read_csv(two.notes), pd.read_csv(exported.notes))
