"""Data-parallel training: ``torchrun --nproc-per-node 2`` (Gloo, CPU) on a micro world learns like one process
with the same global batch, a killed run resumes from rank 0's checkpoint to the same weights, and
``psp train-generator --processes 2`` launches the same two ranks itself.

Tolerance of the loss comparison: on this micro world a 40-step micro-preset run's loss hardly falls (≈ 1.2-1.4),
so the curve is compared by its mean over the 4 logged rows. Single-process runs with seeds 0-3 gave means
1.247, 1.318, 1.246, 1.270 (range 0.072, sd 0.033) and 2-rank runs 1.310, 1.270, 1.214, 1.248; ``LOSS_TOL`` is
about twice that seed-to-seed range (4.5 sd). A broken all-reduce is caught elsewhere: every checkpoint checks
that the ranks' weights agree, and resumption must reproduce the uninterrupted run's weights exactly.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from psp.cli import main

# ≈ 2 min (six training runs, four of them with 2 ranks): in the default run of make test
STEPS = 40
LOSS_TOL = 0.15
REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}  # 2 ranks on 2 cores: one thread each, as one process gets


def train_cmd(ws: Path, ranks: int | None, *extra: str) -> list[str]:
    psp = [
        sys.executable,
        "-m",
        "psp",
        "train-generator",
        "--workspace",
        str(ws),
        "--preset",
        "micro",
        "--steps",
        str(STEPS),
        "--quiet",
        *extra,
    ]
    if ranks is None:
        return psp
    return [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc-per-node",
        str(ranks),
        "-m",
        *psp[2:],
        "--distributed",
    ]


def run(cmd: list[str]) -> None:
    res = subprocess.run(cmd, cwd=REPO, env=ENV, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]


def curve(ws: Path) -> list[dict]:
    with open(ws / "generator" / "curve.csv") as f:
        return list(csv.DictReader(f))


def weights(ws: Path) -> dict:
    return torch.load(ws / "generator" / "checkpoint.pt", weights_only=True)


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ddp") / "ws"
    assert main(["world", "--scale", "micro", "--out", str(root), "--quiet", "--workers", "2"]) == 0
    return root


def copy_of(world: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(world, dest)
    return dest


def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (from /proc: the ranks torchrun started)."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _running(pid: int) -> bool:
    """True while ``pid`` has not exited (a zombie has closed its files, so its lock is free)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def kill_job(proc: subprocess.Popen) -> None:
    """SIGKILL a torchrun job whole and wait until every process of it has exited.

    torchrun starts each rank in a session of its own, so killing the launcher's group leaves the ranks running
    (rank 0 keeps the workspace lock) for a while; the test stands for a crash that takes the whole job."""
    ranks = _children(proc.pid)
    for pid in [proc.pid, *ranks]:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.time() + 30
    while any(_running(pid) for pid in ranks) and time.time() < deadline:
        time.sleep(0.02)


def test_two_ranks_learn_like_one_process_and_resume_exactly(world, tmp_path):
    one, two = copy_of(world, tmp_path / "one"), copy_of(world, tmp_path / "two")
    run(train_cmd(one, None, "--checkpoint-every", "0"))
    run(train_cmd(two, 2, "--checkpoint-every", "0"))
    a, b = curve(one), curve(two)
    assert [r["samples"] for r in a] == [r["samples"] for r in b]  # the same global batch per step
    mean_a = sum(float(r["loss"]) for r in a) / len(a)
    mean_b = sum(float(r["loss"]) for r in b) / len(b)
    assert abs(mean_a - mean_b) < LOSS_TOL, (mean_a, mean_b)

    killed = copy_of(world, tmp_path / "killed")
    proc = subprocess.Popen(
        train_cmd(killed, 2, "--checkpoint-every", "0"),
        cwd=REPO,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    ck = killed / "generator" / "checkpoint.pt"
    deadline = time.time() + 240
    while time.time() < deadline and not ck.exists() and proc.poll() is None:
        time.sleep(0.02)
    kill_job(proc)
    stopped_at = int(weights(killed)["step"])
    assert 0 < stopped_at < STEPS, f"the run was not stopped mid-way (checkpoint at step {stopped_at})"
    run(train_cmd(killed, 2, "--checkpoint-every", "0"))
    done, ref = weights(killed), weights(two)
    assert int(done["step"]) == STEPS and int(done["samples"]) == int(ref["samples"])
    for part in ("model", "ema"):
        diff = [k for k in ref[part] if not torch.equal(done[part][k], ref[part][k])]
        assert diff == [], f"{part} weights differ after resuming from step {stopped_at}: {diff[:5]}"


def test_processes_flag_trains_the_ranks_torchrun_would(world, tmp_path, capsys):
    """``--processes 2`` launches the two ranks itself: the same run as torchrun's two ranks (same per-rank item
    streams and global batch), one summary from rank 0, and a clear refusal under torchrun."""
    own, ref = copy_of(world, tmp_path / "own"), copy_of(world, tmp_path / "ref")
    run(train_cmd(ref, 2))
    argv = ["train-generator", "--workspace", str(own), "--preset", "micro", "--steps", str(STEPS), "--quiet"]
    assert main([*argv, "--processes", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["steps"] == STEPS and res["validation"]["run"]["ranks"] == 2
    assert [r["samples"] for r in curve(own)] == [r["samples"] for r in curve(ref)]
    a, b = weights(own), weights(ref)
    for part in ("model", "ema"):  # equal on a 2-core machine; thread counts per rank may differ on larger ones
        assert all(torch.allclose(a[part][k], b[part][k], atol=1e-6) for k in b[part]), part
    assert main([*argv, "--processes", "2", "--distributed"]) == 1
    assert "cannot run under torchrun" in capsys.readouterr().err
    assert main(["train-generator", "--workspace", str(tmp_path / "none"), "--processes", "2", "--quiet"]) == 1
    err = capsys.readouterr().err  # a rank's error, said once (either rank may fail first)
    assert re.fullmatch(r"error: training rank [01] of 2 failed: WorkspaceError: .* workspace folder not found\n", err)
