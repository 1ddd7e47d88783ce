"""psp generate --synthetic P: physics-tracked world plays → P.csv, sharded and resumable."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest
from conftest import copy_world

from psp.agents import EXPERT, REFERENCE_PLAYERS, expert_panel, expert_players
from psp.cli import main
from psp.physics_generate import PhysicsRequest, plan_physics
from psp.playermodel import workspace_split
from psp.workspace import Workspace

ARGS = ["--synthetic", "P", "--shard-size", "3", "--workers", "1", "--quiet"]
PAIRS = ["--from", "human", "--physics", "pairs", "--grid", "R"]


@pytest.fixture(scope="module")
def split_ws(mini_world, tmp_path_factory):
    ws = copy_world(mini_world, tmp_path_factory.mktemp("phys") / "ws")
    workspace_split(Workspace.at(ws))
    return ws


def _p(ws) -> pd.DataFrame:
    return pd.read_csv(Workspace.at(ws).synthetic_csv("P"), dtype={"player_id": str, "map_id": str})


def test_paper_plan_is_three_seeded_experts_on_every_grid_map(split_ws):
    ws = Workspace.at(split_ws)
    split, _ = workspace_split(ws)
    jobs = plan_physics(ws, split, PhysicsRequest(origin="human", seed=3))
    maps = set(split.test["map_id"]) | set(split.train["map_id"])
    assert set(jobs["map_id"]) == maps and len(jobs) == REFERENCE_PLAYERS * len(maps)
    assert set(jobs["player_id"]) <= set(expert_players(split.main)) and jobs["player_id"].nunique() == 3
    assert jobs.equals(plan_physics(ws, split, PhysicsRequest(origin="human", seed=3)))


def test_pairs_rows_resume_and_score(split_ws):
    assert main(["generate", "--workspace", str(split_ws), *ARGS, *PAIRS, "--max-jobs", "4"]) == 0
    rows = _p(split_ws)
    ws = Workspace.at(split_ws)
    want = plan_physics(
        ws, workspace_split(ws)[0], PhysicsRequest(origin="human", mode="pairs", grid=("R",), max_jobs=4)
    )
    assert len(want) >= 2 and rows[["player_id", "map_id"]].equals(want[["player_id", "map_id"]])
    assert (rows["source"] == "P").all() and rows["score"].between(0, 1).all()
    assert (rows["hand_cm"] > 0).all() and rows["saturated"].between(0, 1).all()
    runs = list(Workspace.at(split_ws).synthetic_runs("P").glob("*/shard-*.npz"))
    stamps = {p: p.stat().st_mtime_ns for p in runs}
    assert main(["generate", "--workspace", str(split_ws), *ARGS, *PAIRS, "--max-jobs", "4"]) == 0
    assert {p: p.stat().st_mtime_ns for p in runs} == stamps  # finished shards are kept, not rerun
    pd.testing.assert_frame_equal(_p(split_ws), rows)


def test_human_pairs_on_n_would_leak_and_are_refused(split_ws, capsys):
    assert main(["generate", "--workspace", str(split_ws), *ARGS, "--from", "human", "--physics", "pairs"]) == 1
    assert "leak" in capsys.readouterr().err


def test_from_defaults_to_k_and_says_what_to_run_without_k_rows(split_ws, tmp_path, capsys):
    from psp.physics_generate import resolve_origin

    ws = Workspace.at(split_ws)
    assert not ws.synthetic_meta("K").exists()
    assert main(["generate", "--workspace", str(split_ws), *ARGS]) == 1
    err = capsys.readouterr().err
    assert "no K rows" in err and "--synthetic K --experts 3" in err and "--from human" in err
    assert resolve_origin(ws, "human") == "human"
    other = Workspace.at(tmp_path / "ws")
    other.synthetic_meta("K").parent.mkdir(parents=True)
    other.synthetic_meta("K").write_text("{}")
    assert resolve_origin(other, None) == "K"


def test_from_k_without_k_rows_is_a_clear_error(split_ws, capsys):
    assert main(["generate", "--workspace", str(split_ws), *ARGS, "--from", "K", "--physics", "pairs"]) == 1
    assert "K.json" in capsys.readouterr().err
    assert main(["generate", "--workspace", str(split_ws), *ARGS, "--from", "K"]) == 1
    assert "K.json" in capsys.readouterr().err


def test_from_k_paper_plan_needs_the_expert_panel(split_ws, tmp_path, capsys):
    from psp.splits import split_fingerprint

    ws = shutil.copytree(split_ws, tmp_path / "ws")
    split, _ = workspace_split(Workspace.at(ws))
    meta = Workspace.at(ws).synthetic_meta("K")
    meta.parent.mkdir(parents=True, exist_ok=True)
    Workspace.at(ws).synthetic_csv("P").unlink(missing_ok=True)  # an earlier test's rows
    meta.write_text(json.dumps({"runs": [], "split": split_fingerprint(split)}))
    assert main(["generate", "--workspace", str(ws), *ARGS, "--from", "K"]) == 1
    err = capsys.readouterr().err
    assert "no expert reference players' rollouts" in err and "--experts 3" in err
    meta.write_text(json.dumps({"runs": [], "split": "another"}))
    assert main(["generate", "--workspace", str(ws), *ARGS, "--from", "K"]) == 1
    assert "another paper split" in capsys.readouterr().err
    assert main(["generate", "--workspace", str(ws), *ARGS, "--experts", "3"]) == 1
    assert "--experts belongs to --synthetic K" in capsys.readouterr().err
    assert not Workspace.at(ws).synthetic_csv("P").exists()


def test_k_plan_adds_the_expert_panel_on_every_grid_map_and_keeps_the_grid_rows(split_ws):
    from psp.generate import GenerateRequest, plan_jobs

    ws = Workspace.at(split_ws)
    split, _ = workspace_split(ws)
    base = plan_jobs(ws, GenerateRequest(n_traj=(4,), seed=2), split, None)
    jobs = plan_jobs(ws, GenerateRequest(n_traj=(4,), seed=2, experts=3), split, None)
    experts = jobs[jobs["exemplars"] == EXPERT]
    pd.testing.assert_frame_equal(jobs[jobs["exemplars"] == "own"].reset_index(drop=True), base)
    maps = set(split.test["map_id"]) | set(split.train["map_id"])
    panel = expert_panel(split, 3, 2)["player_id"]
    assert set(experts["player_id"]) == set(panel) and set(experts["map_id"]) == maps
    assert len(experts) == 3 * len(maps) and (experts["n_ref"] == 5).all() and (experts["n_traj"] == 4).all()
    assert not set(panel) & set(split.holdout_players) and set(panel) <= set(expert_players(split.main))


def test_map_effort_features_are_per_map_means(tmp_path):
    from generator.errors import TableError
    from psp.physics_generate import map_effort

    path = tmp_path / "P.csv"
    pd.DataFrame(
        {
            "player_id": ["a", "b", "a"],
            "map_id": ["m1", "m1", "m2"],
            "score": [0.5, 0.6, 0.7],
            "effort": [1.0, 3.0, 5.0],
            "energy": [10.0, 30.0, 50.0],
        }
    ).to_csv(path, index=False)
    eff = map_effort(path)
    assert eff.loc["m1", "p_effort"] == 2.0 and eff.loc["m2", "p_energy"] == 50.0
    pd.DataFrame({"map_id": ["m1"], "score": [0.5]}).to_csv(path, index=False)
    with pytest.raises(TableError, match="effort"):
        map_effort(path)


def test_two_workers_and_ray_track_to_the_same_rows(split_ws, tmp_path):
    """P's shards through the executor: 2 forked workers and a local Ray instance write the one-process rows."""
    runs = {}
    for name, extra in (("one", ["--workers", "1"]), ("two", ["--workers", "2"]), ("ray", ["--backend", "ray"])):
        ws = shutil.copytree(split_ws, tmp_path / name)  # the split comes along
        args = [
            "generate",
            "--workspace",
            str(ws),
            "--synthetic",
            "P",
            "--shard-size",
            "2",
            "--quiet",
            *PAIRS,
            "--max-jobs",
            "4",
            *extra,
        ]
        if name == "ray":
            ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'psp[ray]')")
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
            try:
                assert main(args) == 0
            finally:
                ray.shutdown()
        else:
            assert main(args) == 0
        runs[name] = _p(ws)
    pd.testing.assert_frame_equal(runs["one"], runs["two"])
    pd.testing.assert_frame_equal(runs["one"], runs["ray"])
