"""psp playtest --motion world --top-agents T: the world's own motion model moves the panel, whose last strata are
the population's strongest players; no player model is needed, so these run on the mini world in seconds."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import copy_world, panel_split
from leaderboard_fixtures import write_map

from generator.errors import TableError, WorkspaceError
from generator.world import WorldReader, fresh_plays
from generator.world.motion import map_geometry
from generator.world.oracle import OUTSIDE_MAPS, outside_map_index
from psp.agents import agent_panel
from psp.cli import main
from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard
from psp.playermodel import workspace_split
from psp.playtest import playtest, playtest_summary
from psp.workspace import Workspace
from reports.build import write_tree
from reports.playtest import playtest_report


@pytest.fixture(scope="module")
def world(mini_world, tmp_path_factory):
    """The mini world with its paper split written (the panel is drawn from its main players)."""
    ws = copy_world(mini_world, tmp_path_factory.mktemp("ptw") / "ws")
    workspace_split(Workspace.at(ws))
    return ws


@pytest.fixture(scope="module")
def dense(tmp_path_factory):
    """A map no world has: 120 notes at 8 a second, alternating hands."""
    return write_map(tmp_path_factory.mktemp("maps") / "dense", {"Expert": 120}, bpm=240.0)


def test_top_agents_are_the_strongest_and_the_rest_keep_the_strata_rule():
    split = panel_split(20, noise=0.01)
    stats = split.main.groupby("player_id")["score"].mean().sort_values()
    for top in (1, 2, 3):
        a = agent_panel(split, 4, 0, top=top)
        assert list(a["stratum"]) == [0, 1, 2, 3] and a["skill"].is_monotonic_increasing
        assert list(a["player_id"].tail(top)) == list(stats.index[-top:])  # the population's strongest, in order
        rest = np.array_split(np.arange(20 - top), 4 - top)
        assert [int(p[1:]) in s for p, s in zip(a["player_id"].head(4 - top), rest)] == [True] * (4 - top)
    assert list(agent_panel(split, 4, 0, top=4)["player_id"]) == list(stats.index[-4:])
    pd.testing.assert_frame_equal(agent_panel(split, 4, 0, top=0), agent_panel(split, 4, 0))
    for bad in (-1, 5):
        with pytest.raises(TableError, match="top agents"):
            agent_panel(split, 4, 0, top=bad)


def test_world_motion_plays_the_agents_true_traits_with_the_new_maps_own_draws(world, dense):
    ws = Workspace.at(world)
    data = playtest(ws, dense, n_agents=4, seed=3, motion="world", top=1)
    assert data.motion == "world" and data.selection == "" and len(data.panel) == 4
    players = WorldReader.open(ws.world_paths()).players
    pidx = np.flatnonzero(players["player_id"].isin(data.panel["player_id"]))
    key = outside_map_index(data.map_id)
    assert key >= OUTSIDE_MAPS and key == outside_map_index(data.map_id)
    _, _, res = fresh_plays(data.beatmap, map_geometry(data.beatmap), players, pidx, 3, key)
    want = dict(zip(players["player_id"].to_numpy()[pidx], [float(r.score) for r in res]))
    got = data.panel.set_index("player_id")["score"]
    assert all(got[p] == pytest.approx(want[p], abs=1e-6) for p in want)
    again = playtest(ws, dense, n_agents=4, seed=3, motion="world", top=1)
    pd.testing.assert_frame_equal(again.panel, data.panel)
    other = playtest(ws, dense, n_agents=4, seed=4, motion="world", top=1)
    assert not np.allclose(other.panel["score"], data.panel["score"])  # another seed, other draws
    bands = data.panel.groupby("band")["score"].mean()
    assert bands.iloc[-1] > bands.iloc[0]  # the population's strongest player beats the weakest stratum
    summary = playtest_summary(data)
    assert summary["motion"] == "world" and summary["n_traj"] is None and summary["selection"] is None


def test_the_report_and_cli_name_the_world_motion(world, dense, tmp_path, capsys):
    data = playtest(Workspace.at(world), dense, n_agents=2, motion="world")
    html = write_tree(playtest_report(data), {"html": tmp_path / "p.html"})["html"].read_text()
    assert "the world&#39;s own motion model (true traits, fresh draws), not the learned player model" in html
    out = tmp_path / "cli.html"
    argv = ["playtest", "--workspace", str(world), "--map", str(dense), "--agents", "4", "--top-agents", "2"]
    assert main([*argv, "--motion", "world", "--format", "html", "--out", str(out), "--quiet"]) == 0
    assert "the world's own motion model" in capsys.readouterr().out and out.exists()
    assert main([*argv, "--top-agents", "5", "--motion", "world", "--quiet"]) == 1
    assert "expected 0 <= top agents <= 4" in capsys.readouterr().err
    assert main([*argv, "--motion", "world", "--selection", "best", "--quiet"]) == 1
    assert "the world's motion model plays each agent once" in capsys.readouterr().err


def test_world_motion_is_refused_without_a_world_and_follows_a_donor(world, dense, tmp_path):
    scores = tmp_path / "scores.csv"
    scores.write_text("player_id,map_id,score\na,dense,0.9\nb,dense,0.8\n")
    lb = tmp_path / "lb"
    ingest_leaderboard(LeaderboardRequest(scores, [dense.parent], lb))
    with pytest.raises(WorkspaceError, match="no player traits") as err:
        playtest(Workspace.at(lb), dense, n_agents=2, motion="world")
    assert err.value.field == "--motion"
    assert not Workspace.at(lb).report_dir.exists()
    data = playtest(Workspace.at(lb), dense, n_agents=2, motion="world", generator=world)
    mine = playtest(Workspace.at(world), dense, n_agents=2, motion="world")
    assert data.generator is not None
    np.testing.assert_array_equal(data.panel["score"], mine.panel["score"])  # the donor's agents, the same plays
