"""A leaderboard (a world exported with per-note outcomes and ingested: no motion) played by another workspace's
player model and agent panel: psp generate --generator, the manifest link, psp fit --split maps --synthetic
K-agents, psp playtest --observed, cold-start rollouts with a donor. Slow (a micro model trained for 20 steps, the
panel on every map: about a minute of CPU); the fast checks are in tests/test_donor.py."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from conftest import copy_world, train_micro

from generator.io import file_digest
from generator.model.checkpoint import load_checkpoint
from psp.agents import AGENT
from psp.cli import main
from psp.coldstart import read_new_maps, roll_new_maps
from psp.donor import DONOR_PREFIX, workspace_maps
from psp.leaderboard.export import export_leaderboard
from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard
from psp.workspace import Workspace

pytestmark = pytest.mark.slow

K_ARGS = ["--n-traj", "2", "--no-trajectories", "--quiet"]
AGENTS = 3


@pytest.fixture(scope="module")
def linked(mini_world, tmp_path_factory):
    """(donor world with a micro model, the leaderboard made of the same world's plays, the export) after
    psp generate --workspace LB --generator DONOR --agents-per-map 3."""
    root = tmp_path_factory.mktemp("donor")
    donor = copy_world(mini_world, root / "world")
    train_micro(donor)
    exp = export_leaderboard(mini_world, root / "export", seed=0)
    lb = ingest_leaderboard(LeaderboardRequest(exp.scores, [exp.maps_dir], root / "lb", exp.notes)).workspace
    assert (
        main(["generate", "--workspace", str(lb), "--generator", str(donor), "--agents-per-map", str(AGENTS), *K_ARGS])
        == 0
    )
    return Workspace.at(donor), Workspace.at(lb), exp


def test_the_donor_panel_plays_every_map_of_the_leaderboard_and_is_recorded(linked):
    donor, lb, _ = linked
    k = pd.read_csv(lb.synthetic_csv("K"), dtype={"player_id": str, "map_id": str})
    maps, _ = workspace_maps(lb)
    assert set(k["map_id"]) == set(maps) and len(k) == AGENTS * len(maps)  # unscored maps too
    assert (k["exemplars"] == AGENT).all() and k["player_id"].str.startswith(DONOR_PREFIX).all()
    meta = json.loads(lb.synthetic_meta("K").read_text())
    ck = donor.generator_paths().checkpoint
    assert meta["generator"]["checkpoint"] == file_digest(ck) == meta["model"]
    assert meta["generator"]["identity"] == load_checkpoint(ck)["identity"]  # the donor's world + split
    assert meta["split"] is None and set(meta["agents"]["players"]) == set(k["player_id"])
    assert [DONOR_PREFIX + p for p in meta["agents"]["donor_players"]] == meta["agents"]["players"]
    assert lb.generator_link()["workspace"] == str(donor.root.resolve())
    assert lb.read_manifest()["kind"] == "psp-leaderboard"


def test_the_link_is_used_without_the_flag_and_bad_requests_are_refused(linked, capsys):
    _, lb, _ = linked
    capsys.readouterr()
    assert main(["generate", "--workspace", str(lb.root), "--agents-per-map", str(AGENTS), "--json", *K_ARGS]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["jobs"] == 0 and res["already_made"] == AGENTS * res["maps"]  # resumed, nothing twice
    for extra, why in (
        (["--agents-per-map", "0"], "give --agents-per-map"),
        (["--agents-per-map", "2", "--experts", "3"], "--experts needs the workspace's own"),
        (["--synthetic", "oracle"], "a donor world's motion model plays its agent panel"),  # needs agents
    ):
        flag = ["--generator", str(linked[0].root)] if "oracle" in extra else []
        assert main(["generate", "--workspace", str(lb.root), *flag, *extra, "--quiet"]) == 1
        assert why in capsys.readouterr().err
    assert (
        main(
            [
                "generate",
                "--workspace",
                str(lb.root),
                "--generator",
                str(lb.root / "nowhere"),
                "--agents-per-map",
                "2",
                "--quiet",
            ]
        )
        == 1
    )
    assert "donor workspace folder not found" in capsys.readouterr().err


def test_held_out_maps_fit_takes_the_donor_panel_rows(linked, tmp_path):
    _, lb, _ = linked
    out = tmp_path / "fit"
    assert (
        main(
            [
                "fit",
                "--workspace",
                str(lb.root),
                "--split",
                "maps",
                "--synthetic",
                "K-agents",
                "--model",
                "sgd",
                "--epochs",
                "5",
                "--seeds",
                "1",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    pred = pd.read_csv(out / "predictions.csv", dtype={"player_id": str})
    assert "fm:K-agents" in set(pred["model"])
    assert not pred["player_id"].str.startswith(DONOR_PREFIX).any()  # agents are never test pairs


def test_playtest_through_the_link_scores_observed_notes(linked, tmp_path, capsys):
    donor, lb, exp = linked
    notes = pd.read_csv(exp.notes, dtype={"map_id": str, "player_id": str})
    folder, diff = notes.groupby(["map_id", "difficulty"]).size().idxmax()  # the most observed map
    capsys.readouterr()
    assert (
        main(
            [
                "playtest",
                "--workspace",
                str(lb.root),
                "--map",
                str(exp.maps_dir / folder),
                "--difficulty",
                diff,
                "--agents",
                "2",
                "--observed",
                str(exp.notes),
                "--json",
                "--format",
                "html",
                "--out",
                str(tmp_path / "p.html"),
                "--quiet",
            ]
        )
        == 0
    )
    res = json.loads(capsys.readouterr().out)
    mine = notes[(notes["map_id"] == folder) & (notes["difficulty"] == diff)]
    assert res["generator"] == str(donor.root.resolve()) and res["agents"] == 2
    assert res["observed"]["rows"] == len(mine) and res["observed"]["matched"] == len(mine)
    assert "observed_auroc" in res and res["observed"]["failures"] == int((mine["good"] == 0).sum())
    assert (tmp_path / "p.html").exists()


def test_cold_start_rollouts_with_a_donor_keep_the_row_ids(linked, tmp_path):
    _, lb, exp = linked
    maps = read_new_maps(exp.maps_dir / sorted(p.name for p in exp.maps_dir.iterdir())[0])[:1]
    agent = json.loads(lb.synthetic_meta("K").read_text())["agents"]["players"][0]
    rows, made = roll_new_maps(lb, maps, {agent: AGENT}, n_traj=2)
    assert list(rows["player_id"]) == [agent] and list(made) == [(agent, maps[0].map_id)]
    again, made = roll_new_maps(lb, maps, {agent: AGENT}, n_traj=2)
    assert not made and again["score"].tolist() == rows["score"].tolist()  # cached by the donor's digest
