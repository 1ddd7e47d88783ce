"""Swing ratings: analytic swings, the game's walk limits, batching, and agreement with real replays."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from generator.torchsaber import rating as R
from generator.torchsaber.rating import note_plane_crossing, recorded_cut_ratings, swing_agreement, swing_ratings

HZ = 90.0


def rotating_blade(angles_deg: np.ndarray, axis=(0.0, 0.0, 1.0), start=(0.0, 1.0, 0.0), hilt=(0.0, 1.0, 0.3)):
    """Hilt fixed, blade of 1 m rotated about ``axis`` by ``angles_deg`` (F,) from direction ``start``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    v = np.asarray(start, float)
    a = np.deg2rad(np.asarray(angles_deg, float))[:, None]
    d = v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * (axis @ v) * (1 - np.cos(a))  # Rodrigues
    h = np.broadcast_to(np.asarray(hilt, float), d.shape).copy()
    return torch.tensor(h)[None], torch.tensor(h + d)[None]


def profile(before: float, after: float, speed: float = 750.0, rest: float = 0.3):
    """Angle (deg) per frame: rest, swing ``before`` degrees to the cut at 0, ``after`` past it, rest."""
    t_b, t_a = before / speed, after / speed
    t = np.arange(-(t_b + rest), t_a + rest, 1.0 / HZ)
    ang = np.clip(t * speed, -before, after)
    return t, ang


def cut_between(hilt, tip, t, ang, cut_angle=0.0):
    """Cut at the frame after the blade passes ``cut_angle``; cut blade interpolated exactly."""
    k = int(np.searchsorted(ang, cut_angle, side="right"))
    h, tp = rotating_blade(np.array([cut_angle]))
    return (torch.tensor([[k]]), h[:, :1].clone(), tp[:, :1].clone())


def rate(before, after, clamp=True, speed=750.0):
    t, ang = profile(before, after, speed=speed)
    hilt, tip = rotating_blade(ang)
    k, ch, ct = cut_between(hilt, tip, t, ang)
    return swing_ratings(hilt, tip, torch.tensor(t), k, ch, ct, clamp=clamp)


def test_full_swing_rates_one():
    pre, post = rate(150.0, 90.0)
    assert pre.item() == pytest.approx(1.0) and post.item() == pytest.approx(1.0)
    raw_pre, _ = rate(150.0, 90.0, clamp=False)
    # the whole 150° lies within the 0.4 s walk in one plane: the sum is exactly the swept angle
    assert raw_pre.item() == pytest.approx(1.5, abs=1e-6)


def test_half_backswing_rates_half_and_short_follow_through_less():
    pre, post = rate(50.0, 30.0)
    assert pre.item() == pytest.approx(0.5, abs=1e-6)
    assert post.item() == pytest.approx(0.5, abs=1e-6)
    pre2, post2 = rate(80.0, 45.0)
    assert pre2.item() == pytest.approx(0.8, abs=1e-6) and post2.item() == pytest.approx(0.75, abs=1e-6)


def test_walk_stops_after_04_seconds():
    # 300°/s: the walk back reaches only ~0.4 s (+ one frame, the game's loop test) of a 200° swing
    pre, _ = rate(200.0, 90.0, clamp=False, speed=300.0)
    assert 0.4 * 300 / 100 <= pre.item() <= (0.4 + 2 / HZ) * 300 / 100 + 1e-9
    _, post = rate(60.0, 200.0, clamp=False, speed=100.0)  # slow follow-through: 0.4 s × 100°/s = 40°
    assert post.item() == pytest.approx(40.0 / 60.0, abs=100.0 / HZ / 60 + 1e-6)


def two_plane_swing(first_axis, first_deg=80.0, second_deg=60.0, after=90.0, speed=600.0):
    """Swing ``first_deg`` about ``first_axis`` (⟂ y) ending on +y, then about z through the cut at 60°.

    Both parts are great circles, so their segment normals are exactly ∓first_axis and ∓z."""
    step = speed / HZ
    a1 = np.arange(-first_deg, 0.0, step)  # first part, ends just before +y
    a2 = np.arange(0.0, second_deg + after + step, step)  # second part from +y
    dirs = [rotating_blade(np.array([a1[0]]), axis=first_axis)[1][0, 0] - torch.tensor([0.0, 1.0, 0.3])] * 10
    for a in a1:
        h, tp = rotating_blade(np.array([a]), axis=first_axis)
        dirs.append((tp - h)[0, 0])
    for a in a2:
        h, tp = rotating_blade(np.array([a]))
        dirs.append((tp - h)[0, 0])
    dirs += [dirs[-1]] * 10
    d = torch.stack(dirs).double()
    hilt = torch.zeros_like(d) + torch.tensor([0.0, 1.0, 0.3], dtype=torch.float64)
    t = torch.arange(d.shape[0], dtype=torch.float64) / HZ
    k = 10 + len(a1) + int(np.searchsorted(a2, second_deg, side="right"))
    h60, tp60 = rotating_blade(np.array([second_deg]))
    return hilt[None], (hilt + d)[None], t, torch.tensor([[k]]), h60, tp60


def test_plane_change_beyond_90_degrees_stops_the_walk():
    # first part swept in a plane whose normal is 100° from the final swing's: the walk stops there
    tilt = math.radians(100.0)
    hilt, tip, t, k, ch, ct = two_plane_swing(first_axis=(math.sin(tilt), 0.0, math.cos(tilt)))
    pre, _ = swing_ratings(hilt, tip, t, k, ch, ct, clamp=False)
    assert pre.item() == pytest.approx(0.6, abs=0.01)
    # the same 80° swept in the final plane counts in full: 80 + 60 → 1.4 unclamped, 1 clamped
    hilt2, tip2, t2, k2, ch2, ct2 = two_plane_swing(first_axis=(0.0, 0.0, 1.0))
    pre2, _ = swing_ratings(hilt2, tip2, t2, k2, ch2, ct2, clamp=False)
    assert pre2.item() == pytest.approx(1.4, abs=0.01)
    assert swing_ratings(hilt2, tip2, t2, k2, ch2, ct2)[0].item() == 1.0


def test_normal_fade_between_75_and_90_degrees():
    # a first plane tilted 82.5° from the final one is weighted (90 − 82.5) / 15 = 0.5
    tilt = math.radians(82.5)
    hilt, tip, t, k, ch, ct = two_plane_swing(first_axis=(math.sin(tilt), 0.0, math.cos(tilt)))
    pre, _ = swing_ratings(hilt, tip, t, k, ch, ct, clamp=False)
    assert pre.item() == pytest.approx((60.0 + 80.0 * 0.5) / 100.0, abs=0.02)


def test_not_crossed_fallback_uses_whole_segments():
    t, ang = profile(100.0, 60.0)
    hilt, tip = rotating_blade(ang)
    k = int(np.searchsorted(ang, 0.0, side="right"))
    kk = torch.tensor([[k]])
    pre, post = swing_ratings(
        hilt, tip, torch.tensor(t), kk, hilt[:, [k]], tip[:, [k]], crossed=torch.tensor([[False]]), clamp=False
    )
    seg, _ = R.blade_segments(hilt, tip)
    # before: everything swept up to frame k; after: segment k plus what follows it
    assert pre.item() * 100 == pytest.approx(float(ang[k] + 100.0), abs=1e-6)
    assert post.item() * 60 >= float(seg[0, k]) + 1e-9


def random_swings(B=3, F=200, seed=0):
    g = torch.Generator().manual_seed(seed)
    t = torch.cumsum(torch.full((F,), 1 / HZ) + 0.002 * torch.rand(F, generator=g), 0).double()
    w = torch.cumsum(torch.randn(B, F, 3, generator=g, dtype=torch.float64) * 0.15, 1)  # rotation vectors
    hilt = torch.cumsum(torch.randn(B, F, 3, generator=g, dtype=torch.float64) * 0.01, 1)
    ang = torch.linalg.vector_norm(w, dim=-1, keepdim=True).clamp_min(1e-9)
    q = torch.cat([w / ang * torch.sin(ang / 2), torch.cos(ang / 2)], -1)
    from generator.torchsaber.saber import saber_segment

    h, tip = saber_segment(torch.cat([hilt, q], -1))
    K = 7
    k = torch.randint(2, F - 1, (B, K), generator=g)
    s = torch.rand(B, K, 1, generator=g, dtype=torch.float64)
    idx = k.unsqueeze(-1).expand(-1, -1, 3)
    h0, h1 = torch.gather(h, 1, idx - 1), torch.gather(h, 1, idx)
    p0, p1 = torch.gather(tip, 1, idx - 1), torch.gather(tip, 1, idx)
    c = (k - torch.randint(0, 2, (B, K), generator=g)).clamp_min(1)
    crossed = torch.rand(B, K, generator=g) > 0.2
    return h, tip, t, k, 0.5 * (h0 + h1), p0 + s * (p1 - p0), c, crossed


def test_batch_equals_single_runs_and_chunking(monkeypatch):
    h, tip, t, k, ch, ct, c, crossed = random_swings()
    pre, post = swing_ratings(h, tip, t, k, ch, ct, normal_frame=c, crossed=crossed)
    assert ((pre > 0) & (pre <= 1)).float().mean() > 0.5 and (post >= 0).all() and (post <= 1).all()
    for b in range(h.shape[0]):
        p1, q1 = swing_ratings(
            h[b : b + 1],
            tip[b : b + 1],
            t,
            k[b : b + 1],
            ch[b : b + 1],
            ct[b : b + 1],
            normal_frame=c[b : b + 1],
            crossed=crossed[b : b + 1],
        )
        torch.testing.assert_close(p1[0], pre[b], rtol=0, atol=1e-12)
        torch.testing.assert_close(q1[0], post[b], rtol=0, atol=1e-12)
    monkeypatch.setattr(R, "_MAX_CHUNK_ELEMS", 1)  # one cut per chunk
    p2, q2 = swing_ratings(h, tip, t, k, ch, ct, normal_frame=c, crossed=crossed)
    torch.testing.assert_close(p2, pre, rtol=0, atol=1e-12)
    torch.testing.assert_close(q2, post, rtol=0, atol=1e-12)
    # float32 agrees with float64 to well under a point
    p3, q3 = swing_ratings(h.float(), tip.float(), t, k, ch.float(), ct.float(), normal_frame=c, crossed=crossed)
    assert (p3.double() - pre).abs().max() < 1e-3 and (q3.double() - post).abs().max() < 1e-3


def test_crossing_batch_and_chunking(monkeypatch):
    h, tip, t, k, ch, ct, c, crossed = random_swings(B=4)
    center = ch + 0.7 * (ct - ch)  # a point swept by the blade near each k
    fwd = torch.zeros_like(center)
    fwd[..., 2] = 1.0
    out = note_plane_crossing(h, tip, t, c, center, fwd)
    assert out[3].any()  # some cuts do cross; shapes follow the inputs
    assert out[0].shape == c.shape and out[1].shape == center.shape
    assert ((out[0] >= c) | ~out[3]).all() and (out[0][~out[3]] == c[~out[3]]).all()
    for b in range(4):
        one = note_plane_crossing(h[b : b + 1], tip[b : b + 1], t, c[b : b + 1], center[b : b + 1], fwd[b : b + 1])
        for x, y in zip(one, out):
            torch.testing.assert_close(x[0], y[b], rtol=0, atol=1e-12)
    monkeypatch.setattr(R, "_MAX_CHUNK_ELEMS", 1)
    for x, y in zip(note_plane_crossing(h, tip, t, c, center, fwd), out):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-12)
    with pytest.raises(ValueError):
        note_plane_crossing(h, tip, t, c, center[:, :2], fwd)


def test_padding_and_bad_shapes():
    h, tip, t, k, ch, ct, c, crossed = random_swings(B=1)
    k2 = k.clone()
    k2[0, 0] = -1
    pre, post = swing_ratings(h, tip, t, k2, ch, ct)
    assert pre[0, 0] == 0 and post[0, 0] == 0
    with pytest.raises(ValueError):
        swing_ratings(h[0], tip[0], t, k, ch, ct)
    with pytest.raises(ValueError):
        swing_ratings(h, tip, t, k[:, :3], ch, ct)
    with pytest.raises(ValueError):
        swing_ratings(h, tip, t[:-1], k, ch, ct)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    h, tip, t, k, ch, ct, c, crossed = random_swings()
    pre, post = swing_ratings(h, tip, t, k, ch, ct, normal_frame=c, crossed=crossed)
    dev = [x.cuda() for x in (h, tip, t, k, ch, ct, c, crossed)]
    p, q = swing_ratings(*dev[:6], normal_frame=dev[6], crossed=dev[7])
    torch.testing.assert_close(p.cpu(), pre, rtol=0, atol=1e-9)
    torch.testing.assert_close(q.cpu(), post, rtol=0, atol=1e-9)


def test_note_plane_crossing_interpolates_on_the_plane():
    # a downward-forward swing about x (blade in the y-z plane, like a real down cut); the note plane
    # contains the note's forward (+z) and the cut normal (±x), so it is the horizontal plane y = note y
    t, ang = profile(120.0, 80.0)
    x = (1.0, 0.0, 0.0)
    hilt, tip = rotating_blade(ang, axis=x)
    h, tp = rotating_blade(np.array([30.0]), axis=x)
    center = (h + 0.8 * (tp - h))[:, :1]
    a_star = math.degrees(math.acos(0.8 * math.cos(math.radians(30.0))))  # tip reaches the note's height
    fwd = torch.tensor([[[0.0, 0.0, 1.0]]], dtype=torch.float64)
    c = torch.tensor([[int(np.searchsorted(ang, 10.0))]])
    k, ch, ct, crossed = note_plane_crossing(hilt, tip, torch.tensor(t), c, center, fwd)
    assert bool(crossed[0, 0])
    assert ang[int(k) - 1] <= a_star < ang[int(k)]
    assert ct[0, 0, 1].item() == pytest.approx(center[0, 0, 1].item(), abs=1e-9)  # tip on the plane
    torch.testing.assert_close(ch[0, 0], 0.5 * (hilt[0, int(k) - 1] + hilt[0, int(k)]))
    # collision after the tip already passed the note's height: no crossing, fallback inputs
    c_late = torch.tensor([[int(np.searchsorted(ang, a_star + 10.0))]])
    k2, ch2, ct2, crossed2 = note_plane_crossing(hilt, tip, torch.tensor(t), c_late, center, fwd)
    assert not bool(crossed2[0, 0]) and int(k2) == int(c_late)
    torch.testing.assert_close(ct2[0, 0], tip[0, int(c_late)])


def test_note_forward_rule():
    center = torch.tensor([[0.3, 1.0, 2.0]], dtype=torch.float64)
    head = torch.tensor([[0.0, 1.6, 0.0]], dtype=torch.float64)
    b = R.note_forward_towards_head(center, head)
    # the head's height is pulled 80 % toward the note's: direction (0.3, 0.6·... , 2.0)
    expect = torch.tensor([[0.3, -0.6 * 0.2, 2.0]], dtype=torch.float64)
    torch.testing.assert_close(b, expect / expect.norm())
    # long before the note's time the note still faces +z; at its time (and after) it faces the head
    far = R.note_forward_towards_head(center, head, lead_time=torch.tensor([1.0]), half_jump_duration=0.5)
    torch.testing.assert_close(far, torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64))
    at = R.note_forward_towards_head(center, head, lead_time=torch.tensor([-0.1]), half_jump_duration=0.5)
    torch.testing.assert_close(at, b)
    half = R.note_forward_towards_head(center, head, lead_time=torch.tensor([0.25]), half_jump_duration=0.5)
    assert 0.0 < R.angle_deg(half, far).item() < R.angle_deg(b, far).item()


# ------------------------------------------------------------------------------------- real replays

REPLAYS = [
    "as-it-was-normal",
    "bang-normal",
    "naughty-little-demon-easy",
    "king-for-a-day-expertplus",
    "jungle-fury-expertplus",
]


@pytest.fixture(scope="module")
def rated(real_data):
    from generator.replay import read_bsor

    out = {}
    for name in REPLAYS:
        path = real_data / "replays" / f"{name}.bsor"
        if path.exists():
            rec = read_bsor(path)
            out[name] = (rec, recorded_cut_ratings(rec))
    if not out:
        pytest.skip("no shared replays")
    return out


@pytest.mark.parametrize("name", REPLAYS)
def test_swing_score_agrees_with_the_game(rated, name):
    if name not in rated:
        pytest.skip(f"{name} absent")
    _, res = rated[name]
    a = swing_agreement(res)
    assert a["n"] == len(res["index"]) and a["n"] > 0
    # issue 2 target: MAE ≤ 1 point of 100. We measure 0.000–0.005; 0.05 guards against regressions
    assert a["mae"] <= 0.05, a
    assert a["max_abs"] <= 5.0, a
    assert (
        np.abs((70 * res["pre"] + 30 * res["post"]) - (70 * res["rec_pre"] + 30 * res["rec_post"])) < 1.0
    ).mean() >= 0.998, a


def test_king_for_a_day_correlation(rated):
    if "king-for-a-day-expertplus" not in rated:
        pytest.skip("king-for-a-day absent")
    a = swing_agreement(rated["king-for-a-day-expertplus"][1])
    assert a["r"] >= 0.99, a  # target 0.7; measured 0.9999
    assert a["rec_std"] > 2.0  # the recorded scores do vary (r is meaningful)


def test_note_speed_is_recovered(rated):
    from generator.torchsaber.rating import note_speed_from_cuts

    njs = {
        "king-for-a-day-expertplus": 23.0,
        "bang-normal": 12.0,
        "as-it-was-normal": 13.0,
        "naughty-little-demon-easy": 12.0,
    }  # the maps' _noteJumpMovementSpeed
    for name, v in njs.items():
        if name in rated:
            assert note_speed_from_cuts(rated[name][0].events)[1] == pytest.approx(v, rel=0.05)


def test_unclamped_before_cut_matches_beatleader_record(rated):
    # BeatLeader stores the unclamped before-cut sum: it tests the whole walk, not just the clamp at 1
    rec, _ = rated[next(iter(rated))]
    raw = recorded_cut_ratings(rec, clamp=False)
    assert np.median(np.abs(raw["pre"] - raw["rec_pre"])) < 0.002  # measured 0.00005–0.0003


def test_cut_short_swing_rates_lower(rated):
    """Freezing the saber right after the cut frame removes the follow-through (post drops); starting the
    swing 3 frames before it removes the back-swing (pre drops). Rated through the full crossing path."""
    import dataclasses

    name = "king-for-a-day-expertplus" if "king-for-a-day-expertplus" in rated else next(iter(rated))
    rec, res = rated[name]
    ev = rec.events
    d_post, d_pre = [], []
    for j in range(0, min(len(res["index"]), 400), 40):
        i = res["index"][j]
        s = int(ev.extra["saber_type"][i])
        k = int(np.searchsorted(rec.times, ev.event_time[i] - 1e-7)) + int(res["lag"][j])
        for mode in ("post", "pre"):
            poses = rec.poses.copy()
            if mode == "post":
                poses[k + 1 :, 1 + s] = poses[k, 1 + s]
            else:
                poses[: k - 3, 1 + s] = poses[k - 3, 1 + s]
            mod = recorded_cut_ratings(dataclasses.replace(rec, poses=poses))
            jj = int(np.flatnonzero(mod["index"] == i)[0])
            if mode == "post":
                d_post.append(res["post"][j] - mod["post"][jj])
            else:
                d_pre.append(res["pre"][j] - mod["pre"][jj])
    assert np.mean(d_post) > 0.3 and min(d_post) >= -1e-9, d_post
    assert np.mean(d_pre) > 0.2 and min(d_pre) >= -1e-9, d_pre


def test_frame_table_limits_follow_the_game_time_rule():
    """The walks' 0.4 s limits as frame counts (nb: frames back < 0.4 s older, na: frames ahead ≤ 0.4 s
    later) equal the direct time comparisons, on uneven frame times with repeats and a 60 Hz grid (where
    24 frames are 0.4 s: the game's float32 0.4f = 0.40000000596 keeps that frame both ways)."""
    g = np.random.default_rng(3)
    uneven = np.cumsum(g.choice([0.0, 1 / 90, 1 / 72, 0.02, 0.05], size=300))
    for t in (uneven, np.arange(200) / 60.0):
        F = t.shape[0]
        h = torch.zeros(1, F, 3)
        tab = R.frame_table(h, h + torch.tensor([0.0, 1.0, 0.0]), torch.tensor(t))
        nb, na = tab.x[R._NB].long().numpy(), tab.x[R._NA].long().numpy()
        lim = R.MAX_SWING_DURATION + R._TIME_EPS
        for k in range(F):
            assert nb[k] == sum(1 for f in range(k) if t[k] - t[f] < lim), k
            assert na[k] == sum(1 for f in range(k + 1, F) if t[f] - t[k] <= lim), k
        if F == 200:
            assert na[50] == 24 and nb[50] == 24  # 24 frames = 0.4 s < 0.4f: inside both walks
        assert tab.window() >= max(nb.max(), na.max()) + 1


def test_components_first_vector_helpers_match_the_plain_formulas():
    from generator.torchsaber import vec

    g = torch.Generator().manual_seed(0)
    for n in (5, 5000):  # both cross products: the kernel and per component
        a, b = torch.randn(3, n, generator=g), torch.randn(3, n, generator=g)
        torch.testing.assert_close(vec.cross(a, b), torch.linalg.cross(a.T, b.T).T)
        torch.testing.assert_close(vec.dot(a, b), (a * b).sum(0))
        torch.testing.assert_close(vec.norm(a), torch.linalg.vector_norm(a, dim=0))
        ang = torch.rad2deg(torch.acos(((a * b).sum(0) / (a.norm(dim=0) * b.norm(dim=0))).clamp(-1, 1)))
        torch.testing.assert_close(vec.angle(a, b), ang, atol=1e-3, rtol=0)
    assert float(vec.angle(torch.zeros(3, 1), torch.ones(3, 1))) == 0.0  # zero vectors: 0°, like Unity
    m = torch.randn(3, 3, 7, generator=g)
    v = torch.randn(3, 7, generator=g)
    torch.testing.assert_close(vec.to_local(v, m), torch.einsum("ip,ijp->jp", v, m))
    # the normal angle by Lagrange's identity: exact where it matters (75°–90°), 0° for zero normals
    for deg in (10.0, 75.0, 80.0, 89.5, 95.0):
        r = math.radians(deg)
        x, y = torch.tensor([[1.0], [0.0], [0.0]]), torch.tensor([[math.cos(r)], [math.sin(r)], [0.0]]) * 2.0
        assert float(R._normal_angle(x, (x * x).sum(0), y)) == pytest.approx(deg, abs=1e-3 if deg >= 75 else 0.05)
    assert float(R._normal_angle(torch.zeros(3, 1), torch.zeros(1), torch.ones(3, 1))) == 0.0
