"""TorchSaber's one judgement step (step.judge) behind run_scene and window_reward; Scene.window; the reward's
committed context frames. Synthetic scenes and scripted swings (tests/test_torchsaber_core.py)."""

from __future__ import annotations

import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_torchsaber_core import idle_poses, make_map, note_xy, quat_x, swing, timeline  # noqa: E402

from generator.beatmap.types import KIND_ARC_HEAD, KIND_CHAIN_HEAD, KIND_CHAIN_LINK  # noqa: E402
from generator.errors import SimulationError  # noqa: E402
from generator.torchsaber import Lambdas, judge, prepare_scene, run_scene, window_reward  # noqa: E402


def _as_window(poses: list[np.ndarray], t: np.ndarray, lo: int, hi: int):
    """Candidates' frames lo:hi as a (1, C, T, 3, 7) window and its (1, T) times."""
    p = torch.as_tensor(np.stack(poses)[:, lo:hi], dtype=torch.float32).unsqueeze(0)
    return p, torch.as_tensor(t[lo:hi]).unsqueeze(0)


@pytest.fixture()
def two_notes():
    """Blue down notes at 1.0 s and 1.5 s (lane 2, bottom), a bomb at 1.0 s in lane 0 and a wall over
    lane 0 from 0.9 s for 0.1 s; candidates: both notes cut, only the first cut (the blade then
    through the bomb) with the head in the wall, idle."""
    t = timeline(3.0)
    bm = make_map(notes=[(1.0, 2, 0, 1, 1), (1.5, 2, 0, 1, 1)], bombs=[(1.0, 0, 0)], walls=[(0.9, 0.1, 0, 0, 1, 5)])
    x, y = note_xy(2, 0)
    xb, yb = note_xy(0, 0)
    both = swing(swing(idle_poses(t), t, 2, 1.0, x, y), t, 2, 1.5, x, y)
    first = swing(idle_poses(t), t, 2, 1.0, x, y)
    m = (t > 0.8) & (t < 1.2)
    first[m, 1, :3] = (xb, yb, -0.2)
    first[m, 1, 3:] = quat_x(np.zeros(m.sum()))  # left blade held in the bomb's path
    first[(t > 0.8) & (t < 1.3), 0, 0] = -0.9  # head inside the wall while it passes
    return prepare_scene(bm, 1.8, 12.0, "cpu"), t, [both, first, idle_poses(t)]


def test_run_scene_is_the_step_plus_outcome_tables(two_notes):
    """run_scene's ratings, swing, score, bomb and wall results are judge's; the step without cut points
    reaches the same verdicts and ratings as with them."""
    scene, t, cand = two_notes
    p, wt = _as_window(cand, t, 0, len(t))
    res = run_scene(scene, p, wt)
    full, lean = judge(scene, p, wt, cut_points=True), judge(scene, p, wt)
    assert lean.contacts.points is None and full.contacts.points is not None
    for f in ("cut", "right", "frame", "saber", "dir_dev", "speed", "centre"):
        torch.testing.assert_close(getattr(lean.contacts, f), getattr(full.contacts, f), rtol=0, atol=0)
    for f in ("good", "pre", "post", "swing", "score", "bomb_hit", "bombs"):
        torch.testing.assert_close(getattr(lean, f), getattr(full, f), rtol=0, atol=0)
    for got, want in (
        (res.pre, full.pre),
        (res.post, full.post),
        (res.swing, full.swing),
        (res.score, full.score),
        (res.bomb_hit, full.bomb_hit),
        (res.wall_bonus, full.walls.bonus),
    ):
        torch.testing.assert_close(got, want, rtol=0, atol=0)
    assert res.score[0].tolist() == pytest.approx([1.0, 0.5, 0.0], abs=1e-3)


def test_window_reward_with_context_is_the_steps_masked_judgement(two_notes):
    """A reward with context frames = judge on the same frames with the window proper's notes and bombs
    counted and the walls judged after the context (by a brute-force mask of song times)."""
    scene, t, cand = two_notes
    c0, a, b = np.searchsorted(t, 0.8), np.searchsorted(t, 1.2), np.searchsorted(t, 1.9)
    p, wt = _as_window(cand, t, c0, b)
    k = int(a - c0)
    lam = Lambdas(2.0, 0.5)
    got = window_reward(scene, p, wt, lam, context_frames=k)
    lo, hi = t[a - 1], t[b - 1]
    due = lambda times: torch.as_tensor((times > lo) & (times <= hi))[None]  # noqa: E731
    v = judge(
        scene, p, wt, note_mask=due(scene.beatmap.notes.time), bomb_mask=due(scene.beatmap.bombs.time), context_frames=k
    )
    torch.testing.assert_close(got, v.score - 2.0 * v.bombs + 0.5 * v.walls.bonus, rtol=0, atol=1e-6)
    # and without context the step's window is every frame: [first, last] song times
    k0 = judge(
        scene,
        p,
        wt,
        note_mask=torch.as_tensor((scene.beatmap.notes.time >= t[c0]) & (scene.beatmap.notes.time <= hi))[None],
        bomb_mask=torch.as_tensor((scene.beatmap.bombs.time >= t[c0]) & (scene.beatmap.bombs.time <= hi))[None],
    )
    torch.testing.assert_close(
        window_reward(scene, p, wt, lam), k0.score - 2.0 * k0.bombs + 0.5 * k0.walls.bonus, rtol=0, atol=1e-6
    )


def test_context_objects_do_not_count(two_notes):
    """Context frames 0.8–1.2 s hold the first note, the bomb and the wall: with them as context only the
    second note counts (the candidate that cut the first note, hit the bomb and stood in the wall scores
    0), without it all of them count."""
    scene, t, cand = two_notes
    c0, a, b = np.searchsorted(t, 0.8), np.searchsorted(t, 1.2), np.searchsorted(t, 1.9)
    p, wt = _as_window(cand, t, c0, b)
    ctx = window_reward(scene, p, wt, Lambdas(1.0, 1.0), context_frames=int(a - c0))
    plain = window_reward(scene, p, wt, Lambdas(1.0, 1.0))
    assert ctx[0].tolist() == pytest.approx([1.0, 0.0, 0.0], abs=1e-3)
    assert plain[0, 0].item() == pytest.approx(1.0, abs=1e-3)
    assert plain[0, 1].item() < 0.5 - 1.0 - 0.5  # half the notes, one bomb, the head in the wall


def test_back_swing_in_the_context_raises_the_before_cut_rating(two_notes):
    """The window proper starts 0.05 s before the second note's swing reaches it: with the earlier frames
    as context its before-cut rating walks the whole back-swing (full rating); the same window without
    them only sees the end of it."""
    scene, t, cand = two_notes
    c0, a, b = np.searchsorted(t, 1.2), np.searchsorted(t, 1.45), np.searchsorted(t, 1.9)
    k = int(a - c0)
    p, wt = _as_window(cand[:1], t, c0, b)
    p_short, wt_short = _as_window(cand[:1], t, a, b)
    with_ctx = judge(scene, p, wt, context_frames=k).pre[0, 0, 1]
    without = judge(scene, p_short, wt_short).pre[0, 0, 1]
    assert with_ctx > 0.99 and without < with_ctx - 0.3
    r_ctx = window_reward(scene, p, wt, context_frames=k)
    r_short = window_reward(scene, p_short, wt_short)
    assert r_ctx[0, 0].item() == pytest.approx(1.0, abs=1e-3) and r_short[0, 0] < r_ctx[0, 0] - 0.2
    with pytest.raises(SimulationError, match="context_frames"):
        window_reward(scene, p, wt, context_frames=wt.shape[1])


def _random_scene(seed: int):
    g = np.random.default_rng(seed)
    n_notes, n_bombs, n_walls = 60, 15, 10
    notes = [
        (float(tt), int(g.integers(4)), int(g.integers(3)), int(g.integers(2)), int(g.integers(9)))
        for tt in np.sort(g.uniform(0, 20, n_notes))
    ]
    notes[10] = (notes[9][0],) + notes[10][1:]  # two notes at one time
    bombs = [(float(tt), int(g.integers(4)), int(g.integers(3))) for tt in np.sort(g.uniform(0, 20, n_bombs))]
    walls = [
        (float(g.uniform(0, 20)), float(g.uniform(0.05, 3.0)), int(g.integers(4)), 0, 1, 5) for _ in range(n_walls)
    ]
    bm = make_map(notes=notes, bombs=bombs, walls=walls)
    kinds = g.choice([0, KIND_CHAIN_HEAD, KIND_CHAIN_LINK, KIND_ARC_HEAD], n_notes)
    bm = replace(bm, notes=replace(bm.notes, kind=kinds))
    return prepare_scene(bm, 1.75, 11.0, "cpu")


@pytest.mark.parametrize("sorted_", [True, False])
def test_scene_window_keeps_exactly_the_brute_force_selection(sorted_):
    scene = _random_scene(3)
    scene = scene if sorted_ else replace(scene, time_sorted=False)
    nt, bt = scene.notes.time.numpy(), scene.bombs.time.numpy()
    wt, wd = scene.walls.time.numpy(), scene.walls.duration.numpy()
    spans = [(2.0, 5.0), (nt[9], nt[20]), (bt[3], bt[3]), (-5.0, -1.0), (19.0, 30.0), (-1.0, 25.0), (7.3, 7.31)]
    for lo, hi in spans:
        w = scene.window(float(lo), float(hi))
        keep_n = np.flatnonzero((nt >= lo) & (nt <= hi))
        keep_b = np.flatnonzero((bt >= lo) & (bt <= hi))
        keep_w = np.flatnonzero((wt <= hi + 1.0) & (wt + wd >= lo - 1.0))
        for f in fields(scene.notes):
            if f.name not in ("njs", "hjd"):
                np.testing.assert_array_equal(getattr(w.notes, f.name).numpy(), getattr(scene.notes, f.name)[keep_n])
                np.testing.assert_array_equal(getattr(w.bombs, f.name).numpy(), getattr(scene.bombs, f.name)[keep_b])
        for f in ("colour", "dot", "scoring_note"):
            np.testing.assert_array_equal(getattr(w, f).numpy(), getattr(scene, f).numpy()[keep_n])
        np.testing.assert_array_equal(w.kind, scene.kind[keep_n])
        np.testing.assert_array_equal(w.swing_coef.numpy(), scene.swing_coef.numpy()[:, keep_n])
        for f in fields(scene.walls):
            if f.name != "njs":
                np.testing.assert_array_equal(getattr(w.walls, f.name).numpy(), getattr(scene.walls, f.name)[keep_w])
        assert (w.notes.njs, w.notes.hjd, w.walls.njs) == (scene.notes.njs, scene.notes.hjd, scene.walls.njs)
        assert w.beatmap is scene.beatmap
