"""TorchSaber core on synthetic scenes: geometry, cut rules, bombs, walls, batching, errors, reward.

Scripted swings: a hand at a fixed spot turns its blade about the x axis (top → bottom for a
down-swing) through a note's position while the note arrives, so every verdict here follows from the
geometry alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from generator.beatmap.types import Beatmap, Bombs, ColorNotes, TempoMap, Walls
from generator.errors import SimulationError
from generator.torchsaber import (
    OUTCOME_BAD,
    OUTCOME_GOOD,
    OUTCOME_MISS,
    CutConfig,
    Lambdas,
    SimConfig,
    prepare_scene,
    run_scene,
    simulate_batch,
    window_reward,
)
from generator.torchsaber.collide import point_box_distance, segment_box, segment_sphere
from generator.torchsaber.placement import LAYER_END_Y, Z_ARRIVE, height_offset, note_tracks, positions

RATE = 90.0


def make_map(notes=(), bombs=(), walls=(), njs=12.0, jd=12.0) -> Beatmap:
    """notes: (time, x, y, colour, direction); bombs: (time, x, y); walls: (time, dur, x, y, w, h)."""
    n = np.array(notes, dtype=np.float64).reshape(-1, 5)
    b = np.array(bombs, dtype=np.float64).reshape(-1, 3)
    w = np.array(walls, dtype=np.float64).reshape(-1, 6)
    i64 = lambda a: a.astype(np.int64)  # noqa: E731
    cn = ColorNotes(
        time=n[:, 0],
        beat=n[:, 0] * 2,
        x=i64(n[:, 1]),
        y=i64(n[:, 2]),
        color=i64(n[:, 3]),
        direction=i64(n[:, 4]),
        angle=np.zeros(len(n)),
        kind=np.zeros(len(n), np.int64),
        pos_x=n[:, 1].copy(),
        pos_y=n[:, 2].copy(),
    )
    bo = Bombs(time=b[:, 0], beat=b[:, 0] * 2, x=i64(b[:, 1]), y=i64(b[:, 2]))
    wa = Walls(
        time=w[:, 0], beat=w[:, 0] * 2, duration=w[:, 1], x=i64(w[:, 2]), y=i64(w[:, 3]), w=i64(w[:, 4]), h=i64(w[:, 5])
    )
    return Beatmap(
        notes=cn,
        bombs=bo,
        walls=wa,
        tempo=TempoMap.constant(120.0),
        bpm=120.0,
        njs=njs,
        jump_offset=0.0,
        half_jump_beats=1.0,
        jump_duration=jd / njs,
        jump_distance=jd,
        characteristic="Standard",
        difficulty="Expert",
        song_duration=10.0,
        version="test",
        source="test.dat",
    )


def quat_x(angle: np.ndarray) -> np.ndarray:
    """Quaternions (xyzw) of rotations by ``angle`` (rad) about x: +z turns toward −y for angle > 0."""
    return np.stack([np.sin(angle / 2), np.zeros_like(angle), np.zeros_like(angle), np.cos(angle / 2)], -1)


def idle_poses(times: np.ndarray) -> np.ndarray:
    """Head at (0, 1.7, 0); both hands low at the sides, blades pointing down (out of every note's way)."""
    F = times.shape[0]
    p = np.zeros((F, 3, 7))
    p[:, 0, :3] = (0.0, 1.7, 0.0)
    p[:, 0, 6] = 1.0
    p[:, 1, :3] = (-0.5, 0.4, 0.0)
    p[:, 2, :3] = (0.5, 0.4, 0.0)
    p[:, 1:, 3:] = quat_x(np.full(F, math.pi / 2))[:, None]  # +z → −y: blades hang down
    return p


def swing(poses, times, hand, t_cut, x, y, down=True, duration=0.3, z_hand=-0.1):
    """Turn ``hand``'s blade about x through the horizontal at ``t_cut``: from 115° up to 115° down
    (down-swing) or the reverse, the hand at (x, y + 0.15, z_hand)."""
    out = poses.copy()
    m = np.abs(times - t_cut) <= duration / 2
    u = (times[m] - t_cut) / (duration / 2)  # −1 → 1
    ang = np.deg2rad(115.0) * u * (1 if down else -1)  # angle > 0: tip below the hand
    ang = ang + np.deg2rad(8.0)  # horizontal a little after t_cut, at the note's y
    out[m, hand, :3] = (x, y + 0.15, z_hand)
    out[m, hand, 3:] = quat_x(ang)
    return out


def timeline(t_end=3.0, rate=RATE):
    return np.arange(0.0, t_end, 1.0 / rate)


def note_xy(x, y, height=1.8):
    return (x - 1.5) * 0.6, LAYER_END_Y[y] + height_offset(height)


def run1(bm, poses, times, cfg=None):
    return simulate_batch(bm, poses[None], times, 1.8, device="cpu", config=cfg)[0]


# ----------------------------------------------------------------------------- primitives


def test_segment_box_hits_misses_and_entry():
    lo, hi = torch.tensor([-1.0, -1, -1]), torch.tensor([1.0, 1, 1])
    p0 = torch.tensor([[-3.0, 0, 0], [-3.0, 2, 0], [0.0, 0, 0], [2.0, 0, 0]])
    p1 = torch.tensor([[3.0, 0, 0], [3.0, 2, 0], [0.0, 0.5, 0], [2.0, 0, 0]])
    hit, s = segment_box(p0, p1, lo, hi)
    assert hit.tolist() == [True, False, True, False]
    assert s[0].item() == pytest.approx(1 / 3, abs=1e-6)  # enters at x = −1
    assert s[2].item() == 0.0  # starts inside
    assert segment_sphere(torch.tensor([[-1.0, 0.1, 0]]), torch.tensor([[1.0, 0.1, 0]]), 0.18).item()
    assert not segment_sphere(torch.tensor([[-1.0, 0.2, 0]]), torch.tensor([[1.0, 0.2, 0]]), 0.18).item()
    assert point_box_distance(torch.tensor([3.0, 0.0]), torch.tensor([0.0, 0]), torch.tensor([1.0, 1])).item() == 2.0


def test_placement_arrives_at_layer_height_and_rises_from_the_floor():
    bm = make_map(notes=[(2.0, 0, 2, 0, 1), (2.0, 3, 0, 1, 1)])
    tr = note_tracks(bm, 2.02, 12.0)
    hz = torch.zeros(2)
    at = positions(tr, torch.tensor([2.0, 2.0], dtype=torch.float64), hz)
    start = positions(tr, torch.tensor([1.5, 1.5], dtype=torch.float64), hz)
    off = (2.02 - 1.8) * 0.5
    assert at[0].tolist() == pytest.approx([-0.9, 1.90 + off, Z_ARRIVE], abs=1e-4)
    assert at[1].tolist() == pytest.approx([0.9, 0.85 + off, Z_ARRIVE], abs=1e-4)
    assert start[:, 1].tolist() == pytest.approx([0.25, 0.25], abs=1e-4)  # jump starts at the floor grid
    assert start[:, 2].tolist() == pytest.approx([Z_ARRIVE + 6.0] * 2, abs=1e-3)  # half a jump away
    assert height_offset(3.0) == 0.6 and height_offset(1.0) == -0.2 and height_offset(float("nan")) == 0.0


# ----------------------------------------------------------------------------- cut rules


@pytest.fixture()
def down_note_scene():
    t = timeline()
    bm = make_map(notes=[(1.5, 2, 0, 1, 1)])  # blue, lane 2, bottom, down arrow
    x, y = note_xy(2, 0)
    return bm, t, x, y


def test_scripted_down_swing_is_a_good_cut_with_full_ratings(down_note_scene):
    bm, t, x, y = down_note_scene
    p = swing(idle_poses(t), t, 2, 1.5, x, y, down=True)
    r = run1(bm, p, t)
    assert r.outcome.tolist() == [OUTCOME_GOOD]
    assert r.pre[0] > 0.95 and r.post[0] > 0.95  # 115° + 115° swing: ≥ 100° before, ≥ 60° after
    assert abs(r.cut_time[0] - 1.5) < 0.1
    assert r.score == pytest.approx(r.swing[0])


def test_wrong_direction_wrong_saber_and_no_swing(down_note_scene):
    bm, t, x, y = down_note_scene
    up = run1(bm, swing(idle_poses(t), t, 2, 1.5, x, y, down=False), t)
    assert up.outcome.tolist() == [OUTCOME_BAD]  # up-swing through a down arrow
    wrong = run1(bm, swing(idle_poses(t), t, 1, 1.5, x, y, down=True), t)
    assert wrong.outcome.tolist() == [OUTCOME_BAD]  # red saber through a blue note
    idle = run1(bm, idle_poses(t), t)
    assert idle.outcome.tolist() == [OUTCOME_MISS]
    assert idle.score == 0.0 and up.score == 0.0


def test_swing_too_early_or_too_late_misses(down_note_scene):
    bm, t, x, y = down_note_scene
    early = run1(bm, swing(idle_poses(t), t, 2, 1.0, x, y), t)
    late = run1(bm, swing(idle_poses(t), t, 2, 2.0, x, y), t)
    assert early.outcome.tolist() == [OUTCOME_MISS] and late.outcome.tolist() == [OUTCOME_MISS]


def test_short_swing_rates_lower(down_note_scene):
    bm, t, x, y = down_note_scene
    full = run1(bm, swing(idle_poses(t), t, 2, 1.5, x, y, duration=0.3), t)
    p = swing(idle_poses(t), t, 2, 1.5, x, y, duration=0.3)
    hold = (t > 1.53) & (t < 1.9)  # stop the blade right after the cut
    k = np.flatnonzero(t > 1.53)[0]
    p[hold, 2] = p[k, 2]
    short = run1(bm, p, t)
    assert short.outcome.tolist() == [OUTCOME_GOOD]
    assert short.post[0] < full.post[0] - 0.2


def test_dot_note_takes_any_direction():
    t = timeline()
    bm = make_map(notes=[(1.5, 2, 0, 1, 8)])
    x, y = note_xy(2, 0)
    for down in (True, False):
        assert run1(bm, swing(idle_poses(t), t, 2, 1.5, x, y, down=down), t).outcome.tolist() == [OUTCOME_GOOD]


def test_slow_swing_is_bad():
    t = timeline()
    bm = make_map(notes=[(1.5, 2, 0, 1, 1)])
    x, y = note_xy(2, 0)
    cfg = SimConfig(cut=CutConfig(min_speed=50.0))  # the same swing, but below the speed bar
    assert run1(bm, swing(idle_poses(t), t, 2, 1.5, x, y), t, cfg).outcome.tolist() == [OUTCOME_BAD]


# ----------------------------------------------------------------------------- bombs and walls


def test_bomb_counts_once_however_long_the_blade_stays():
    t = timeline()
    bm = make_map(notes=[(2.5, 0, 0, 0, 1)], bombs=[(1.5, 2, 0)])
    x, y = note_xy(2, 0)
    p = idle_poses(t)
    # the right blade held horizontal through the bomb's path for a long time
    m = (t > 1.0) & (t < 2.0)
    p[m, 2, :3] = (x, y, -0.2)
    p[m, 2, 3:] = quat_x(np.zeros(m.sum()))
    r = run1(bm, p, t)
    assert r.bomb_hit.tolist() == [True] and r.bomb_hits == 1
    assert run1(bm, idle_poses(t), t).bomb_hits == 0


def test_walls_full_crouch_and_far_face():
    t = timeline(6.0)
    # a full wall over lanes 1-2 from t=1 for 0.5 s, a crouch wall over all lanes from t=3 for 0.5 s
    bm = make_map(notes=[(5.5, 0, 0, 0, 1)], walls=[(1.0, 0.5, 1, 0, 2, 5), (3.0, 0.5, 0, 2, 4, 3)])
    standing = idle_poses(t)
    r = run1(bm, standing, t)
    assert r.wall_hit.tolist() == [True, True] and r.wall_frames > 0
    crouch = standing.copy()
    crouch[:, 0, 1] = 1.0  # below the crouch wall (bottom 0.1 + 1.2 m)
    crouch[:, 0, 0] = -1.5  # beside the full wall
    r2 = run1(bm, crouch, t)
    assert r2.wall_hit.tolist() == [False, False] and r2.wall_frames == 0
    # the wall is njs × duration = 6 m deep: inside for 0.5 s, not 0.5 + 0.9 / 12 s
    assert r.wall_frames <= int((0.5 + 0.05) * RATE) + 0 + int(0.5 * RATE) + 4


# ----------------------------------------------------------------------------- batching, devices, errors


def _candidates(t, x, y):
    base = idle_poses(t)
    return np.stack(
        [swing(base, t, 2, 1.5, x, y), swing(base, t, 2, 1.5, x, y, down=False), base, swing(base, t, 1, 1.5, x, y)]
    )


def test_batch_equals_single_runs(down_note_scene):
    bm, t, x, y = down_note_scene
    cand = _candidates(t, x, y)
    batch = simulate_batch(bm, cand, t, 1.8, device="cpu")
    singles = [run1(bm, c, t) for c in cand]
    assert [b.outcome.tolist() for b in batch] == [[OUTCOME_GOOD], [OUTCOME_BAD], [OUTCOME_MISS], [OUTCOME_BAD]]
    for b, s in zip(batch, singles):
        assert b.outcome.tolist() == s.outcome.tolist()
        np.testing.assert_allclose(b.pre, s.pre, atol=1e-6)
        np.testing.assert_allclose(b.post, s.post, atol=1e-6)


def test_chunking_does_not_change_results(down_note_scene):
    bm, t, x, y = down_note_scene
    many = make_map(notes=[(0.6 + 0.2 * k, k % 4, k % 3, k % 2, 1) for k in range(10)])
    cand = _candidates(t, x, y)
    a = simulate_batch(many, cand, t, 1.8, device="cpu")
    b = simulate_batch(many, cand, t, 1.8, device="cpu", config=SimConfig(cut=CutConfig(chunk_elements=1)))
    for ra, rb in zip(a, b):
        assert ra.outcome.tolist() == rb.outcome.tolist()
        np.testing.assert_allclose(ra.pre, rb.pre, atol=1e-6)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA not available")
def test_cuda_matches_cpu(down_note_scene):
    bm, t, x, y = down_note_scene
    cand = _candidates(t, x, y)
    a = simulate_batch(bm, cand, t, 1.8, device="cpu")
    b = simulate_batch(bm, cand, t, 1.8, device="cuda")
    for ra, rb in zip(a, b):
        assert ra.outcome.tolist() == rb.outcome.tolist()
        np.testing.assert_allclose(ra.pre, rb.pre, atol=1e-4)


def test_bad_inputs_raise_simulation_errors(down_note_scene):
    bm, t, x, y = down_note_scene
    p = idle_poses(t)
    p[10, 1, 0] = np.nan
    with pytest.raises(SimulationError, match="NaN"):
        run1(bm, p, t)
    with pytest.raises(SimulationError):
        simulate_batch(bm, np.zeros((2, 5, 3)), t[:5], 1.8, device="cpu")
    with pytest.raises(SimulationError, match="non-decreasing"):
        run1(bm, idle_poses(t), t[::-1].copy())


# ----------------------------------------------------------------------------- reward


def test_window_reward_ranks_candidates(down_note_scene):
    bm, t, x, y = down_note_scene
    scene = prepare_scene(bm, 1.8, 12.0, "cpu")
    cand = torch.as_tensor(_candidates(t, x, y), dtype=torch.float32)
    lo, hi = np.searchsorted(t, 1.5 - 0.45), np.searchsorted(t, 1.5 + 0.25)
    win = cand[:, lo:hi].unsqueeze(0)  # (1, 4, T, 3, 7)
    r = window_reward(scene, win, torch.as_tensor(t[lo:hi]).unsqueeze(0), Lambdas(1.0, 1.0))
    assert r.shape == (1, 4)
    assert r[0, 0] > 0.9 and r[0, 0] > r[0, 1] and r[0, 0] > r[0, 2]
    assert r[0, 1].item() == 0.0 and r[0, 2].item() == 0.0


def test_window_reward_bomb_and_wall_terms():
    t = timeline(4.0)
    bm = make_map(notes=[(3.5, 0, 0, 0, 1)], bombs=[(1.5, 2, 0)], walls=[(1.0, 1.0, 1, 0, 2, 5)])
    scene = prepare_scene(bm, 1.8, 12.0, "cpu")
    x, y = note_xy(2, 0)
    safe = idle_poses(t)
    safe[:, 0, 0] = -1.5  # head beside the wall
    bad = safe.copy()
    bad[:, 0, 0] = 0.0  # head inside the wall
    m = (t > 1.0) & (t < 2.0)
    bad[m, 2, :3] = (x, y, -0.2)
    bad[m, 2, 3:] = quat_x(np.zeros(m.sum()))  # blade in the bomb's path
    win = torch.as_tensor(np.stack([safe, bad]), dtype=torch.float32).unsqueeze(0)
    times = torch.as_tensor(t).unsqueeze(0)
    r_plain = window_reward(scene, win, times, Lambdas(0.0, 0.0))
    r = window_reward(scene, win, times, Lambdas(2.0, 1.0))
    assert r_plain[0, 0] == r_plain[0, 1] == 0.0  # no colour note hit by either
    assert r[0, 0].item() > r[0, 1].item()
    assert r[0, 1].item() == pytest.approx(-2.0 + float(run_scene(scene, win, times).wall_bonus[0, 1]), abs=1e-5)
    assert float(run_scene(scene, win, times).wall_bonus[0, 0]) > -1.0


def test_left_handed_recording_is_mirrored(down_note_scene):
    bm, t, x, y = down_note_scene  # blue note, lane 2
    # a left-handed player sees the mirrored map (red note, lane 1) and cuts it with the left hand
    p = swing(idle_poses(t), t, 1, 1.5, -x, y)
    lefty = simulate_batch(bm, p[None], t, 1.8, left_handed=True, device="cpu")[0]
    righty = simulate_batch(bm, p[None], t, 1.8, left_handed=False, device="cpu")[0]
    assert lefty.outcome.tolist() == [OUTCOME_GOOD]
    assert righty.outcome.tolist() != [OUTCOME_GOOD]


def test_window_reward_rows_are_independent():
    """Rows (jobs) with their own frame times give what each gives alone."""
    t = timeline(4.0)
    bm = make_map(notes=[(1.5, 2, 0, 1, 1), (2.5, 1, 0, 0, 1)])
    x, y = note_xy(2, 0)
    x2, _ = note_xy(1, 0)
    good = swing(swing(idle_poses(t), t, 2, 1.5, x, y), t, 1, 2.5, x2, y)
    cand = torch.as_tensor(np.stack([good, idle_poses(t)]), dtype=torch.float32)
    scene = prepare_scene(bm, 1.8, 12.0, "cpu")
    a0, b0 = np.searchsorted(t, 1.0), np.searchsorted(t, 2.0)
    T = b0 - a0
    win = torch.stack([cand[:, a0 : a0 + T], cand[:, b0 : b0 + T]])
    times = torch.as_tensor(np.stack([t[a0 : a0 + T], t[b0 : b0 + T]]))
    both = window_reward(scene, win, times)
    for j in range(2):
        torch.testing.assert_close(both[j : j + 1], window_reward(scene, win[j : j + 1], times[j : j + 1]))
    assert both[:, 0].min() > 0.9 and both[:, 1].max() == 0.0


def test_window_reward_equals_the_full_scene_masked_to_the_window():
    """Dropping the objects outside the window (a slice of the time-sorted map) changes no reward:
    the reward is the full scene's run with the window's note mask, bombs counted inside it."""
    t = timeline(4.0)
    bm = make_map(
        notes=[(1.0, 1, 0, 0, 1), (1.5, 2, 0, 1, 1), (1.9, 1, 0, 0, 1), (2.5, 2, 0, 1, 1)],
        bombs=[(1.2, 3, 0), (2.8, 3, 0)],
    )
    x, y = note_xy(2, 0)
    x1, _ = note_xy(1, 0)
    p = swing(swing(swing(idle_poses(t), t, 2, 1.5, x, y), t, 1, 1.9, x1, y), t, 1, 1.0, x1, y)
    cand = torch.as_tensor(np.stack([p, idle_poses(t)]), dtype=torch.float32)
    scene = prepare_scene(bm, 1.8, 12.0, "cpu")
    lo, hi = np.searchsorted(t, 1.3), np.searchsorted(t, 2.1)
    win, wt = cand[:, lo:hi].unsqueeze(0), torch.as_tensor(t[lo:hi]).unsqueeze(0)
    r = window_reward(scene, win, wt, Lambdas(1.0, 1.0))
    nt = scene.notes.time.view(1, -1)
    full = run_scene(scene, win, wt, note_mask=(nt >= wt[:, :1]) & (nt <= wt[:, -1:]))
    torch.testing.assert_close(r, full.score + full.wall_bonus)  # no bomb due inside the window
    assert r[0, 0] > 0.9 and r[0, 1] == 0.0
    from dataclasses import replace

    unsorted = replace(scene, time_sorted=False)  # the fallback (boolean selection) agrees
    torch.testing.assert_close(window_reward(unsorted, win, wt, Lambdas(1.0, 1.0)), r)


def test_game_cut_box_is_the_blade_widened_toward_the_previous_midpoint():
    """A 1 m blade turning 90° about its hilt between two frames (up → right, in the note's x-y plane):
    its keypoints' straight paths ("quad") cover the triangle between the two blades, while the game's
    NoteCutter rectangle (ThreePointsToBox: the blade now, widened to the previous blade's midpoint) is
    x ∈ [0, 1], y ∈ [0, 0.5] from the hilt. A bad-cut cube (±0.2 m) centred 0.95 m up is inside the
    triangle only; one at (0.5, 0.3) is inside both."""
    from generator.torchsaber.cuts import note_contacts
    from generator.torchsaber.placement import positions as note_positions

    bm = make_map(notes=[(1.0, 1, 1, 0, 8)])  # red dot, lane 1, layer 1
    scene = prepare_scene(bm, 1.8, 12.0, "cpu")
    times = torch.tensor([[0.99, 1.0]], dtype=torch.float64)
    head = torch.tensor([0.0, 1.7, 0.0]).expand(1, 1, 2, 3)
    c = note_positions(scene.notes, torch.tensor([1.0], dtype=torch.float64), torch.zeros(1))[0]
    dirs = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # blade direction at frames 0 and 1

    def cut(swept, centre_from_hilt):
        hilt = (c - torch.tensor(centre_from_hilt)).expand(2, 3)
        tip = hilt + dirs
        # saber 0 (the note's colour) far away; saber 1 swings: only the 0.4 m cube can register it
        hl = torch.stack([hilt + 5.0, hilt], 1)[None, None]  # (J, C, F, 2, 3)
        tp = torch.stack([tip + 5.0, tip], 1)[None, None]
        cfg = CutConfig(swept=swept, blade_start=0.0)
        return bool(note_contacts(scene.notes, scene.colour, scene.dot, hl, tp, head, times, cfg).cut[0, 0, 0])

    assert cut("quad", (0.0, 0.95, 0.0)) and not cut("game", (0.0, 0.95, 0.0))
    assert cut("quad", (0.5, 0.3, 0.0)) and cut("game", (0.5, 0.3, 0.0))
    assert not cut("quad", (0.9, 0.9, 0.0)) and not cut("game", (0.9, 0.9, 0.0))  # beyond both
