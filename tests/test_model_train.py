"""Training the player model: determinism, resumption after SIGKILL, validation output, CLI errors."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from conftest import copy_world

from generator.model.checkpoint import load_checkpoint, save_checkpoint
from psp.cli import main

REPO = Path(__file__).resolve().parents[1]
MICRO = ["--preset", "micro", "--quiet", "--workers", "1"]


@pytest.fixture(scope="module")
def trained(mini_world, tmp_path_factory):
    """A micro model trained 40 steps on a copy of the mini world (the CLI path, as a user runs it)."""
    ws = copy_world(mini_world, tmp_path_factory.mktemp("trained") / "ws")
    assert main(["train-generator", "--workspace", str(ws), "--steps", "40", *MICRO]) == 0
    return ws


def _weights(ws: Path) -> dict:
    return load_checkpoint(ws / "generator" / "checkpoint.pt")["model"]


def test_outputs_and_validation(trained):
    g = trained / "generator"
    for name in ("checkpoint.pt", "config.json", "curve.csv", "validation.json", "cache.npz"):
        assert (g / name).exists(), name
    val = json.loads((g / "validation.json").read_text())
    assert val["items"] > 0 and val["run"]["step"] == 40
    assert set(val["sampled"]) == {"n_ref_0", "n_ref_1", "n_ref_5", "shuffled_5"}
    for cond in val["sampled"].values():
        assert cond["best_of_4"]["pos_cm"] <= cond["mean_over_candidates"]["pos_cm"] + 1e-9
    assert 0 <= val["tests"]["n_ref_5_vs_0_best"]["p_value"] <= 1
    assert {"hold_last", "mean_motion"} <= set(val["baselines"])
    curve = (g / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("step,samples,seconds") and int(curve[-1].split(",")[0]) == 40
    ck = load_checkpoint(g / "checkpoint.pt")
    assert ck["identity"]["kind"] == "psp-world" and len(ck["identity"]["split"]) == 16
    assert (trained / "splits" / "paper" / "split.json").exists()  # made with psp fit's defaults when absent


def test_rerunning_a_finished_run_continues_nothing(trained):
    before = _weights(trained)
    assert main(["train-generator", "--workspace", str(trained), "--steps", "40", *MICRO]) == 0
    after = _weights(trained)
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_rerunning_a_finished_run_reuses_its_validation(trained, tmp_path, capsys):
    """A rerun that takes no step leaves the checkpoint's bytes alone (K rows name the model by its digest, so
    ``psp demo`` resumed keeps them) and keeps the validation written for it (no second validation); a run that
    trains again validates again."""
    ws = shutil.copytree(trained, tmp_path / "ws")
    val, ck = ws / "generator" / "validation.json", ws / "generator" / "checkpoint.pt"
    before = val.read_bytes(), ck.read_bytes()
    assert main(["train-generator", "--workspace", str(ws), "--steps", "40", *MICRO, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["validation_reused"] and res["steps"] == 40 and (val.read_bytes(), ck.read_bytes()) == before
    assert main(["train-generator", "--workspace", str(ws), "--steps", "20", "--restart", *MICRO, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert not res["validation_reused"] and json.loads(val.read_text())["run"]["step"] == 20


def test_same_seed_same_weights(mini_world, tmp_path):
    a = copy_world(mini_world, tmp_path / "a")
    b = copy_world(mini_world, tmp_path / "b")
    for ws in (a, b):
        assert main(["train-generator", "--workspace", str(ws), "--steps", "8", *MICRO]) == 0
    wa, wb = _weights(a), _weights(b)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    c = copy_world(mini_world, tmp_path / "c")
    assert main(["train-generator", "--workspace", str(c), "--steps", "8", "--seed", "1", *MICRO]) == 0
    wc = _weights(c)
    assert not all(torch.equal(wa[k], wc[k]) for k in wa)


def test_kill_during_training_then_resume(mini_world, tmp_path):
    """SIGKILL mid-run, rerun: a valid checkpoint, the curve continues, and the weights equal an uninterrupted run."""
    steps = "300"
    ref = copy_world(mini_world, tmp_path / "ref")
    assert main(["train-generator", "--workspace", str(ref), "--steps", steps, *MICRO]) == 0
    ws = copy_world(mini_world, tmp_path / "ws")
    cmd = [
        sys.executable,
        "-m",
        "psp",
        "train-generator",
        "--workspace",
        str(ws),
        "--steps",
        steps,
        "--checkpoint-every",
        "0.2",
        *MICRO,
    ]
    env = dict(os.environ, OMP_NUM_THREADS=str(torch.get_num_threads()))
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck_path = ws / "generator" / "checkpoint.pt"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if ck_path.exists() and load_checkpoint(ck_path)["step"] >= 30:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL, "training finished before it could be killed"
    killed_at = load_checkpoint(ck_path)["step"]
    assert 0 < killed_at < int(steps)
    assert not list((ws / "generator").glob(".*.tmp"))
    assert main(["train-generator", "--workspace", str(ws), "--steps", steps, *MICRO]) == 0
    ck = load_checkpoint(ck_path)
    assert ck["step"] == int(steps)
    steps_logged = [row["step"] for row in ck["curve"]]
    assert steps_logged == sorted(set(steps_logged)) and steps_logged[-1] == int(steps)
    assert any(s > killed_at for s in steps_logged) and any(s <= killed_at for s in steps_logged)
    w_ref, w = _weights(ref), ck["model"]
    assert all(torch.equal(w_ref[k], w[k]) for k in w)


# --- bad input ------------------------------------------------------------------------------------------
def _err(capsys) -> str:
    return capsys.readouterr().err


def test_workspace_without_plays(tmp_path, capsys):
    assert main(["train-generator", "--workspace", str(tmp_path / "nope"), *MICRO]) == 1
    assert "workspace folder not found" in _err(capsys)
    (tmp_path / "empty").mkdir()
    assert main(["train-generator", "--workspace", str(tmp_path / "empty"), *MICRO]) == 1
    err = _err(capsys)
    assert "error:" in err and "manifest" in err
    assert not (tmp_path / "empty" / "generator").exists()


def test_workspace_with_a_foreign_split(mini_world, tmp_path, capsys):
    ws = copy_world(mini_world, tmp_path / "ws")
    d = ws / "splits" / "paper"
    d.mkdir(parents=True)
    (d / "split.json").write_text("{not json")
    assert main(["train-generator", "--workspace", str(ws), *MICRO]) == 1
    assert "split.json" in _err(capsys)
    assert not (ws / "generator").exists()


def test_unreadable_checkpoint(trained, tmp_path, capsys):
    ws = copy_world(trained, tmp_path / "ws")
    (ws / "generator").mkdir()
    (ws / "generator" / "checkpoint.pt").write_bytes(b"garbage, not a zip")
    assert main(["train-generator", "--workspace", str(ws), "--steps", "5", *MICRO]) == 1
    assert "unreadable checkpoint" in _err(capsys)


def _copy_trained(trained: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(trained, dst)
    return dst


def test_checkpoint_of_another_preset(trained, tmp_path, capsys):
    ws = _copy_trained(trained, tmp_path / "ws")
    before = {p.name: p.stat().st_mtime_ns for p in (ws / "generator").iterdir()}
    assert main(["train-generator", "--workspace", str(ws), "--preset", "cpu", "--steps", "5", "--quiet"]) == 1
    err = _err(capsys)
    assert "preset 'micro', not 'cpu'" in err and "checkpoint.pt" in err
    after = {p.name: p.stat().st_mtime_ns for p in (ws / "generator").iterdir()}
    assert after == before  # nothing rewritten, nothing half-written


def test_checkpoint_of_another_world_version(trained, tmp_path, capsys):
    ws = _copy_trained(trained, tmp_path / "ws")
    path = ws / "generator" / "checkpoint.pt"
    ck = load_checkpoint(path)
    ck["identity"] = dict(ck["identity"], world_version=ck["identity"]["world_version"] - 1)
    save_checkpoint(path, {k: v for k, v in ck.items() if k not in ("format", "format_version")})
    assert main(["train-generator", "--workspace", str(ws), "--steps", "50", *MICRO]) == 1
    err = _err(capsys)
    assert "world_version" in err and "checkpoint.pt" in err


def test_not_a_checkpoint(trained, tmp_path, capsys):
    ws = _copy_trained(trained, tmp_path / "ws")
    torch.save({"weights": torch.zeros(3)}, ws / "generator" / "checkpoint.pt")
    assert main(["train-generator", "--workspace", str(ws), "--steps", "5", *MICRO]) == 1
    assert "not a psp player-model checkpoint" in _err(capsys)


def test_steps_and_minutes_are_exclusive(tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["train-generator", "--workspace", str(tmp_path), "--steps", "3", "--minutes", "1"])
    assert e.value.code == 2


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit) as e:
        main(["train-generator", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and "validation.json" in out


def test_time_budget_ends_the_run(mini_world, tmp_path):
    ws = copy_world(mini_world, tmp_path / "ws")
    assert main(["train-generator", "--workspace", str(ws), "--minutes", "0.02", *MICRO]) == 0
    ck = load_checkpoint(ws / "generator" / "checkpoint.pt")
    assert ck["step"] == ck["total_steps"] >= 1
    assert ck["elapsed"] >= 1.2 or ck["step"] >= 20  # it ran until the budget or its estimated end
    # and stopped at the first step boundary after the 1.2 s budget: a step in flight is never cut, and one step
    # of a loaded machine can take seconds, so the slack is two steps at the run's own measured rate
    step_s = ck["elapsed"] / ck["step"]  # the run's mean step
    assert ck["elapsed"] < 1.2 + max(5.0, 2 * step_s)


@pytest.mark.parametrize("given, expected", [(None, "PASSIVE"), ("ACTIVE", "ACTIVE")])
def test_openmp_threads_wait_passively_unless_told(given, expected):
    """Importing ``generator`` before torch (as ``psp`` does) makes OpenMP's idle threads sleep, not spin, unless
    the user's environment already says how they wait."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if given is not None:
        env["OMP_WAIT_POLICY"] = given
    code = "import generator, os; import torch; print(os.environ['OMP_WAIT_POLICY'])"
    out = subprocess.run(
        [sys.executable, "-c", code], env={**env, "PYTHONPATH": str(REPO)}, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == expected


def test_skill_weight_is_recorded_resumes_only_as_trained_and_old_checkpoints_still_load(trained, tmp_path, capsys):
    """--skill-weight is a model parameter: stored in the checkpoint and config.json, its loss in the curve; a run
    cannot continue with another value; a checkpoint from before the field (no key) is a weight-0 model."""
    ws = _copy_trained(trained, tmp_path / "ws")
    path = ws / "generator" / "checkpoint.pt"
    ck = load_checkpoint(path)
    del ck["model_config"]["skill_weight"]  # as written before the field existed
    save_checkpoint(path, {k: v for k, v in ck.items() if k not in ("format", "format_version")})
    assert main(["train-generator", "--workspace", str(ws), "--steps", "40", *MICRO]) == 0  # finished: continues
    assert main(["train-generator", "--workspace", str(ws), "--steps", "45", "--skill-weight", "5", *MICRO]) == 1
    assert "skill_weight" in _err(capsys)
    other = tmp_path / "skill"
    shutil.copytree(trained, other, ignore=shutil.ignore_patterns("checkpoint.pt"))
    assert main(["train-generator", "--workspace", str(other), "--steps", "20", "--skill-weight", "5", *MICRO]) == 0
    cfg = json.loads((other / "generator" / "config.json").read_text())
    assert cfg["model"]["skill_weight"] == 5.0
    assert "skill_head.weight" in load_checkpoint(other / "generator" / "checkpoint.pt")["model"]
    rows = (other / "generator" / "curve.csv").read_text().splitlines()
    assert rows[0].split(",")[-2] == "skill" and float(rows[-1].split(",")[-2]) > 0
