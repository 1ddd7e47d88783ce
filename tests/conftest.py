"""Shared fixtures: where the real data lives (skip cleanly when absent)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def pytest_configure(config):
    # fuzz tests also carry `slow`, so the default run (-m 'not slow') leaves them out; `make fuzz` runs -m fuzz
    config.addinivalue_line("markers", "fuzz: long property-based fuzz, >= 10 000 cases per reader (-m fuzz)")


def real_data_dir() -> Path:
    env = os.environ.get("PSP_REAL_DATA")
    return Path(env) if env else (REPO / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def real_data() -> Path:
    root = real_data_dir()
    if not (root / "README.md").exists():
        pytest.skip(f"real data not found at {root} (set PSP_REAL_DATA)")
    return root


@pytest.fixture(scope="session")
def mini_world(tmp_path_factory) -> Path:
    """A world just big enough for a non-empty paper split (30 songs, 60 players, ≈ 500 plays; ≈ 3 s).

    Session-scoped and read-only: tests that write into a workspace copy it first (``copy_world``).
    """
    from generator.world import build_world, preset
    from psp.workspace import Workspace

    root = tmp_path_factory.mktemp("mini") / "ws"
    cfg = preset("micro", n_songs=30, n_players=60, plays_per_player_median=8.0, max_plays_per_player=20)
    build_world(cfg, 0, Workspace.at(root).world_paths(), workers=1, progress=False)
    return root


def copy_world(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("generator", "splits"))
    return dst


def train_micro(ws: Path) -> Path:
    """Train the tests' standard player model in ``ws``: the micro preset, 20 steps, one cache worker."""
    from psp.cli import main

    micro = ["--steps", "20", "--preset", "micro", "--quiet", "--workers", "1"]
    assert main(["train-generator", "--workspace", str(ws), *micro]) == 0
    return ws


def kill_one_ray_job(killed: list, stop: threading.Event) -> None:
    """SIGKILL the first Ray worker seen running a job (its process title is ``ray::_ray_job``)."""
    while not stop.is_set():
        for pid in os.listdir("/proc"):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except (OSError, ValueError):
                continue
            if cmd.startswith(b"ray::_ray_job"):
                os.kill(int(pid), signal.SIGKILL)
                killed.append(int(pid))
                return
        time.sleep(0.005)


def panel_split(n_players: int, noise: float = 0.0):
    """A tiny paper split for panel tests: main players p00.. of rising skill (mean score 0.3 → 0.9, plus
    seeded noise of sd ``noise``) on 8 maps m00..m07; held-out players h1, h2; N = (h1, n1), (h2, n2); R on
    maps r1, r2."""
    import numpy as np
    import pandas as pd

    from psp.splits import Split

    main = pd.DataFrame(
        {
            "player_id": np.repeat([f"p{i:02d}" for i in range(n_players)], 8),
            "map_id": [f"m{j:02d}" for j in range(8)] * n_players,
        }
    )
    main["score"] = np.repeat(np.linspace(0.3, 0.9, n_players), 8)
    if noise:
        main["score"] += np.random.default_rng(0).normal(0, noise, len(main))
    test = pd.DataFrame({"player_id": ["h1", "h2"], "map_id": ["n1", "n2"], "score": [0.5, 0.6]})
    train = pd.DataFrame({"player_id": ["h1", "h2", "h1"], "map_id": ["r1", "r1", "r2"], "score": [0.5, 0.6, 0.7]})
    return Split(
        "paper", train, test, 0, main=main, holdout_players=("h1", "h2"), holdout_maps=("n1", "n2", "r1", "r2")
    )
