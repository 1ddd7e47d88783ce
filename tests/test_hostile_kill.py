"""kill -9 anywhere (issue 28): `psp world`, `train-generator`, `generate` K and P, `fit` and `report` on the micro
world, each killed at seeded moments and run again, end equal to an uninterrupted run, with no temporary file left
and the stale workspace lock recovered.

What "equal" means per command (``same_outputs``): every file byte for byte, except
- wall-clock fields (``VOLATILE``: fit_seconds, train_seconds, ...) in JSON, the FM models' ``fit_seconds_`` and
  the report's "generated (UTC)" line; the workspace's own path where a file names it;
- train-generator: checkpoint.pt holds torch tensors and the training clock, so its weights, EMA weights and
  optimiser state are compared tensor by tensor (CPU training with --steps is deterministic: equal bit for bit)
  with the step, samples and schedule; curve.csv's step, samples and lr columns — its loss columns average the
  steps since the last logged row, and a run resumed between two logged rows averages only the steps after the
  checkpoint it resumed from (the weights are unaffected).

Kill moments: ``seeded fractions`` of the uninterrupted run's duration, or ``events`` in its outputs (the n-th
checkpoint step, the n-th shard), so some kills land mid-training and mid-rollout whatever the machine's speed.
The default run keeps one kill of `psp fit` (right after its first FM run folder appears); the ≥ 20-point harness
is slow (every kill point is two real `python -m psp` processes)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.conftest import copy_world

REPO = Path(__file__).resolve().parents[1]
ENV = {**{k: v for k, v in os.environ.items() if k != "PSP_WORKSPACE_LOCK"}, "PYTHONPATH": str(REPO)}
VOLATILE = {"fit_seconds", "created", "seconds", "wall_seconds", "build_seconds", "train_seconds"}
GENERATED = re.compile(rb"<tr><th scope=\"row\">generated \(UTC\)</th><td>[^<]*</td></tr>")

# the micro chain, in order; "WS" stands for the workspace
CHAIN = {
    "world": ["world", "--scale", "micro", "--out", "WS", "--quiet"],
    "train-generator": [
        *("train-generator", "--workspace", "WS", "--preset", "micro", "--steps", "20", "--quiet"),
        *("--workers", "1", "--checkpoint-every", "0"),  # a checkpoint after every step: resumes mid-training
    ],
    "generate-K": ["generate", "--workspace", "WS", "--n-traj", "4", "--quiet", "--shard-size", "1"],
    "generate-P": [
        "generate",
        "--workspace",
        "WS",
        "--synthetic",
        "P",
        "--from",
        "human",
        "--quiet",
        "--shard-size",
        "5",
    ],
    "fit": ["fit", "--workspace", "WS", "--synthetic", "K", "--seeds", "1"],
    "report": ["report", "--workspace", "WS", "--format", "html", "--bootstrap", "50"],
}


def argv_for(stage: str, ws: Path) -> list[str]:
    return [str(ws) if a == "WS" else a for a in CHAIN[stage]]


def run(argv, timeout=900) -> float:
    t0 = time.monotonic()
    r = subprocess.run(
        [sys.executable, "-m", "psp", *argv], capture_output=True, text=True, env=ENV, cwd=REPO, timeout=timeout
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    return time.monotonic() - t0


def _session_alive(sid: int) -> bool:
    """Whether a process of session ``sid`` still runs (an orphaned worker of the killed command); zombies no."""
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z" and int(fields[3]) == sid:
            return True
    return False


def killed_then_rerun(argv, delay: float = 0.0, when: Callable[[], bool] | None = None) -> tuple[bool, str]:
    """Start ``argv``; SIGKILL it (the command's process, as ``kill -9 PID``) ``delay`` s after ``when()`` first
    holds (at once when ``when`` is None); then run it to the end: (whether it was killed, the rerun's stderr).
    Workers it orphaned finish before this returns (their late writes are atomic and seed-keyed)."""
    p = subprocess.Popen(
        [sys.executable, "-m", "psp", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=ENV,
        cwd=REPO,
        start_new_session=True,
    )
    while when is not None and p.poll() is None and not when():
        time.sleep(0.01)
    killed = False
    try:
        p.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=60)
        killed = True
    r = subprocess.run(
        [sys.executable, "-m", "psp", *argv], capture_output=True, text=True, env=ENV, cwd=REPO, timeout=900
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    deadline = time.monotonic() + 300
    while _session_alive(p.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _session_alive(p.pid), "an orphaned worker of the killed command still runs"
    print(f"psp {argv[0]}: {'killed' if killed else 'finished before the kill'}, rerun ok")
    return killed, r.stderr


def tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _tensors_equal(a, b, skip=()) -> list[str]:
    """Where nested checkpoints ``a`` and ``b`` differ (tensors bit for bit), ignoring keys in ``skip``."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) - set(skip) != set(b) - set(skip):
            return [f"keys {sorted(set(a) ^ set(b))}"]
        return [f"{k}.{d}" for k in a if k not in skip for d in _tensors_equal(a[k], b[k], skip)]
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [f"length {len(a)} != {len(b)}"]
        return [f"[{i}].{d}" for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _tensors_equal(x, y, skip)]
    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        return [] if a.dtype == b.dtype and torch.equal(a, b) else ["tensor"]
    return [] if a == b else [f"{a!r:.60} != {b!r:.60}"]


CURVE_KEPT = ("step", "samples", "lr")  # curve.csv columns a resumed run reproduces exactly (module docstring)


def _curve(data: bytes) -> list[tuple]:
    lines = data.decode().splitlines()
    head = lines[0].split(",")
    return [tuple(row.split(",")[head.index(c)] for c in CURVE_KEPT) for row in lines[1:]]


def same_outputs(got_root: Path, want_root: Path, want_ran_in: Path | None = None) -> list[str]:
    """The files in which workspace ``got_root`` differs from ``want_root`` (the module docstring's rules);
    ``want_ran_in``: where the reference ran, when ``want_root`` is a copy (the path its files name)."""
    got, want = tree(got_root), tree(want_root)
    if got.keys() != want.keys():
        return [f"files {sorted(set(got) ^ set(want))}"]
    bad = []
    for name, w in want.items():
        g = got[name].replace(str(got_root).encode(), b"WS")
        w = w.replace(str(want_ran_in or want_root).encode(), b"WS")
        if g == w:
            continue
        if name.endswith(".json"):
            ok = _strip(json.loads(g)) == _strip(json.loads(w))
        elif name == "generator/checkpoint.pt":
            a, b = (torch.load(got_root / name, weights_only=True), torch.load(want_root / name, weights_only=True))
            ok = not _tensors_equal(a, b, skip={"elapsed", "curve"}) and [r["step"] for r in a["curve"]] == [
                r["step"] for r in b["curve"]
            ]
        elif name == "generator/curve.csv":
            ok = _curve(g) == _curve(w)
        elif name.endswith(".pt"):
            a, b = (torch.load(got_root / name, weights_only=True), torch.load(want_root / name, weights_only=True))
            ok = not _tensors_equal(a, b, skip={"fit_seconds_"})
        elif name.endswith(".html"):
            ok = GENERATED.sub(b"", g) == GENERATED.sub(b"", w)
        else:
            ok = False
        if not ok:
            bad.append(name)
    return bad


def no_temp_files(root: Path) -> None:
    left = [str(p) for p in root.rglob(".*") if p.name != ".psp.lock"]  # temp files, staged folders, the sidecar
    assert not left, left


# --- the default run: one kill of psp fit -----------------------------------------------------------------
def test_fit_killed_after_its_first_run_finishes_with_the_same_results(mini_world, tmp_path):
    from psp.cli import main

    ref = copy_world(mini_world, tmp_path / "ref")
    assert main(["fit", "--workspace", str(ref), "--seeds", "1"]) == 0  # the uninterrupted run, in process
    ws = copy_world(mini_world, tmp_path / "ws")
    first_run = lambda: any((ws / "fit" / "runs").rglob("run.json"))  # noqa: E731
    killed, err = killed_then_rerun(["fit", "--workspace", str(ws), "--seeds", "1"], when=first_run)
    assert killed, "psp fit finished before it could be killed"
    assert "recovered a stale workspace lock" in err
    assert same_outputs(ws, ref) == []
    no_temp_files(ws)


# --- the slow harness: 23 kill points across the chain ----------------------------------------------------
@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """The uninterrupted chain, run in ``ran_in``: ``before[stage]`` and ``after[stage]`` (copies of the workspace
    before and after each stage), ``seconds[stage]``."""
    root = tmp_path_factory.mktemp("kill-chain")
    ws = root / "ws"
    before, after, seconds = {}, {}, {}
    for stage in CHAIN:
        if ws.exists():
            before[stage] = shutil.copytree(ws, root / f"before-{stage}")
        seconds[stage] = run(argv_for(stage, ws))
        after[stage] = shutil.copytree(ws, root / f"after-{stage}")
        print(f"psp {stage}: {seconds[stage]:.1f} s uninterrupted")
    return before, after, seconds, ws


def _step_at_least(n: int) -> Callable[[Path], Callable[[], bool]]:
    def event(ws: Path) -> Callable[[], bool]:
        def check() -> bool:
            try:
                return torch.load(ws / "generator" / "checkpoint.pt", weights_only=True)["step"] >= n
            except Exception:  # not there yet (or replaced while read)
                return False

        return check

    return event


def _files(pattern: str, n: int) -> Callable[[Path], Callable[[], bool]]:
    return lambda ws: lambda: len(list(ws.glob(pattern))) >= n


def kill_points(stage: str, seconds: float) -> list[tuple[str, float, Callable | None]]:
    """Seeded kill moments for ``stage``: (label, delay, event); the kill comes ``delay`` s after ``event(ws)()``
    first holds (after the start when event is None)."""
    rng = np.random.default_rng([28, list(CHAIN).index(stage)])
    # early enough that a machine twice as fast as the uninterrupted run's is still running
    at = [(f"{f:.2f} of {seconds:.1f} s", f * seconds, None) for f in rng.uniform(0.1, 0.7, 4)]
    if stage == "world":
        return at
    if stage == "train-generator":  # mid-training: once checkpoint step n (of 20) is on disk
        return at[:2] + [(f"after checkpoint step {n}", 0.0, _step_at_least(n)) for n in rng.integers(1, 19, 2)]
    if stage == "generate-K":  # mid-rollout: once n of the 5 shards (one job each) are written
        shards = "synthetic/K.runs/*/shard-*.npz"
        return at[:2] + [(f"after {n} K shards", 0.0, _files(shards, n)) for n in rng.integers(1, 5, 2)]
    if stage == "generate-P":  # between physics shards (15 jobs in 3 shards of 5)
        return at[:2] + [("after 1 P shard", 0.0, _files("synthetic/P.runs/*/shard-*.npz", 1))]
    if stage == "fit":  # after the baselines, mid-FM runs (2: none and K), mid-recommender
        runs = "fit/runs/*/*/*/run.json"
        events = [("after the baselines", _files("fit/models/*.pkl", 3)), ("after 1 FM run", _files(runs, 1))]
        return at[:2] + [(label, 0.0, ev) for label, ev in events] + [("after 2 FM runs", 0.0, _files(runs, 2))]
    return at[:3]  # report: one file at the end, nothing to watch before


@pytest.mark.slow
@pytest.mark.parametrize("stage", list(CHAIN))
def test_killed_anywhere_then_rerun_ends_like_an_uninterrupted_run(chain, tmp_path, stage):
    before, after, seconds, ran_in = chain
    points = kill_points(stage, seconds[stage])
    kills = 0
    for k, (label, delay, event) in enumerate(points):
        ws = tmp_path / f"k{k}" / "ws"  # named as the reference's folder: the report's title names it
        if stage in before:
            shutil.copytree(before[stage], ws)
        killed, err = killed_then_rerun(argv_for(stage, ws), delay, event(ws) if event else None)
        print(f"  psp {stage} kill point {k} ({label}): {'killed' if killed else 'not killed'}")
        kills += killed
        assert same_outputs(ws, after[stage], ran_in) == [], (stage, label, err[-2000:])
        no_temp_files(ws)
    assert kills * 2 >= len(points), f"most runs must really be killed ({kills} of {len(points)})"
