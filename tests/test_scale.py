"""Scale-out: the executor seam (local pool, Ray) writes the same world files; Ray's failures are clear.

One local Ray instance with 2 workers serves the whole module (starting one costs ~8 s)."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import kill_one_ray_job

from generator.errors import ExecutorError
from generator.executor import Backend, check_reachable, run_jobs
from generator.world import WorldPaths, build_world, preset
from psp.cli import main

KILL_CFG = dict(n_songs=24, n_players=40, maps_per_chunk=1)  # 74 one-map chunks: time to kill one mid-run


def paths_in(root: Path) -> WorldPaths:
    return WorldPaths(
        root / "world" / "maps",
        root / "world" / "plays",
        root / "world" / "players.csv",
        root / "world" / "maps.csv",
        root / "scores" / "human.csv",
        root / "manifest.json",
    )


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _square(context, job):
    return context["k"] * job * job


def _fail_on_three(context, job):
    if job == 3:
        raise ExecutorError(f"job {job} is bad", field="job")
    return job


# ---------------------------------------------------------------- the seam, without Ray


@pytest.mark.parametrize("workers", [1, 2])
def test_local_backend_maps_in_job_order_and_reports_progress(workers):
    seen = []
    out = run_jobs(_square, {"k": 2}, range(7), Backend(workers=workers), on_done=lambda i, r: seen.append(i))
    assert out == [2 * j * j for j in range(7)] and sorted(seen) == list(range(7))


def test_local_pool_raises_the_jobs_own_error():
    with pytest.raises(ExecutorError, match="job 3 is bad"):
        run_jobs(_fail_on_three, None, range(6), Backend(workers=2))


def _die(context, job):
    os.kill(os.getpid(), signal.SIGKILL)


def test_local_pool_worker_death_is_an_error_not_a_hang():
    t0 = time.time()
    with pytest.raises(ExecutorError, match="worker process died"):
        run_jobs(_die, None, range(3), Backend(workers=2))
    assert time.time() - t0 < 30


def _sigterm_is_default(context, job):
    return signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_local_workers_end_on_terminate_whatever_handler_the_caller_installed():
    # torch's elastic launcher, test runners and services install SIGTERM handlers; a forked worker that kept one
    # could outlive the driver's terminate() and hang its join
    old = signal.signal(signal.SIGTERM, lambda *_: None)
    try:
        assert run_jobs(_sigterm_is_default, None, range(4), Backend("local", workers=2)) == [True] * 4
    finally:
        signal.signal(signal.SIGTERM, old)


def test_bad_backends_are_clear_errors():
    with pytest.raises(ExecutorError, match="unknown backend 'dask'"):
        Backend("dask").validate()
    with pytest.raises(ExecutorError, match="needs the ray backend"):
        Backend("local", address="h:1").validate()
    with pytest.raises(ExecutorError, match="workers"):
        Backend(workers=0).validate()


def test_two_local_workers_write_the_same_world_as_one(tmp_path):
    build_world(preset("micro"), 0, paths_in(tmp_path / "one"), progress=False, workers=1)
    build_world(preset("micro"), 0, paths_in(tmp_path / "two"), progress=False, workers=2)
    assert tree_bytes(tmp_path / "one") == tree_bytes(tmp_path / "two")


def test_ray_backend_without_ray_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError, as when not installed
    code = main(["world", "--scale", "micro", "--out", str(tmp_path / "w"), "--backend", "ray", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "pip install 'psp[ray]'" in err, err
    assert not (tmp_path / "w" / "world").exists()


def test_unreachable_address_fails_in_time_naming_it(tmp_path, capsys):
    import socket

    with socket.socket() as s:  # a port nobody listens on: bind, note it, close
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.time()
    with pytest.raises(ExecutorError, match=f"127.0.0.1:{port}"):
        check_reachable(f"127.0.0.1:{port}", timeout_s=2.0)
    assert time.time() - t0 < 2.0
    with pytest.raises(ExecutorError, match="expected a Ray address"):
        check_reachable("no-port-here")
    code = main(
        [
            "world",
            "--scale",
            "micro",
            "--out",
            str(tmp_path / "w"),
            "--backend",
            "ray",
            "--address",
            f"127.0.0.1:{port}",
            "--quiet",
        ]
    )
    assert code == 1 and f"127.0.0.1:{port}" in capsys.readouterr().err
    assert not (tmp_path / "w" / "world").exists()  # checked before anything is written


# ---------------------------------------------------------------- Ray


@pytest.fixture(scope="module")
def local_micro(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("local-micro")
    assert main(["world", "--scale", "micro", "--out", str(root), "--workers", "2", "--quiet"]) == 0
    return root


@pytest.fixture(scope="module")
def local_kill_world(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("local-kill")
    assert build_world(preset("micro", **KILL_CFG), 0, paths_in(root), progress=False, workers=2)["complete"]
    return root


@pytest.fixture(scope="module")
def ray_instance(local_micro, local_kill_world):
    """One Ray instance for the module, started after the local reference worlds: the local pool refuses
    to fork a process connected to Ray."""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'psp[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    from ray import cloudpickle  # this module's job functions travel by value: workers cannot import tests/

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    ray.shutdown()


def test_ray_maps_jobs_and_raises_the_jobs_own_error(ray_instance):
    assert run_jobs(_square, {"k": 3}, range(5), Backend("ray")) == [3 * j * j for j in range(5)]
    with pytest.raises(ExecutorError, match="job 3 is bad"):
        run_jobs(_fail_on_three, None, range(5), Backend("ray"))


def test_psp_world_on_ray_writes_the_local_files(local_micro, ray_instance, tmp_path):
    on_ray = tmp_path / "ray"
    assert main(["world", "--scale", "micro", "--out", str(on_ray), "--backend", "ray", "--quiet"]) == 0
    a, b = tree_bytes(local_micro), tree_bytes(on_ray)
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []


def test_the_local_pool_refuses_to_fork_a_ray_connected_process(ray_instance):
    with pytest.raises(ExecutorError, match="cannot fork"):
        run_jobs(_square, {"k": 1}, range(3), Backend(workers=2))


def test_a_killed_ray_worker_is_retried_to_the_same_world(local_kill_world, ray_instance, tmp_path):
    root = tmp_path / "killed"
    killed, stop = [], threading.Event()
    killer = threading.Thread(target=kill_one_ray_job, args=(killed, stop), daemon=True)
    killer.start()
    try:
        man = build_world(
            preset("micro", **KILL_CFG), 0, paths_in(root), progress=False, backend=Backend("ray", max_retries=3)
        )
    finally:
        stop.set()
        killer.join(timeout=5)
    assert killed, "no Ray worker was seen running a job, so none was killed"
    assert man["complete"]
    assert not [p for p in (root / "world").rglob(".*")], "a dead worker's temp file was left behind"
    a, b = tree_bytes(root), tree_bytes(local_kill_world)
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []
