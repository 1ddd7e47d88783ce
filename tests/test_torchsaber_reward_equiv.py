"""The window reward after the 2026-12-12 speed-up equals the implementation before it.

tests/data/window_reward_ref.npz holds the rewards the earlier implementation (git HEAD before the
speed-up) gave for the inputs of tests/_window_reward_cases.py: six 64-frame windows of king-for-a-day
ExpertPlus × 32 candidates (the replay plus drifted, shifted, turned and head-jittered copies), one call
per window and all six as one batched (J = 6) call with other lambdas. The speed-ups since only skip work
that cannot change a result (walks that already stopped, or whose clamped rating is already full) or
reorder float operations (the 2026-12-14 components-first layout), so the rewards must agree to float32
rounding (1e-5; a changed verdict or a walk cut short would move a reward by ≥ 1e-3)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
import _window_reward_cases as W  # noqa: E402

from generator.beatmap import load_beatmap  # noqa: E402
from generator.errors import SimulationError  # noqa: E402
from generator.replay import read_bsor  # noqa: E402
from generator.torchsaber import (  # noqa: E402
    prepare_scene,
    rating,  # noqa: E402
    window_reward,
)
from generator.torchsaber.scene import stack_rows  # noqa: E402

REF = Path(__file__).parent / "data" / "window_reward_ref.npz"


@pytest.fixture(scope="module")
def king(real_data):
    bm = load_beatmap(real_data / "maps" / "king-for-a-day", "ExpertPlus")
    rec = read_bsor(real_data / "replays" / "king-for-a-day-expertplus.bsor")
    scene = prepare_scene(bm, rec.height, rec.metadata.get("jump_distance"), "cpu")
    cases = []
    for i, st in enumerate(W.STARTS):
        f0 = int(np.searchsorted(rec.times, st))
        cases.append((W.candidate_poses(rec.poses, f0, seed=i), rec.times[f0 : f0 + W.T]))
    return scene, cases


def test_window_reward_matches_frozen_reference(king):
    scene, cases = king
    ref = np.load(REF)
    for i, (p, t) in enumerate(cases):
        got = window_reward(scene, torch.from_numpy(p)[None], torch.from_numpy(t)[None], W.LAMBDAS).numpy()
        np.testing.assert_allclose(got, ref[f"single_{i}"], rtol=0, atol=1e-5, err_msg=f"window {i}")
    got = window_reward(
        scene,
        torch.from_numpy(np.stack([c[0] for c in cases])),
        torch.from_numpy(np.stack([c[1] for c in cases])),
        (0.5, 2.0),
    ).numpy()
    np.testing.assert_allclose(got, ref["batched"], rtol=0, atol=1e-5)
    # the reference is not degenerate: candidates differ, some notes are missed or badly cut
    assert ref["batched"].std() > 0.05 and (ref["batched"] < 0.5).any()


def test_two_stage_walks_equal_full_walks(king, monkeypatch):
    """The short first walk + full re-walk of open cuts gives the full walk's ratings (same inputs), and so
    does the staged crossing search (which small inputs skip)."""
    scene, cases = king
    p, t = cases[3]

    def reward():
        return window_reward(scene, torch.from_numpy(p)[None], torch.from_numpy(t)[None]).numpy()

    short = reward()
    monkeypatch.setattr(rating, "_FIRST_WALK", 10_000)
    full = reward()
    np.testing.assert_allclose(short, full, rtol=0, atol=1e-5)
    # a first walk of 1 frame forces almost every cut through the second stage
    monkeypatch.setattr(rating, "_FIRST_WALK", 1)
    np.testing.assert_allclose(reward(), full, rtol=0, atol=1e-5)
    # the crossing searched 1 frame first, then the whole window for the pairs still searching
    monkeypatch.setattr(rating, "_STAGED_MIN_ELEMS", 0)
    monkeypatch.setattr(rating, "_FIRST_CROSS", 1)
    np.testing.assert_allclose(reward(), full, rtol=0, atol=1e-5)


def test_rows_far_apart_are_scored_in_groups_with_the_same_rewards(king, monkeypatch):
    """Rows at distant song positions are split into groups (each simulates only its own objects); the
    rewards equal one simulation of all rows over the union of their objects."""
    from generator.torchsaber import reward as rw

    scene, cases = king
    poses = torch.from_numpy(np.stack([c[0] for c in cases]))
    times = torch.from_numpy(np.stack([c[1] for c in cases]))
    assert len(rw._window_groups(times)) == len(cases)  # windows 30 s+ apart: one group each
    near = times[:1].repeat(3, 1) + torch.tensor([[0.0], [0.2], [0.5]], dtype=times.dtype)
    assert rw._window_groups(near) == [[0, 1, 2]]  # overlapping windows stay together
    grouped = window_reward(scene, poses, times).numpy()
    monkeypatch.setattr(rw, "_window_groups", lambda t: [list(range(t.shape[0]))])
    together = window_reward(scene, poses, times).numpy()
    np.testing.assert_allclose(grouped, together, rtol=0, atol=1e-5)


def test_rows_of_several_heights_in_one_call_equal_each_height_alone(king):
    """A scene of several heights (stack_rows) judges row j on row j's height: one call gives, bit for bit, the
    rewards of each row judged alone on its own height's scene — one window at three heights, and rows far
    apart (scored in groups, each taking its rows of the stacked scene). The heights move the notes enough to
    change these candidates' rewards, so a row judged at another row's height would fail."""
    scene, cases = king
    jd = scene.notes.hjd * 2.0 * scene.notes.njs
    scenes = [prepare_scene(scene.beatmap, h, jd, "cpu") for h in (1.5, 1.8, 2.3)]
    p, t = (torch.from_numpy(x)[None] for x in cases[2])
    alone = [window_reward(s, p, t, W.LAMBDAS) for s in scenes]
    assert not torch.equal(alone[0], alone[1]) and not torch.equal(alone[1], alone[2])
    together = window_reward(stack_rows(scenes), p.expand(3, *p.shape[1:]), t.expand(3, -1), W.LAMBDAS)
    assert all(torch.equal(together[j], alone[j][0]) for j in range(3))
    poses = torch.from_numpy(np.stack([c[0] for c in cases[:3]]))
    times = torch.from_numpy(np.stack([c[1] for c in cases[:3]]))
    grouped = window_reward(stack_rows(scenes), poses, times, W.LAMBDAS)
    for j, s in enumerate(scenes):
        assert torch.equal(grouped[j], window_reward(s, poses[j : j + 1], times[j : j + 1], W.LAMBDAS)[0])
    with pytest.raises(SimulationError):
        window_reward(stack_rows(scenes), poses[:2], times[:2])  # 3 heights' rows, 2 time rows


def test_a_scene_of_several_heights_keeps_each_heights_threads(king, monkeypatch):
    """The threads of a reward call follow each height's rows on their own (the call each height had alone), not
    the stacked call's size: stacking heights never moves a call onto the thread pool, whose split reductions
    can change a reward's last bits."""
    from generator.torchsaber import reward as rw

    scene, cases = king
    jd = scene.notes.hjd * 2.0 * scene.notes.njs
    scenes = [prepare_scene(scene.beatmap, h, jd, "cpu") for h in (1.5, 1.8, 2.3)]
    p, t = (torch.from_numpy(x)[None] for x in cases[2])
    seen = []
    real = rw._cpu_threads
    monkeypatch.setattr(rw, "_cpu_threads", lambda limit, active: seen.append(active) or real(limit, active))
    monkeypatch.setattr(rw, "_SMALL_WORK", p.shape[1] * p.shape[2])  # one row is small work, three are not
    window_reward(stack_rows(scenes), p.expand(3, *p.shape[1:]), t.expand(3, -1))
    window_reward(stack_rows([scenes[0]] * 3), p.expand(3, *p.shape[1:]), t.expand(3, -1))
    assert seen == [True, False]  # three heights' rows: one thread; three rows of one height: the pool
