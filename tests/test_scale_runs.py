"""Scale-out of the oracle and of the experiment runs: one process, 2 forked workers and Ray write the same files.

The local runs are made first (module fixtures): the local pool refuses to fork a process connected to Ray, so
the one Ray instance of the module starts after them."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import copy_world
from test_cli_fit import make_workspace

from generator.world import WorldReader, oracle_scores
from psp.cli import main
from psp.generate import grid_pairs, grid_split
from psp.splits import paper_split, write_split
from psp.tables import load_scores
from psp.workspace import Workspace

# 3 population agents on every grid map beside the 5 grid pairs of the mini world: ≈ 20 pairs in ≈ 5 shards
ORACLE_ARGS = ["--synthetic", "oracle", "--agents-per-map", "3", "--shard-size", "4", "--quiet"]
FIT_ARGS = ["--synthetic", "K", "--seeds", "2", "--iters", "10", "--recommender-seeds", "0", "--quiet"]
TIMING = ("fit_seconds", "created")  # the only fields of metrics.json that may differ between runs


def _oracle_csv(ws: Path) -> bytes:
    return Workspace.at(ws).synthetic_csv("oracle").read_bytes()


def _shards(ws: Path) -> list[Path]:
    return sorted(Workspace.at(ws).synthetic_runs("oracle").rglob("shard-*.npz"))


def _untimed(obj):
    if isinstance(obj, dict):
        return {k: _untimed(v) for k, v in obj.items() if k not in TIMING}
    if isinstance(obj, list):
        return [_untimed(v) for v in obj]
    return obj


def _fit_outputs(out: Path) -> tuple[dict, bytes]:
    return _untimed(json.loads((out / "metrics.json").read_text())), (out / "predictions.csv").read_bytes()


@pytest.fixture(scope="module")
def oracle_ws(mini_world, tmp_path_factory) -> Path:
    """The mini world with its paper split (all the oracle needs: no player model)."""
    ws = copy_world(mini_world, tmp_path_factory.mktemp("oracle") / "ws")
    split = paper_split(load_scores(Workspace.at(ws).human_csv).human, seed=0)
    write_split(split, Workspace.at(ws).splits_dir / "paper")
    return ws


@pytest.fixture(scope="module")
def oracle_local(oracle_ws, tmp_path_factory) -> dict[int, Path]:
    out = {}
    for workers in (1, 2):
        ws = tmp_path_factory.mktemp(f"oracle-w{workers}") / "ws"
        shutil.copytree(oracle_ws, ws)
        assert main(["generate", "--workspace", str(ws), *ORACLE_ARGS, "--workers", str(workers)]) == 0
        out[workers] = ws
    return out


@pytest.fixture(scope="module")
def fit_ws(tmp_path_factory) -> Path:
    """A planted workspace (human and K rows) small enough for a fit of a few seconds."""
    return make_workspace(tmp_path_factory.mktemp("fit") / "WS", sources=("K",), n_players=80, n_maps=60)


@pytest.fixture(scope="module")
def fit_local(fit_ws, tmp_path_factory) -> dict[int, Path]:
    out = {}
    for workers in (1, 2):
        d = tmp_path_factory.mktemp(f"fit-w{workers}") / "out"
        assert main(["fit", "--workspace", str(fit_ws), *FIT_ARGS, "--out", str(d), "--workers", str(workers)]) == 0
        out[workers] = d
    return out


@pytest.fixture(scope="module")
def ray_instance(oracle_local, fit_local):
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'psp[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


# ---------------------------------------------------------------- the oracle


def test_oracle_shards_give_the_one_call_rows_with_any_worker_count(oracle_local):
    one, two = oracle_local[1], oracle_local[2]
    assert _oracle_csv(one) == _oracle_csv(two)
    assert len(_shards(one)) >= 3, "too few shards to show anything about their order"
    # the rows are those of one oracle_scores call over all pairs, to the bit
    rows = pd.read_csv(Workspace.at(one).synthetic_csv("oracle"), dtype={"player_id": str, "map_id": str})
    pairs = grid_pairs(grid_split(Workspace.at(one)), ("N", "R"))
    assert set(rows["exemplars"]) == {"own", "agent"} and len(rows) > len(pairs)
    whole = oracle_scores(WorldReader.open(Workspace.at(one).world_paths()), rows, seed=0)
    np.testing.assert_array_equal(rows["score"].to_numpy(), whole["score"].to_numpy())


def test_oracle_resumes_from_its_finished_shards(oracle_local, tmp_path, capsys):
    ws = tmp_path / "ws"
    shutil.copytree(oracle_local[1], ws)
    shards = _shards(ws)
    shards[1].unlink()
    (shards[0].parent / ".shard-00002.npz.tmp").write_bytes(b"half")  # what a killed writer leaves
    assert main(["generate", "--workspace", str(ws), *ORACLE_ARGS, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["shards_run"] == 1
    assert _oracle_csv(ws) == _oracle_csv(oracle_local[1]) and len(_shards(ws)) == len(shards)
    assert not list(shards[0].parent.glob(".*")), "a temporary was left in the run folder"


def test_bad_executor_input_fails_before_writing(oracle_ws, fit_ws, tmp_path, monkeypatch, capsys):
    import socket

    out = tmp_path / "out"
    assert main(["fit", "--workspace", str(fit_ws), *FIT_ARGS, "--out", str(out), "--workers", "0"]) == 1
    assert "--workers" in capsys.readouterr().err
    assert main(["fit", "--workspace", str(fit_ws), *FIT_ARGS, "--out", str(out), "--address", "h:1"]) == 1
    assert "needs the ray backend" in capsys.readouterr().err
    with socket.socket() as sock:  # a port nobody listens on: bind, note it, close
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    assert (
        main(
            [
                "fit",
                "--workspace",
                str(fit_ws),
                *FIT_ARGS,
                "--out",
                str(out),
                "--backend",
                "ray",
                "--address",
                f"127.0.0.1:{port}",
            ]
        )
        == 1
    )
    assert f"cannot reach a Ray cluster at 127.0.0.1:{port} within 10 s" in capsys.readouterr().err
    ws = tmp_path / "ws"
    shutil.copytree(oracle_ws, ws)
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError, as when the extra is missing
    for argv in (
        ["fit", "--workspace", str(fit_ws), *FIT_ARGS, "--out", str(out)],
        ["generate", "--workspace", str(ws), *ORACLE_ARGS],
    ):
        assert main([*argv, "--backend", "ray"]) == 1
        assert "pip install 'psp[ray]'" in capsys.readouterr().err
    assert not out.exists() and not (ws / "synthetic").exists()


def test_cuda_jobs_ask_ray_for_a_gpu_and_refuse_forked_workers(monkeypatch):
    """GPU-aware placement without a GPU: the Backend each command builds when CUDA is asked for."""
    import torch

    import psp.experiment
    from generator.errors import ExecutorError
    from generator.executor import Backend
    from psp.experiment import fit_backend
    from psp.generate import GenerateRequest

    for source in ("K", "oracle"):
        assert GenerateRequest(source=source, backend="ray", device="cuda").executor().gpus_per_job == 1
        assert GenerateRequest(source=source, backend="ray").executor().gpus_per_job == 0
    assert fit_backend(Backend("ray"), "cpu").gpus_per_job == 0
    monkeypatch.setattr(psp.experiment, "default_device", lambda device=None: torch.device("cuda"))
    assert fit_backend(Backend("ray", workers=2), None).gpus_per_job == 1
    assert fit_backend(Backend(), None) == Backend()  # one process: CUDA as before
    with pytest.raises(ExecutorError, match="forked local workers"):
        fit_backend(Backend(workers=2), "cuda")


def test_oracle_on_ray_writes_the_local_rows(oracle_ws, oracle_local, ray_instance, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(oracle_ws, ws)
    assert main(["generate", "--workspace", str(ws), *ORACLE_ARGS, "--backend", "ray"]) == 0
    assert _oracle_csv(ws) == _oracle_csv(oracle_local[1])
    for a, b in zip(_shards(ws), _shards(oracle_local[1]), strict=True):
        assert a.name == b.name and np.array_equal(np.load(a)["score"], np.load(b)["score"])


# ---------------------------------------------------------------- the experiment runs


def test_fit_with_two_workers_writes_the_one_process_files(fit_local):
    m1, p1 = _fit_outputs(fit_local[1])
    m2, p2 = _fit_outputs(fit_local[2])
    assert p1 == p2 and m1 == m2
    assert {"fm:none", "fm:K"} <= set(m1["configs"]) and len(list((fit_local[1] / "runs").rglob("run.json"))) == 4
    assert not list((fit_local[2] / "runs").rglob(".*")), "a temporary run folder was left"


def test_fit_on_ray_writes_the_one_process_files(fit_ws, fit_local, ray_instance, tmp_path):
    out = tmp_path / "out"
    assert main(["fit", "--workspace", str(fit_ws), *FIT_ARGS, "--out", str(out), "--backend", "ray"]) == 0
    assert _fit_outputs(out) == _fit_outputs(fit_local[1])
    # a rerun on the local backend resumes every run Ray wrote (same fingerprints) and changes nothing
    assert main(["fit", "--workspace", str(fit_ws), *FIT_ARGS, "--out", str(out)]) == 0
    assert _fit_outputs(out) == _fit_outputs(fit_local[1])
    assert all(json.loads(p.read_text())["fingerprint"] for p in (out / "runs").rglob("run.json"))
