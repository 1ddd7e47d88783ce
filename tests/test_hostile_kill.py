"""kill -9 anywhere (issue 28): `psp world --scale micro` and `psp fit` killed at random moments, then run again,
end equal to an uninterrupted run — world byte for byte, fit's predictions byte for byte and its metrics up to
wall-clock fields — with no temporary file left and the stale workspace lock recovered. Slow: every kill point is
two real `python -m psp` processes."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
ENV = {**{k: v for k, v in os.environ.items() if k != "PSP_WORKSPACE_LOCK"}, "PYTHONPATH": str(REPO)}
KILLS = {"world": 4, "fit": 3}        # kill points per command
VOLATILE = {"fit_seconds", "created", "seconds", "wall_seconds", "build_seconds"}

pytestmark = pytest.mark.slow


def run(argv, timeout=900) -> float:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "psp", *argv], capture_output=True, text=True, env=ENV, cwd=REPO,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    return time.monotonic() - t0


def killed_then_rerun(argv, delay: float) -> tuple[bool, str]:
    """Start ``argv``, SIGKILL it after ``delay`` s (if still running), then run it to the end: (killed, stderr)."""
    p = subprocess.Popen([sys.executable, "-m", "psp", *argv], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         env=ENV, cwd=REPO)
    killed = False
    try:
        p.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=60)
        killed = True
    r = subprocess.run([sys.executable, "-m", "psp", *argv], capture_output=True, text=True, env=ENV, cwd=REPO,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    print(f"psp {argv[0]}: {'killed' if killed else 'finished before'} at {delay:.1f} s, rerun ok")
    return killed, r.stderr


def tree(root: Path, skip=()) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and not any(str(p.relative_to(root)).startswith(s) for s in skip)}


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def no_temp_files(root: Path) -> None:
    left = [str(p) for p in root.rglob("*") if p.name.endswith(".tmp") or p.name == ".psp.lock.json"]
    assert not left, left


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("kill-ref")
    world = root / "world"
    t_world = run(["world", "--scale", "micro", "--out", str(world), "--quiet"])
    fitted = root / "fitted"
    shutil.copytree(world, fitted)
    t_fit = run(["fit", "--workspace", str(fitted), "--seeds", "1"])
    return world, fitted, t_world, t_fit


def test_world_killed_anywhere_finishes_byte_identical(reference, tmp_path):
    world, _, t_world, _ = reference
    want = tree(world)
    kills = 0
    for k, frac in enumerate(np.random.default_rng(28).uniform(0.15, 0.95, KILLS["world"])):
        ws = tmp_path / f"w{k}"
        killed, err = killed_then_rerun(["world", "--scale", "micro", "--out", str(ws), "--quiet"], frac * t_world)
        kills += killed
        got = tree(ws)
        assert got.keys() == want.keys(), (frac, set(got) ^ set(want))
        assert [f for f in want if got[f] != want[f]] == [], (frac, err)
        no_temp_files(ws)
    assert kills * 2 >= KILLS["world"], "most runs must really be killed"


def test_fit_killed_anywhere_finishes_with_the_same_results(reference, tmp_path):
    world, fitted, _, t_fit = reference
    want_pred = (fitted / "fit" / "predictions.csv").read_bytes()
    want_metrics = _strip(json.loads((fitted / "fit" / "metrics.json").read_text()))
    kills = 0
    for k, frac in enumerate(np.random.default_rng(29).uniform(0.15, 0.95, KILLS["fit"])):
        ws = tmp_path / f"f{k}"
        shutil.copytree(world, ws)
        kills += killed_then_rerun(["fit", "--workspace", str(ws), "--seeds", "1"], frac * t_fit)[0]
        assert (ws / "fit" / "predictions.csv").read_bytes() == want_pred, frac
        assert _strip(json.loads((ws / "fit" / "metrics.json").read_text())) == want_metrics, frac
        no_temp_files(ws)
    assert kills * 2 >= KILLS["fit"], "most runs must really be killed"
