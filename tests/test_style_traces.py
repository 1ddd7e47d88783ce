"""Q3's qualitative figure: the traces' map and players, hand speeds, and the report section that reads them; and
psp report's flags for the analyses that need a trained player model."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from generator.io import write_npz_atomic
from psp.cli import main
from psp.report_files import traces_path
from psp.traces import hand_tracks, pick_map
from psp.workspace import Workspace
from reports import build
from reports.describe import describe
from reports.inputs import load_inputs
from reports.sample import write_sample_workspace


def test_pick_map_takes_the_widest_skill_spread():
    jobs = pd.DataFrame({"player_id": ["a", "b", "c", "a", "d", "e"], "map_id": ["m1", "m1", "m1", "m2", "m2", "m3"]})
    skill = pd.Series({"a": 0.9, "b": 0.5, "c": 0.7, "d": 0.2, "e": 0.1})
    assert pick_map(jobs, skill) == ("m2", "a", "d")
    with pytest.raises(Exception, match="two players"):
        pick_map(jobs[jobs["map_id"] == "m3"], skill)


def test_hand_speed_of_a_steady_swing():
    f = np.arange(120)
    poses = np.zeros((120, 3, 7))
    poses[:, 1, 0] = 2.0 * f / 60.0  # left hand: 2 m/s along x
    poses[:, 2, 1] = 1.0 + 0.5 * f / 60.0  # right hand: 0.5 m/s up
    got = hand_tracks(poses)
    assert got["pos"].shape == (120, 2, 3)
    np.testing.assert_allclose(got["speed"][:, 0], 2.0, atol=1e-9)
    np.testing.assert_allclose(got["speed"][:, 1], 0.5, atol=1e-9)


def test_report_draws_the_traces(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", seed=2, n_players=12, n_maps=10, embeds=(2,), seeds=(0,))
    rng = np.random.default_rng(0)
    data = {
        "map_id": np.array("m0003"),
        "elite": np.array("p0001"),
        "novice": np.array("p0002"),
        "skill": np.array([0.9, 0.4]),
    }
    for who in ("elite", "novice"):
        for kind in ("generated", "real"):
            pos = rng.normal(1.0, 0.2, (300, 2, 3)).astype(np.float32)
            data[f"{who}_{kind}_pos"] = pos
            data[f"{who}_{kind}_speed"] = hand_tracks(
                np.concatenate([np.zeros((300, 1, 7)), np.pad(pos, ((0, 0), (0, 0), (0, 4)))], axis=1)
            )["speed"].astype(np.float32)
    Workspace.at(root).synthetic_runs("K").mkdir(parents=True)
    write_npz_atomic(traces_path(Workspace.at(root)), data)
    q = describe(load_inputs(root), n_boot=20, calibration_boot=20).questions.q3_traces
    tbl = q.tables["traces"].set_index(["player", "kind"])
    assert tbl.loc[("novice", "real"), "mean_speed"] == pytest.approx(float(data["novice_real_speed"].mean()), rel=1e-5)
    assert q.numbers["elite"] == "p0001" and q.headline.startswith("Q3 traces on m0003")
    html = build.write_report(root, n_boot=20, formats="html")["html"].read_text()
    assert 'data-key="q3_traces"' in html


def test_model_analyses_need_a_trained_model(tmp_path, capsys):
    root = write_sample_workspace(tmp_path / "ws", seed=2, n_players=12, n_maps=10, embeds=(2,), seeds=(0,))
    assert main(["report", "--workspace", str(root), "--format", "html", "--skill-ranks"]) == 1
    assert "no trained player model" in capsys.readouterr().err
    assert main(["report", "--workspace", str(root), "--format", "html", "--traces"]) == 1
    assert "no K" in capsys.readouterr().err
