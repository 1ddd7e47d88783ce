"""The paper's plan for P rows: a seeded panel of 3 expert reference players rolled out by the player model on
every map of N ∪ R (psp generate --synthetic K --experts 3), their K trajectories tracked by the MuJoCo body
(--synthetic P --from K), and psp fit's configurations P and KP using those rows on the maps of N ∪ R, never a
test pair itself.

Fast checks on hand-built splits and planted workspaces, and one end-to-end run on the mini world with a micro
player model (its grid has 5 maps: 10–24 s on 2 shared cores, the mini world's build included, so it is not
marked slow)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import copy_world, panel_split, train_micro
from test_cli_fit import make_workspace

from generator.errors import TableError
from psp.agents import EXPERT, expert_panel, expert_players
from psp.cli import main
from psp.experiment import training_rows
from psp.physics_generate import load_p_rows
from psp.splits import Split, read_split
from psp.tables import planted_tables, select_synthetic
from psp.workspace import Workspace

VARIANT = dict(n_ref=5, n_traj=32, selection="best")


def _split() -> Split:
    """80 main players p00..p79 of rising skill (no noise: the top 5 % are exactly p76..p79) on 8 maps;
    held-out players h1, h2; N = (h1, n1), (h2, n2); R on maps r1, r2."""
    return panel_split(80)


def test_expert_panel_is_three_seeded_experts_and_never_held_out():
    split = _split()
    assert list(expert_players(split.main)) == ["p76", "p77", "p78", "p79"]
    a = expert_panel(split, 3, 0)
    pd.testing.assert_frame_equal(a, expert_panel(split, 3, 0))
    assert len(a) == 3 and set(a["player_id"]) <= {"p76", "p77", "p78", "p79"}
    assert list(a["player_id"]) == sorted(a["player_id"]) and not set(a["player_id"]) & set(split.holdout_players)
    skill = split.main.groupby("player_id")["score"].mean()
    assert np.allclose(a["skill"], skill[a["player_id"]].to_numpy())
    assert len({tuple(expert_panel(split, 3, s)["player_id"]) for s in range(8)}) > 1  # the seed draws
    with pytest.raises(TableError, match="5 expert reference players asked for, but only 4"):
        expert_panel(split, 5, 0)
    with pytest.raises(TableError, match="--experts >= 1"):
        expert_panel(split, 0, 0)


def _rows(pairs, source="P", exemplars="own", **extra) -> pd.DataFrame:
    return pd.DataFrame(pairs, columns=["player_id", "map_id"]).assign(
        score=0.5, source=source, **VARIANT, exemplars=exemplars, **extra
    )


def test_reference_rows_join_on_the_grid_maps_and_never_on_a_test_pair():
    split = _split()
    experts = ["p77", "p78", "p79"]
    grid = [(p, m) for p in experts for m in ("n1", "n2", "r1", "r2")]
    # + a map outside the grid and a row on a test pair itself: both must stay out
    refs = _rows(grid + [("p79", "m00"), ("h2", "n2")], exemplars=EXPERT)
    k = _rows([("h1", "n1"), ("h2", "n2"), ("h1", "r1"), ("h2", "r1"), ("h1", "r2")], source="K")
    pairs = lambda f: set(map(tuple, f[["player_id", "map_id"]].to_numpy()))  # noqa: E731
    p = training_rows(split, k, "P", references=refs)
    assert pairs(p[p["source"] == "P"]) == set(grid) and (p[p["source"] != "P"]["source"] == "human").all()
    kp = training_rows(split, k, "KP", references=refs)
    assert pairs(kp[kp["source"] == "P"]) == set(grid) and pairs(kp[kp["source"] == "K"]) == pairs(k)
    pd.testing.assert_frame_equal(training_rows(split, k, "K", references=refs), training_rows(split, k, "K"))
    assert not (training_rows(split, k, "K-agents", k, references=refs)["source"] == "P").any()


def _p_csv(path, frame: pd.DataFrame):
    frame.to_csv(path, index=False)
    return path


def test_p_rows_are_parted_by_plan(tmp_path):
    experts = [(p, m) for p in ("p77", "p78") for m in ("n1", "r1")]
    paper = _rows(experts, exemplars=EXPERT, mode="paper", origin="K", seed=0)
    got = load_p_rows(_p_csv(tmp_path / "a.csv", paper), n_ref=5)
    assert got.pairs is None and got.left_out == 0 and len(got.references) == 4
    assert got.info() == {
        "rows": 4,
        "n_ref": 5,
        "n_traj": 32,
        "selection": "best",
        "plan": "paper",
        "players": ["p77", "p78"],
    }
    with pytest.raises(TableError, match="n_ref 1"):
        load_p_rows(tmp_path / "a.csv", n_ref=1)
    own = _rows([("h1", "n1"), ("h2", "r1")], mode="pairs", origin="K", seed=0)
    got = load_p_rows(_p_csv(tmp_path / "b.csv", own), n_ref=5)
    assert got.references is None and len(got.pairs) == 2 and got.info()["plan"] == "pairs"
    human = pd.DataFrame(experts, columns=["player_id", "map_id"]).assign(
        score=0.5, source="P", seed=0, origin="human", mode="paper"
    )
    got = load_p_rows(_p_csv(tmp_path / "c.csv", human), n_ref=5)
    assert got.pairs is None and got.references is None and got.left_out == 4
    plain = load_p_rows(_p_csv(tmp_path / "d.csv", human.drop(columns=["mode", "origin"])), n_ref=5)
    assert len(plain.pairs) == 4 and plain.references is None  # a table without plans: pair rows
    with pytest.raises(TableError, match="unknown plan 'grid'"):
        load_p_rows(_p_csv(tmp_path / "e.csv", human.assign(mode="grid")), n_ref=5)


def _planted_ws(root):
    make_workspace(root, sources=("K",))
    p = planted_tables(n_players=150, n_maps=100, density=0.4, seed=0)[1].frame.drop(columns="truth")
    p = p[p.source == "P"]
    experts = p["player_id"].value_counts().index[:3]  # three players with many maps
    refs = p[p["player_id"].isin(experts)].assign(seed=0, origin="K", mode="paper", **VARIANT, exemplars=EXPERT)
    refs.to_csv(root / "synthetic" / "P.csv", index=False)
    return root, refs


def test_fit_uses_the_paper_plan_rows_and_refuses_fresh_world_plays(tmp_path, capsys):
    ws, refs = _planted_ws(tmp_path / "WS")
    args = [
        "fit",
        "--workspace",
        str(ws),
        "--seeds",
        "1",
        "--model",
        "sgd",
        "--epochs",
        "10",
        "--recommender-seeds",
        "0",
        "--quiet",
    ]
    assert main([*args, "--synthetic", "K,P,KP"]) == 0
    assert "P rows: the paper's plan" in capsys.readouterr().out
    m = json.loads((ws / "fit" / "metrics.json").read_text())
    split = read_split(ws / "splits" / "paper")
    maps = set(split.test["map_id"]) | set(split.train["map_id"])
    test = set(map(tuple, split.test[["player_id", "map_id"]].to_numpy()))
    on_grid = refs[refs["map_id"].isin(maps)]
    used = sum(t not in test for t in map(tuple, on_grid[["player_id", "map_id"]].to_numpy()))
    assert used > 0 and m["configs"]["fm:P"]["n_train"] == len(split.train) + used
    assert m["configs"]["fm:KP"]["n_train"] == m["configs"]["fm:K"]["n_train"] + used
    assert m["meta"]["synthetic"]["P"]["plan"] == "paper" and "player_sim:P" not in m["configs"]
    assert m["meta"]["synthetic"]["P"]["players"] == sorted(refs["player_id"].unique())
    fresh = refs.drop(columns=["n_ref", "n_traj", "selection", "exemplars"]).assign(origin="human")
    fresh.to_csv(ws / "synthetic" / "P.csv", index=False)
    assert main([*args, "--synthetic", "P", "--out", str(tmp_path / "o")]) == 1
    assert "oracle's information" in capsys.readouterr().err and not (tmp_path / "o").exists()


# --- end to end: mini world, micro player model, K with the expert panel, P tracked from it, a fit ----------


@pytest.fixture(scope="module")
def paper_plan(mini_world, tmp_path_factory):
    ws = copy_world(mini_world, tmp_path_factory.mktemp("paperplan") / "ws")
    train_micro(ws)
    assert (
        main(["generate", "--workspace", str(ws), "--experts", "3", "--n-traj", "4", "--shard-size", "16", "--quiet"])
        == 0
    )
    assert (
        main(
            [
                "generate",
                "--workspace",
                str(ws),
                "--synthetic",
                "P",
                "--from",
                "K",
                "--shard-size",
                "8",
                "--workers",
                "2",
                "--quiet",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "fit",
                "--workspace",
                str(ws),
                "--synthetic",
                "K,P,KP",
                "--seeds",
                "1",
                "--model",
                "sgd",
                "--epochs",
                "10",
                "--recommender-seeds",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    return ws


def test_paper_plan_end_to_end(paper_plan):
    from generator.physics.play import track_and_score
    from generator.rollout.grid import shard_path
    from generator.rollout.rollout import emitted_poses
    from generator.world import WorldReader
    from psp.generate import grid_split

    ws = Workspace.at(paper_plan)
    split = grid_split(ws)
    panel = json.loads(ws.synthetic_meta("K").read_text())["experts"]
    assert panel["n"] == 3 and panel["players"] == list(expert_panel(split, 3, 0)["player_id"])
    assert not set(panel["players"]) & set(split.holdout_players)
    maps = set(split.test["map_id"]) | set(split.train["map_id"])
    grid = {(p, m) for p in panel["players"] for m in maps}
    k = pd.read_csv(ws.synthetic_csv("K"), dtype={"player_id": str, "map_id": str})
    assert set(map(tuple, k.loc[k["exemplars"] == EXPERT, ["player_id", "map_id"]].to_numpy())) == grid
    assert len(select_synthetic(k)) == len(split.holdout_pairs.drop_duplicates())  # the paper's K rows as before
    p = pd.read_csv(ws.synthetic_csv("P"), dtype={"player_id": str, "map_id": str})
    assert len(p) == len(grid) and set(map(tuple, p[["player_id", "map_id"]].to_numpy())) == grid
    assert (p["mode"] == "paper").all() and (p["origin"] == "K").all() and (p["exemplars"] == EXPERT).all()
    assert p["score"].between(0, 1).all() and (p["hand_cm"] > 0).all()
    # one row re-tracked from the K shard by hand: P tracks exactly that expert's K trajectory
    row = p.iloc[0]
    run = json.loads(ws.synthetic_meta("K").read_text())["runs"][-1]
    d = ws.synthetic_runs("K") / run
    jobs = pd.read_csv(d / "jobs.csv", dtype={"player_id": str, "map_id": str})
    j = int(
        np.flatnonzero(
            (jobs["player_id"] == row.player_id) & (jobs["map_id"] == row.map_id) & (jobs["exemplars"] == EXPERT)
        )[0]
    )
    with np.load(shard_path(d, j // 16)) as z:
        i = int(np.flatnonzero(z["job"] == j)[0])
        kf, start = z["keyframes"][z["kf_off"][i] : z["kf_off"][i + 1]], z["start"][i]
    cfg = json.loads(ws.generator_paths().config.read_text())["model"]
    reader = WorldReader.open(ws.world_paths())
    h = float(reader.players.set_index(reader.players["player_id"].astype(str)).loc[row.player_id, "height"])
    poses = emitted_poses(start, kf, int(cfg["chunk"]), int(cfg["stride"]), h)
    bm = reader.beatmap(row.map_id)
    got = track_and_score(bm, poses[None], np.arange(len(poses)) / 60.0, np.array([h]), [row.player_id], row.map_id)[0]
    assert got["score"] == pytest.approx(row.score, abs=1e-6) and got["hand_cm"] == pytest.approx(row.hand_cm)
    assert got["outcome"].shape == (len(bm.notes),) and set(got["outcome"].tolist()) <= {0, 1, 2}
    shards = {f: f.stat().st_mtime_ns for f in ws.synthetic_runs("P").glob("*/shard-*.npz")}
    assert (
        main(
            [
                "generate",
                "--workspace",
                str(paper_plan),
                "--synthetic",
                "P",
                "--from",
                "K",
                "--shard-size",
                "8",
                "--workers",
                "2",
                "--quiet",
            ]
        )
        == 0
    )  # a rerun resumes: nothing is tracked
    assert {f: f.stat().st_mtime_ns for f in shards} == shards
    pd.testing.assert_frame_equal(pd.read_csv(ws.synthetic_csv("P"), dtype={"player_id": str, "map_id": str}), p)
    m = json.loads((ws.fit_dir / "metrics.json").read_text())
    for name in ("fm:none", "fm:K", "fm:P", "fm:KP"):
        assert m["configs"][name]["n"] == len(split.test), name
    assert m["configs"]["fm:P"]["n_train"] == len(split.train) + len(grid)  # experts are never test pairs
    assert m["meta"]["synthetic"]["P"]["plan"] == "paper"
