"""psp generate --synthetic oracle --generator WORLD on a leaderboard: the donor world's own motion model plays its
agent panel on every map (psp.sources.world_panel), and psp fit --split maps fits those rows as oracle-agents
when named. No player model is needed, so this runs on the mini world in seconds."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest
from conftest import copy_world

from generator.errors import TableError, WorkspaceError
from psp.agents import AGENT, agent_panel
from psp.cli import main
from psp.donor import DONOR_PREFIX, ModelHome, workspace_maps, world_panel_plays, world_players
from psp.generate import GenerateRequest, generate, grid_split
from psp.leaderboard.export import export_leaderboard
from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard
from psp.playermodel import workspace_split
from psp.workspace import Workspace

AGENTS, TOP = 3, 1
FIT = ["--split", "maps", "--model", "sgd", "--epochs", "5", "--seeds", "1", "--recommender-seeds", "0", "--quiet"]


@pytest.fixture(scope="module")
def board(mini_world, tmp_path_factory):
    """(donor world with its paper split, a leaderboard of the same world's plays, the generate result)."""
    root = tmp_path_factory.mktemp("wpanel")
    donor = copy_world(mini_world, root / "world")
    workspace_split(Workspace.at(donor))
    exp = export_leaderboard(mini_world, root / "export", seed=0)
    lb = ingest_leaderboard(LeaderboardRequest(exp.scores, [exp.maps_dir], root / "lb", exp.notes)).workspace
    req = GenerateRequest(source="oracle", agents_per_map=AGENTS, top_agents=TOP, generator=str(donor), shard_size=24)
    res = generate(Workspace.at(lb), req, progress=False)
    return Workspace.at(donor), Workspace.at(lb), req, res


def test_the_donor_worlds_motion_plays_its_panel_on_every_map(board):
    donor, lb, _, res = board
    rows = pd.read_csv(lb.synthetic_csv("oracle"), dtype={"player_id": str, "map_id": str})
    maps, beatmap = workspace_maps(lb)
    assert res["motion"] == "world" and res["maps"] == len(maps) and len(rows) == AGENTS * len(maps)
    assert (rows["exemplars"] == AGENT).all() and (rows["source"] == "oracle").all()
    assert rows["player_id"].str.startswith(DONOR_PREFIX).all()
    panel = agent_panel(grid_split(donor), AGENTS, 0, top=TOP)
    meta = json.loads(lb.synthetic_meta("oracle").read_text())
    assert meta["agents"]["donor_players"] == list(panel["player_id"]) and meta["agents"]["top"] == TOP
    assert meta["generator"]["workspace"] == str(donor.root.resolve())
    main_rows = grid_split(donor).main
    best = main_rows.groupby("player_id")["score"].agg(["mean", "count"]).query("count >= 6")["mean"].idxmax()
    assert panel["player_id"].iloc[-1] == best  # the top agent is the population's strongest
    m = maps[len(maps) // 2]  # one map's rows are the world's motion model's plays of those players, by hand
    want = [
        float(r.score)
        for _, _, _, res_ in world_panel_plays(world_players(ModelHome(donor)), panel["player_id"], beatmap(m), m, 0)
        for r in res_
    ]
    got = rows[rows["map_id"] == m].set_index("player_id")["score"]
    np.testing.assert_allclose([got[DONOR_PREFIX + p] for p in panel["player_id"]], want, atol=1e-7)


def test_a_rerun_resumes_from_its_shards_and_gives_the_same_rows(board):
    _, lb, req, res = board
    before = lb.synthetic_csv("oracle").read_bytes()
    shards = sorted(lb.synthetic_runs("oracle").rglob("*.npz"))
    assert res["shards_run"] == len(shards) > 1
    assert generate(lb, req, progress=False)["shards_run"] == 0
    shards[1].unlink()  # a run killed before this shard was written
    assert generate(lb, req, progress=False)["shards_run"] == 1
    assert lb.synthetic_csv("oracle").read_bytes() == before


def test_the_cli_says_what_played(board, capsys):
    donor, lb, _, _ = board
    argv = ["generate", "--workspace", str(lb.root), "--generator", str(donor.root), "--synthetic", "oracle"]
    assert (
        main([*argv, "--agents-per-map", str(AGENTS), "--top-agents", str(TOP), "--shard-size", "24", "--quiet"]) == 0
    )
    out = capsys.readouterr().out
    assert f"oracle: {AGENTS * len(workspace_maps(lb)[0])} jobs" in out and "the world's own motion model of" in out
    assert "(0 shards run now)" in out  # the fixture's run, resumed


def test_bad_requests_are_refused_before_anything_is_written(board, tmp_path):
    donor, lb, req, _ = board
    with pytest.raises(TableError, match="give --agents-per-map") as err:
        generate(lb, GenerateRequest(source="oracle", generator=str(donor.root)), progress=False)
    assert err.value.field == "--agents-per-map"
    with pytest.raises(TableError, match="give --agents-per-map"):
        GenerateRequest(source="oracle", top_agents=1).check()
    other = Workspace.at(shutil.copytree(lb.root, tmp_path / "lb2", ignore=shutil.ignore_patterns("synthetic")))
    with pytest.raises(WorkspaceError, match="no player traits") as err:  # a leaderboard has no traits to move
        generate(other, GenerateRequest(source="oracle", agents_per_map=2, generator=str(lb.root)), progress=False)
    assert err.value.field == "--generator" and not other.synthetic_dir.exists()


def test_held_out_maps_fit_takes_the_world_panel_only_when_named(board, tmp_path, capsys):
    _, lb, _, _ = board
    named = ["--synthetic", "oracle-agents,oracle-agents+map_features"]
    assert main(["fit", "--workspace", str(lb.root), *FIT, *named, "--out", str(tmp_path / "named")]) == 0
    models = set(pd.read_csv(tmp_path / "named" / "predictions.csv")["model"])
    assert {"fm:oracle-agents", "fm:oracle-agents+map_features", "map_features", "player_bias"} <= models
    capsys.readouterr()
    assert main(["fit", "--workspace", str(lb.root), *FIT, "--out", str(tmp_path / "default")]) == 0
    models = set(pd.read_csv(tmp_path / "default" / "predictions.csv")["model"])
    assert not any("oracle" in m for m in models) and "fm:map_features" in models
    assert "name it to fit it" in capsys.readouterr().err
