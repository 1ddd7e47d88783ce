"""``psp world --scale micro`` is the smallest world every command runs on (issue 28): world + fit in the default
run; world → train-generator (micro preset) → generate → fit with K → report → playtest in the slow run."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pandas as pd
import pytest

from generator.world import preset
from psp.cli import main
from psp.workspace import Workspace


def test_micro_is_the_mini_world_size():
    cfg = preset("micro")
    assert (cfg.n_songs, cfg.n_players, cfg.plays_per_player_median, cfg.max_plays_per_player) == (30, 60, 8.0, 20)


def _world(ws: Path) -> dict:
    t0 = time.perf_counter()
    assert main(["world", "--scale", "micro", "--seed", "0", "--out", str(ws), "--quiet"]) == 0
    man = json.loads(Workspace.at(ws).manifest.read_text())
    print(f"psp world --scale micro: {time.perf_counter() - t0:.1f} s, {man['counts']}")
    return man


def test_world_micro_then_fit_end_to_end(tmp_path, capsys):
    ws = tmp_path / "ws"
    man = _world(ws)
    assert man["counts"]["plays"] >= 400 and man["counts"]["players"] == 60
    assert main(["fit", "--workspace", str(ws), "--seeds", "1"]) == 0
    metrics = json.loads((Workspace.at(ws).fit_dir / "metrics.json").read_text())
    assert metrics  # the paper split held pairs to score
    pred = pd.read_csv(Workspace.at(ws).fit_dir / "predictions.csv", dtype={"player_id": str, "map_id": str})
    assert len(pred) > 0 and pred["y_pred"].notna().all()


@pytest.mark.slow
def test_every_command_runs_on_micro(tmp_path):
    ws = tmp_path / "ws"
    _world(ws)
    w = Workspace.at(ws)
    steps = [
        ["train-generator", "--workspace", str(ws), "--preset", "micro", "--steps", "20", "--quiet", "--workers", "1"],
        ["generate", "--workspace", str(ws), "--n-traj", "4", "--quiet"],
        ["fit", "--workspace", str(ws), "--synthetic", "K", "--seeds", "1"],
        ["report", "--workspace", str(ws), "--format", "html"],
    ]
    for argv in steps:
        t0 = time.perf_counter()
        assert main(argv) == 0, argv
        print(f"psp {argv[0]}: {time.perf_counter() - t0:.1f} s")
    assert len(pd.read_csv(w.synthetic_csv("K"))) > 0 and (w.report_dir / "report.html").exists()
    song = sorted(w.maps_dir.iterdir())[0]
    assert main(["playtest", "--workspace", str(ws), "--map", str(song), "--agents", "4", "--format", "html"]) == 0
    assert list(w.report_dir.glob("playtest-*.html"))
