"""psp generate: the grid's K rows are reproducible, resumable after SIGKILL, use only other maps' exemplars,
and bad input fails cleanly with nothing written."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import copy_world, kill_one_ray_job, train_micro

from generator.model.cache import load_cache
from generator.model.train import load_model
from generator.rollout.grid import Variant, plan
from generator.rollout.rollout import emitted_poses, rollout_many
from generator.world import WorldReader
from psp.cli import main
from psp.generate import grid_pairs, grid_split, job_maker
from psp.workspace import Workspace

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(mini_world, tmp_path_factory):
    """A mini-world workspace with a micro player model (20 steps) and its paper split; read-only."""
    ws = copy_world(mini_world, tmp_path_factory.mktemp("gen") / "ws")
    train_micro(ws)
    return ws


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _k(ws: Path) -> pd.DataFrame:
    return pd.read_csv(Workspace.at(ws).synthetic_csv("K"), dtype={"player_id": str, "map_id": str})


ARGS = ["--n-traj", "4", "--shard-size", "3", "--quiet"]


def test_same_seed_same_rows_and_variants_side_by_side(trained, tmp_path):
    a, b = _copy(trained, tmp_path / "a"), _copy(trained, tmp_path / "b")
    assert main(["generate", "--workspace", str(a), "--n-ref", "0,5", *ARGS]) == 0
    assert (
        main(["generate", "--workspace", str(b), "--n-ref", "0,5", "--shard-size", "7", "--n-traj", "4", "--quiet"])
        == 0
    )
    ka, kb = _k(a), _k(b)
    pd.testing.assert_frame_equal(ka, kb)  # shard size changes nothing
    split = grid_split(Workspace.at(a))
    pairs = grid_pairs(split, ("N", "R"))
    assert len(ka) == 2 * len(pairs) and set(ka["n_ref"]) == {0, 5}
    assert list(ka.columns) == [
        "player_id",
        "map_id",
        "score",
        "source",
        "n_ref",
        "n_traj",
        "selection",
        "exemplars",
        "seed",
    ]
    assert (ka["source"] == "K").all() and ka["score"].between(0, 1).all()
    # a rerun adds nothing twice; another variant is merged beside the old rows
    assert main(["generate", "--workspace", str(a), "--n-ref", "1", *ARGS]) == 0
    kc = _k(a)
    assert len(kc) == 3 * len(pairs) and not kc.duplicated(["player_id", "map_id", "n_ref", "n_traj"]).any()
    pd.testing.assert_frame_equal(
        kc[kc["n_ref"] != 1].reset_index(drop=True), ka.reset_index(drop=True), check_like=True
    )
    c = _copy(trained, tmp_path / "c")
    assert main(["generate", "--workspace", str(c), "--n-ref", "0,5", "--seed", "1", *ARGS]) == 0
    assert not np.allclose(_k(c)["score"].to_numpy(), ka["score"].to_numpy())


def test_sigkill_then_resume_equals_an_uninterrupted_run(trained, tmp_path):
    whole, killed = _copy(trained, tmp_path / "whole"), _copy(trained, tmp_path / "killed")
    assert main(["generate", "--workspace", str(whole), "--shard-size", "2", "--n-traj", "4", "--quiet"]) == 0
    cmd = [
        sys.executable,
        "-m",
        "psp",
        "generate",
        "--workspace",
        str(killed),
        "--shard-size",
        "2",
        "--n-traj",
        "4",
        "--quiet",
    ]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = Workspace.at(killed).synthetic_runs("K")
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if len(list(runs.glob("*/shard-*.npz"))) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed; make the grid larger"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not Workspace.at(killed).synthetic_csv("K").exists()  # nothing half-written
    n_before = len(list(runs.glob("*/shard-*.npz")))
    assert main(["generate", "--workspace", str(killed), "--shard-size", "2", "--n-traj", "4", "--quiet"]) == 0
    pd.testing.assert_frame_equal(_k(killed), _k(whole))
    total = len(list(runs.glob("*/shard-*.npz")))
    assert total > n_before and not list(runs.glob("*/.*.tmp"))


def test_exemplars_never_from_the_target_map_and_shards_keep_the_trajectory(trained):
    ws = Workspace.at(trained)
    model, _ = load_model(ws.generator_paths().checkpoint)
    cache = load_cache(ws.generator_paths().cache)
    reader = WorldReader.open(ws.world_paths())
    maker = job_maker(cache, model, reader)
    pairs = grid_pairs(grid_split(ws), ("N", "R"))
    jobs = plan(pairs, [Variant(5, 2)], seed=0)
    rng = np.random.default_rng(0)
    used = 0
    for r in jobs.itertuples():
        _, plays = maker.exemplars(r.player_id, r.map_id, 5, rng)
        assert not (cache.map_ids[cache.map[plays]] == r.map_id).any()
        assert (cache.player_ids[cache.player[plays]] == r.player_id).all()
        assert len(set(plays.tolist())) == len(plays)
        used += len(plays)
    assert used > 0
    # the keyframes a shard keeps remake the emitted trajectory bit for bit
    job, _ = maker.job(next(jobs.iloc[:1].itertuples()))
    out = rollout_many(model, [job], Variant(5, 2).config())[0]
    again = emitted_poses(out.start, out.keyframes, model.cfg.chunk, model.cfg.stride, job.height)
    assert np.array_equal(again, out.poses)


def test_skill_rank_is_the_exemplars_percentile_on_their_maps(trained):
    """A skill-matched job keeps the candidate at the mean percentile of its exemplar plays among the train and
    ref plays of their maps (0.5 without exemplars); a best-of-n job keeps the best (rank 1)."""
    ws = Workspace.at(trained)
    model, _ = load_model(ws.generator_paths().checkpoint)
    cache = load_cache(ws.generator_paths().cache)
    maker = job_maker(cache, model, WorldReader.open(ws.world_paths()))
    pool = maker.sampler.refs
    jobs = plan(
        grid_pairs(grid_split(ws), ("N", "R")), [Variant(5, 2, "skill"), Variant(0, 2, "skill"), Variant(5, 2)], seed=0
    )
    ranks = {}
    for r in jobs.itertuples():
        job, used = maker.job(r)
        ranks.setdefault((r.n_ref, r.selection), []).append(job.rank)
        if r.selection == "best":
            assert job.rank == 1.0
        elif r.n_ref == 0:
            assert job.rank == 0.5 and used == 0
        else:
            _, plays = maker.exemplars(r.player_id, r.map_id, 5, np.random.default_rng([int(r.job_seed) % (2**63), 16]))
            want = [
                np.mean(
                    np.where(
                        cache.score[pool[cache.map[pool] == cache.map[p]]] < cache.score[p],
                        1.0,
                        np.where(cache.score[pool[cache.map[pool] == cache.map[p]]] == cache.score[p], 0.5, 0.0),
                    )
                )
                for p in plays
            ]
            assert job.rank == pytest.approx(np.mean(want))
    assert len(set(np.round(ranks[(5, "skill")], 6))) > 1  # players differ


def test_selection_flag_writes_best_and_skill_rows_and_fit_prefers_skill(trained, tmp_path, capsys):
    from psp.tables import select_synthetic

    ws = _copy(trained, tmp_path / "ws")
    assert main(["generate", "--workspace", str(ws), "--selection", "best,skill", *ARGS]) == 0
    k = _k(ws)
    assert set(k["selection"]) == {"best", "skill"}
    assert (k.groupby("selection").size() == len(grid_pairs(grid_split(Workspace.at(ws)), ("N", "R")))).all()
    assert set(select_synthetic(k)["selection"]) == {"skill"}
    assert set(select_synthetic(k, selection="best")["selection"]) == {"best"}
    assert main(["generate", "--workspace", str(ws), "--selection", "argmax", *ARGS]) != 0
    assert "--selection: unknown selection argmax" in capsys.readouterr().err


def test_bad_input_fails_cleanly(trained, mini_world, tmp_path, capsys):
    # no trained model
    bare = copy_world(mini_world, tmp_path / "bare")
    _copy(trained / "splits", bare / "splits")
    assert main(["generate", "--workspace", str(bare), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "checkpoint.pt" in err and "train-generator" in err
    assert not (bare / "synthetic").exists()
    # no split
    nosplit = _copy(trained, tmp_path / "nosplit")
    shutil.rmtree(nosplit / "splits")
    assert main(["generate", "--workspace", str(nosplit), "--quiet"]) == 1
    assert "split.json" in capsys.readouterr().err and not (nosplit / "synthetic").exists()
    # a checkpoint of another preset
    assert main(["generate", "--workspace", str(trained), "--preset", "cpu", "--quiet"]) == 1
    assert "preset" in capsys.readouterr().err
    # a checkpoint trained against another split (another world's fingerprint)
    other = _copy(trained, tmp_path / "other")
    meta = json.loads((other / "splits" / "paper" / "split.json").read_text())
    meta["holdout_players"] = meta["holdout_players"][1:]
    (other / "splits" / "paper" / "split.json").write_text(json.dumps(meta))
    assert main(["generate", "--workspace", str(other), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "checkpoint.pt" in err and "split" in err and not (other / "synthetic").exists()
    # bad values
    assert main(["generate", "--workspace", str(trained), "--n-ref", "a", "--quiet"]) == 1
    assert main(["generate", "--workspace", str(trained), "--grid", "X", "--quiet"]) == 1
    assert not (trained / "synthetic").exists()


def test_fit_refuses_k_rows_of_another_split(trained, tmp_path, capsys):
    ws = _copy(trained, tmp_path / "ws")
    assert main(["generate", "--workspace", str(ws), "--n-traj", "2", "--quiet"]) == 0
    meta = json.loads(Workspace.at(ws).synthetic_meta("K").read_text())
    assert meta["split"] and meta["rows"] == len(_k(ws))
    assert main(["fit", "--workspace", str(ws), "--synthetic", "K", "--seeds", "1", "--quiet"]) == 0
    assert (
        main(["fit", "--workspace", str(ws), "--synthetic", "K", "--seeds", "1", "--quiet", "--holdout-maps", "0.2"])
        == 1
    )
    assert "another paper split" in capsys.readouterr().err


def test_local_workers_and_ray_write_the_same_rows(trained, tmp_path):
    """The executor seam: shards run by 2 forked workers, or as Ray tasks on a local 2-CPU instance with one
    worker killed mid-shard, give the rows and keyframes of the one-process run (a job's rows depend on its seed
    only; a killed task is retried and leaves no half-written shard)."""
    args = ["--n-ref", "5", "--max-jobs", "6", "--n-traj", "4", "--shard-size", "3", "--quiet"]
    one, two, rayed = (_copy(trained, tmp_path / n) for n in ("one", "two", "ray"))
    assert main(["generate", "--workspace", str(one), *args]) == 0
    assert main(["generate", "--workspace", str(two), *args, "--workers", "2"]) == 0
    pd.testing.assert_frame_equal(_k(one), _k(two))
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'psp[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    killed, stop = [], threading.Event()  # a worker SIGKILLed mid-shard: Ray retries its task
    killer = threading.Thread(target=kill_one_ray_job, args=(killed, stop), daemon=True)
    killer.start()
    try:
        assert main(["generate", "--workspace", str(rayed), *args, "--backend", "ray"]) == 0
    finally:
        stop.set()
        killer.join(timeout=5)
        ray.shutdown()
    assert killed, "no Ray worker was seen running a shard, so none was killed"
    assert not list(Workspace.at(rayed).synthetic_runs("K").rglob(".*")), "a dead worker's temp file was left"
    pd.testing.assert_frame_equal(_k(one), _k(rayed))
    assert len(_k(one)) >= 5  # 6 jobs (two pairs may share a row key only if equal)
    shards = {w: sorted(Workspace.at(w).synthetic_runs("K").rglob("shard-*.npz")) for w in (one, two, rayed)}
    assert len(shards[one]) == 2
    for a, b, c in zip(shards[one], shards[two], shards[rayed]):  # the kept keyframes too, not just scores
        with np.load(a) as za, np.load(b) as zb, np.load(c) as zc:
            assert set(za.files) == set(zb.files) == set(zc.files)
            for key in za.files:
                assert np.array_equal(za[key], zb[key]) and np.array_equal(za[key], zc[key]), key
