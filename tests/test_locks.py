"""Workspace locks (issue 28): one writing command per workspace, with real concurrent processes.

A holder process takes the lock through psp.locks (as ``psp`` would) and the second is a real ``python -m psp``:
it refuses naming the running command and its pid, waits with ``--wait``, recovers a lock whose holder was
``kill -9``-ed, and a worker the holder forks does not free the lock."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from generator.errors import WorkspaceError
from psp import locks

REPO = Path(__file__).resolve().parents[1]
ENV = {k: v for k, v in os.environ.items() if k != locks.ENV}
ENV["PYTHONPATH"] = str(REPO)

HOLDER = """
import os, sys, time
from psp.locks import workspace_lock
with workspace_lock(sys.argv[1], "psp generate --workspace WS --synthetic K"):
    if sys.argv[2] == "fork":
        if os.fork() == 0:          # a worker: inherits the held lock, outlives its parent
            time.sleep(600)
            os._exit(0)
    print("HELD", os.getpid(), flush=True)
    time.sleep(float(sys.argv[3]))
print("RELEASED", flush=True)
"""


def start_holder(ws: Path, seconds: float = 600, mode: str = "plain") -> subprocess.Popen:
    p = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(ws), mode, str(seconds)],
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=REPO,
        start_new_session=True,
    )
    line = p.stdout.readline()
    assert line.startswith("HELD"), line
    return p


def psp(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "psp", *argv], capture_output=True, text=True, env=ENV, cwd=REPO, timeout=timeout
    )


def kill(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.kill()
    p.wait(timeout=30)


@pytest.fixture
def ws(tmp_path) -> Path:
    root = tmp_path / "ws"
    root.mkdir()
    (root / "manifest.json").write_text("{}")  # what makes a folder a workspace for the lock
    return root


def test_a_second_command_refuses_naming_the_running_one(ws):
    holder = start_holder(ws)
    try:
        rec = json.loads((ws / ".psp.lock.json").read_text())
        assert rec["pid"] == holder.pid and rec["command"].startswith("psp generate")
        r = psp("fit", "--workspace", str(ws))
        assert r.returncode == 1, r.stderr
        assert "workspace is in use by `psp generate --workspace WS --synthetic K`" in r.stderr
        assert f"pid {holder.pid}" in r.stderr and "--wait" in r.stderr and "Traceback" not in r.stderr
    finally:
        kill(holder)


def test_wait_lets_the_second_command_run_once_the_first_ends(ws):
    holder = start_holder(ws, seconds=3)
    t0 = time.monotonic()
    r = psp("--wait", "120", "report", "--workspace", str(ws), "--format", "html")
    assert "in use" not in r.stderr, r.stderr  # it got the lock: what remains is report's own complaint
    assert holder.wait(timeout=60) == 0 and "RELEASED" in holder.stdout.read()
    assert time.monotonic() - t0 > 1.0
    assert not (ws / ".psp.lock.json").exists()


def test_a_lock_left_by_a_killed_holder_is_recovered(ws, capsys):
    holder = start_holder(ws)
    pid = holder.pid
    os.kill(pid, signal.SIGKILL)
    holder.wait(timeout=30)
    assert json.loads((ws / ".psp.lock.json").read_text())["pid"] == pid  # the stale sidecar is still there
    (ws / "world").mkdir()
    (ws / "world" / ".maps.csv.ujgc043r.tmp").write_text("half")  # what a killed atomic write leaves
    (ws / "world" / ".keep.tmp").write_text("not ours")  # not generator.io's pattern: kept
    with locks.workspace_lock(ws, "psp fit --workspace WS") as lock:
        assert lock == ws / ".psp.lock"
        assert json.loads((ws / ".psp.lock.json").read_text())["pid"] == os.getpid()
    err = capsys.readouterr().err
    assert "recovered a stale workspace lock" in err and f"pid {pid}" in err and "removed 1 temporary file" in err
    assert sorted(p.name for p in (ws / "world").iterdir()) == [".keep.tmp"]
    assert not (ws / ".psp.lock.json").exists()


def test_a_worker_forked_by_the_holder_neither_releases_nor_keeps_the_lock(ws):
    """--workers N forks while the lock is held: the fork must not free it for others; after the holder is killed
    the lock is free even though its worker still runs (filelock closes the lock in the child)."""
    holder = start_holder(ws, mode="fork")
    try:
        r = psp("fit", "--workspace", str(ws))
        assert r.returncode == 1 and f"pid {holder.pid}" in r.stderr, r.stderr  # held while the worker runs
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(timeout=30)
        with locks.workspace_lock(ws, "psp fit") as lock:
            assert lock is not None
    finally:
        os.killpg(holder.pid, signal.SIGKILL)  # the worker, in the holder's session


@pytest.mark.slow
def test_two_real_world_commands_at_once_wait_and_agree(tmp_path):
    """Two `psp world --scale micro --wait 300` at once on one folder: both finish (the second waits, then finds
    the world built) and the folder equals a lone run's."""
    lone, shared = tmp_path / "lone", tmp_path / "shared"
    assert psp("world", "--scale", "micro", "--out", str(lone), "--quiet").returncode == 0
    cmd = [sys.executable, "-m", "psp", "--wait", "300", "world", "--scale", "micro", "--out", str(shared), "--quiet"]
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs

    def tree(root):
        return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}

    a, b = tree(lone), tree(shared)
    assert a.keys() == b.keys() and ".psp.lock.json" not in a
    manifest = "manifest.json"
    assert {k for k in a if a[k] != b[k]} <= {manifest}
    strip = lambda m: {k: v for k, v in json.loads(m).items() if k not in ("created", "build_seconds")}  # noqa: E731
    assert strip(a[manifest]) == strip(b[manifest])


def test_an_enclosing_psp_lock_is_not_taken_twice(ws, monkeypatch):
    with locks.workspace_lock(ws, "psp demo") as outer:
        assert outer is not None and os.environ[locks.ENV] == str(outer.resolve())
        with locks.workspace_lock(ws, "psp fit") as inner:  # a child psp of the holder: no deadlock
            assert inner is None
    assert locks.ENV not in os.environ


def test_which_commands_lock(tmp_path):
    ws = tmp_path / "ws"
    ns = argparse.Namespace
    assert locks.workspace_to_lock(ns(command="world", out=str(ws))) == ws  # created by the command
    assert locks.workspace_to_lock(ns(command="fit", workspace=ws)) is None  # missing: fit says so
    ws.mkdir()
    assert locks.workspace_to_lock(ns(command="report", workspace=ws)) is None  # no manifest: not one
    (ws / "manifest.json").write_text("{}")
    for command in ("train-generator", "generate", "fit", "report", "playtest"):
        assert locks.workspace_to_lock(ns(command=command, workspace=ws)) == ws
    assert locks.workspace_to_lock(ns(command="fit", workspace=None, scores="s.csv")) is None
    assert locks.workspace_to_lock(ns(command="recommend", workspace=ws, maps=None)) is None
    assert locks.workspace_to_lock(ns(command="recommend", workspace=ws, maps="m/")) == ws
    assert locks.workspace_to_lock(ns(command="simulate")) is None
    assert locks.workspace_to_lock(ns(command="view", out=ws)) is None


def test_only_rank_0_of_a_torchrun_job_locks(tmp_path, monkeypatch):
    (tmp_path / "manifest.json").write_text("{}")
    ns = argparse.Namespace(command="train-generator", workspace=tmp_path)
    monkeypatch.setenv("TORCHELASTIC_RUN_ID", "job")
    monkeypatch.setenv("RANK", "1")
    assert locks.workspace_to_lock(ns) is None
    monkeypatch.setenv("RANK", "0")
    assert locks.workspace_to_lock(ns) == tmp_path


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_workspace_is_a_clear_error(ws):
    ws.chmod(0o555)
    try:
        with pytest.raises(WorkspaceError, match="cannot lock the workspace"):
            with locks.workspace_lock(ws, "psp fit"):
                pass
    finally:
        ws.chmod(0o755)
