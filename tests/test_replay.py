"""Replay reading (BSOR, XROR), resampling, normalisation and pose features."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest

from generator.errors import ReplayError
from generator.replay import (
    EVENT_BAD,
    EVENT_BOMB,
    EVENT_GOOD,
    FEATURE_DIM,
    NoteEvents,
    Recording,
    denormalise,
    load_recording,
    matrix_from_6d,
    normalise,
    pose_features,
    quat_to_matrix,
    read_bsor,
    read_xror,
    resample,
)
from generator.replay.resample import monotonic_frames

# From /work/shared/data/README.md: file → (score, n events, good, bad, miss, bomb).
# king-for-a-day: 1 330 notes (9 misses, 4 bad cuts) + 2 bomb hits = 1 332 events.
EXPECTED = {
    "as-it-was-normal.bsor": (209_992, 241, 241, 0, 0, 0),
    "bang-normal.bsor": (352_363, 406, 406, 0, 0, 0),
    "naughty-little-demon-easy.bsor": (11_766, 21, 21, 0, 0, 0),
    "king-for-a-day-expertplus.bsor": (1_107_043, 1332, 1317, 4, 9, 2),
    "jungle-fury-expertplus.bsor": (1_406_415, 1645, None, None, None, None),
    "jungle-fury-expertplus.xror": (1_406_415, 1645, None, None, None, None),
}


@pytest.fixture(scope="module")
def replays(real_data):
    return real_data / "replays"


@pytest.fixture(scope="module")
def jungle(replays):
    return read_bsor(replays / "jungle-fury-expertplus.bsor"), read_xror(replays / "jungle-fury-expertplus.xror")


# ---------------------------------------------------------------- reading real files


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_shared_replay_reads_with_readme_counts(replays, name):
    rec = load_recording(replays / name)
    score, n, good, bad, miss, bomb = EXPECTED[name]
    assert rec.recorded_score == score
    assert len(rec.events) == n
    counts = np.bincount(rec.events.event_type, minlength=4)
    if good is not None:
        assert tuple(counts) == (good, bad, miss, bomb)
    assert rec.poses.shape == (rec.n_frames, 3, 7) and np.isfinite(rec.poses).all()
    np.testing.assert_allclose(np.linalg.norm(rec.poses[:, :, 3:], axis=2), 1.0, atol=1e-9)
    # 72-91 Hz recordings: frames ≈ rate × duration (within 3 %), so nothing was lost or invented.
    duration = rec.times[-1] - rec.times[0]
    assert 70 <= rec.rate <= 95
    assert abs(rec.n_frames - rec.rate * duration) < 0.03 * rec.n_frames
    assert 1.0 < rec.height < 2.5 and not rec.left_handed
    assert rec.metadata["mode"] == "Standard" and len(rec.metadata["song_hash"]) == 40
    assert rec.metadata["player_id"] in ("player-a", "player-c")
    # README: every good cut's before/after ratings are present; pre/post are clipped copies.
    cut = (rec.events.event_type <= EVENT_BAD) & rec.events.extra["cut_valid"]
    assert rec.events.extra["cut_valid"][rec.events.event_type == EVENT_GOOD].all()
    assert np.isfinite(rec.events.pre[cut]).all() and np.isnan(rec.events.pre[~cut]).all()
    assert (rec.events.pre[cut] >= 0).all() and (rec.events.pre[cut] <= 1).all()
    raw = rec.events.extra["before_raw"][cut]
    np.testing.assert_array_equal(np.clip(raw, 0, 1), rec.events.pre[cut])
    assert (np.diff(rec.events.event_time) >= 0).all()


def test_king_for_a_day_metadata_and_failures(replays):
    rec = read_bsor(replays / "king-for-a-day-expertplus.bsor")
    m = rec.metadata
    assert (m["difficulty"], m["song_name"], m["song_hash"]) == (
        "ExpertPlus",
        "King For A Day",
        "67B7AE187626B78F5C6EEAAE0C78FA5B2C61D2CA",
    )
    assert m["jump_distance"] == pytest.approx(21.3717, abs=1e-3)
    assert rec.height == pytest.approx(1.84168, abs=1e-4) and m["height_source"] == "info.height"
    ev = rec.events
    bombs = ev.event_type == EVENT_BOMB
    assert set(ev.note_id[bombs]) == {20039, 21039}
    # the game's raw before-cut rating exceeds 1 on strong swings: kept raw, clipped in `pre`
    assert np.nanmax(ev.extra["before_raw"]) > 1.0 and np.nanmax(ev.pre) == 1.0
    # this Quest replay's bad-cut records are BeatLeader garbage (saberType 31332, flag bytes ≠ 0/1):
    # marked invalid, ratings NaN, never mistaken for real cut data
    bad = ev.event_type == EVENT_BAD
    assert not ev.extra["cut_valid"][bad].any() and np.isnan(ev.pre[bad]).all()
    assert (ev.extra["saber_type"][bad] == 31332).all()
    # good cuts: the saber that cut is the note's colour (saberType 0 left = colour 0)
    good = ev.event_type == EVENT_GOOD
    assert (ev.extra["saber_type"][good] == ev.extra["color_type"][good]).all()
    # note times agree with spawn times to within the game's timing window
    assert np.abs(ev.event_time[good] - ev.spawn_time[good]).max() < 0.2


def test_bsor_reader_is_fast(replays):
    path = replays / "king-for-a-day-expertplus.bsor"
    best = min(_timed(read_bsor, path) for _ in range(3))
    print(f"read_bsor(king-for-a-day) best of 3: {best * 1000:.1f} ms (2-core machine under load)")
    assert best < 0.5


def _timed(f, *a):
    t = time.perf_counter()
    f(*a)
    return time.perf_counter() - t


def test_bsor_matches_py_bsor(replays):
    bsor = pytest.importorskip("bsor.Bsor")
    path = replays / "naughty-little-demon-easy.bsor"
    with open(path, "rb") as f:
        ref = bsor.make_bsor(f)
    rec = read_bsor(path)
    ref_poses = np.array(
        [[o.position + o.rotation for o in (fr.head, fr.left_hand, fr.right_hand)] for fr in ref.frames]
    )[rec.metadata["n_frames_raw"] - rec.n_frames :]
    # the dropped frame is frame 0 (untracked: quaternion (-1,-1,-1,-1)); quaternions are renormalised
    assert list(rec.metadata["dropped_frames"]) == [0]
    np.testing.assert_allclose(rec.poses, ref_poses, atol=1e-6)
    assert [n.note_id for n in ref.notes] == rec.events.note_id.tolist()
    np.testing.assert_allclose([n.cut.cutDistanceToCenter for n in ref.notes], rec.events.cut_distance)
    np.testing.assert_allclose([n.cut.beforeCutRating for n in ref.notes], rec.events.extra["before_raw"])


# ---------------------------------------------------------------- BSOR vs XROR


def test_bsor_and_xror_give_same_60hz_trajectory(jungle):
    b, x = jungle
    rb, rx = resample(b, 60.0), resample(x, 60.0)
    assert rb.n_frames == rx.n_frames > 18_000
    np.testing.assert_array_equal(rb.times, rx.times)
    diff = np.abs(rb.poses[:, :, :3] - rx.poses[:, :, :3]).max()
    print(f"BSOR vs XROR 60 Hz max |Δposition| = {diff:.3g} m")
    assert diff < 1e-4
    assert np.abs(rb.poses[:, :, 3:] - rx.poses[:, :, 3:]).max() < 1e-6
    assert (b.height, b.recorded_score, b.metadata["song_hash"], b.metadata["difficulty"]) == (
        x.height,
        x.recorded_score,
        x.metadata["song_hash"],
        x.metadata["difficulty"],
    )


def test_xror_note_events_match_bsor(jungle):
    b, x = jungle
    eb, ex = b.events, x.events
    assert len(ex) == len(eb) == 1645
    np.testing.assert_array_equal(ex.note_id, eb.note_id)
    np.testing.assert_array_equal(ex.event_type, eb.event_type)
    np.testing.assert_allclose(ex.event_time, eb.event_time, atol=1e-6)
    np.testing.assert_allclose(ex.spawn_time, eb.spawn_time, atol=1e-6)
    for k in ("pre", "post", "cut_distance", "saber_speed"):
        np.testing.assert_allclose(getattr(ex, k), getattr(eb, k), atol=1e-6, equal_nan=True)
    for k in ("saber_type", "direction_ok", "speed_ok", "saber_type_ok", "cut_point"):
        np.testing.assert_allclose(
            np.asarray(ex.extra[k], float), np.asarray(eb.extra[k], float), atol=1e-6, equal_nan=True
        )


# ---------------------------------------------------------------- validation


def _bsor_bytes(replays):
    return (replays / "naughty-little-demon-easy.bsor").read_bytes()


def _write(tmp_path, data, name="x.bsor"):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_wrong_magic_and_unknown_file(tmp_path, replays):
    data = bytearray(_bsor_bytes(replays))
    data[0] ^= 0xFF
    with pytest.raises(ReplayError, match="magic") as e:
        read_bsor(_write(tmp_path, bytes(data)))
    assert e.value.field == "magic" and e.value.file.endswith("x.bsor")
    with pytest.raises(ReplayError, match="not a BSOR"):
        load_recording(_write(tmp_path, b"hello world, not a replay", "x.bin"))
    with pytest.raises(ReplayError, match="cannot read"):
        read_bsor(tmp_path / "missing.bsor")


@pytest.mark.parametrize("cut", [3, 40, 2000, 100_000, -2000, -5])
def test_truncated_bsor(tmp_path, replays, cut):
    data = _bsor_bytes(replays)
    with pytest.raises(ReplayError, match="truncated|count|marker"):
        read_bsor(_write(tmp_path, data[:cut]))


def test_impossible_frame_count_does_not_allocate(tmp_path, replays):
    data = bytearray(_bsor_bytes(replays))
    off = read_bsor(replays / "naughty-little-demon-easy.bsor").metadata["section_offsets"]["frames"]
    data[off + 1 : off + 5] = struct.pack("<i", 2**31 - 1)
    with pytest.raises(ReplayError, match="count") as e:
        read_bsor(_write(tmp_path, bytes(data)))
    assert e.value.field == "frames.count"
    data[off + 1 : off + 5] = struct.pack("<i", -7)
    with pytest.raises(ReplayError, match="negative"):
        read_bsor(_write(tmp_path, bytes(data)))


def test_nan_pose_names_the_frame(tmp_path, replays):
    data = bytearray(_bsor_bytes(replays))
    off = read_bsor(replays / "naughty-little-demon-easy.bsor").metadata["section_offsets"]["frames"]
    frame = 1203
    pos = off + 5 + frame * 92 + 8  # marker, count, then time + fps before the head pose
    data[pos : pos + 4] = struct.pack("<f", float("nan"))
    with pytest.raises(ReplayError) as e:
        read_bsor(_write(tmp_path, bytes(data)))
    assert e.value.field == "frames[1203].head.position"
    assert "x.bsor" in str(e.value)


def test_load_recording_dispatches_by_magic_not_extension(tmp_path, replays):
    rec = load_recording(_write(tmp_path, _bsor_bytes(replays), "misnamed.xror"))
    assert rec.metadata["format"] == "bsor" and len(rec.events) == 21
    xr = (replays / "jungle-fury-expertplus.xror").read_bytes()
    assert load_recording(_write(tmp_path, xr, "misnamed.bsor")).metadata["format"] == "xror"


@pytest.mark.parametrize("cut", [2, 100, 1200, 1_000_000])
def test_truncated_xror(tmp_path, replays, cut):
    data = (replays / "jungle-fury-expertplus.xror").read_bytes()
    with pytest.raises(ReplayError):
        load_recording(_write(tmp_path, data[:cut], "t.xror"))


def test_corrupted_fpzip_stream_is_a_replay_error(tmp_path, replays):
    data = bytearray((replays / "jungle-fury-expertplus.xror").read_bytes())
    start = data.find(b"frames\x00") + 7 + 5  # binData: int32 length + subtype, then fpzip bytes
    for i in range(8, 40):
        data[start + i] ^= 0x5A
    with pytest.raises(ReplayError) as e:
        read_xror(_write(tmp_path, bytes(data), "c.xror"))
    assert e.value.field == "frames"


# ---------------------------------------------------------------- resample


def _quat_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([np.sin(angle / 2)[..., None] * axis, np.cos(angle / 2)[..., None]], -1)


def _analytic(t):
    """Linear motion + constant angular velocity per device (different axes/speeds)."""
    poses = np.empty((t.size, 3, 7))
    for d, (v, axis, w) in enumerate(
        [((0.1, 0.0, 0.3), (0, 1, 0), 1.3), ((-0.5, 0.2, 0.1), (1, 1, 0), 4.0), ((0.7, -0.3, 0.0), (0.2, -1, 0.5), 9.0)]
    ):
        poses[:, d, :3] = np.array([0.2 * d, 1.0, 0.0]) + np.outer(t, v)
        poses[:, d, 3:] = _quat_axis_angle(axis, w * t)
    return poses


def _rec(t, poses, source="synthetic"):
    return Recording(
        times=t, poses=poses, rate=90.0, height=1.8, left_handed=False, events=NoteEvents.empty(), source=source
    )


def _rot_err(qa, qb):
    """Angle (rad) between rotations, sign-insensitive."""
    d = np.abs(np.sum(qa * qb, axis=-1)).clip(0, 1)
    return 2 * np.arccos(d)


def test_resample_reproduces_linear_motion_and_constant_angular_velocity():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.008, 0.014, 900))  # jittery ~90 Hz, ~10 s
    poses = _analytic(t)
    flips = rng.random((t.size, 3)) < 0.3  # q and −q: same rotation, random signs
    poses[:, :, 3:][flips] *= -1
    out = resample(_rec(t, poses), 60.0)
    assert out.rate == 60.0 and out.times[0] == t[0] and out.times[-1] <= t[-1]
    np.testing.assert_allclose(np.diff(out.times), 1 / 60, atol=1e-12)
    assert out.n_frames == int(np.floor((t[-1] - t[0]) * 60 + 1e-9)) + 1
    ref = _analytic(out.times)
    # Linear interpolation of linear motion and slerp of a constant-rate rotation about a fixed
    # axis are both exact: only float64 rounding remains (1e-9 leaves 1e6× margin over eps·|x|).
    np.testing.assert_allclose(out.poses[:, :, :3], ref[:, :, :3], atol=1e-9)
    assert _rot_err(out.poses[:, :, 3:], ref[:, :, 3:]).max() < 1e-7
    np.testing.assert_allclose(np.linalg.norm(out.poses[:, :, 3:], axis=2), 1.0, atol=1e-12)
    # sign continuity of the output: consecutive quaternions on the same hemisphere
    assert (np.sum(out.poses[1:, :, 3:] * out.poses[:-1, :, 3:], axis=-1) > 0).all()


def test_resample_error_on_curved_motion_within_interpolation_bound():
    t = np.arange(0, 5, 1 / 90)
    w = 2 * np.pi * 1.5  # hand on a 0.4 m circle at 1.5 rev/s
    poses = _analytic(t)
    poses[:, 1, 0], poses[:, 1, 2] = 0.4 * np.cos(w * t), 0.4 * np.sin(w * t)
    out = resample(_rec(t, poses), 60.0)
    ref = np.stack([0.4 * np.cos(w * out.times), 0.4 * np.sin(w * out.times)], -1)
    err = np.abs(out.poses[:, 1, [0, 2]] - ref).max()
    bound = (1 / 90) ** 2 / 8 * 0.4 * w**2  # linear interpolation: h²/8 · max|p''|
    assert 0 < err <= bound * 1.0001


def test_resample_duplicate_and_backward_timestamps():
    t = np.arange(0, 2, 1 / 90)
    clean = _analytic(t)
    # repeated time 0 with a garbage first pose (as the real replays do), a duplicate mid-way whose
    # *later* copy is the true one, and a backwards glitch frame that must be dropped.
    garbage = np.zeros((1, 3, 7))
    garbage[..., 6] = 1.0
    tt = np.concatenate([[0.0], t[:50], [t[49]], t[50:60], [t[20]], t[60:]])
    pp = np.concatenate([garbage, clean[:49], garbage, clean[49:50], clean[50:60], garbage, clean[60:]])
    order_check = monotonic_frames(tt)
    assert np.all(np.diff(tt[order_check]) > 0)
    out = resample(_rec(tt, pp), 60.0)
    ref = resample(_rec(t, clean), 60.0)
    np.testing.assert_array_equal(out.times, ref.times)
    np.testing.assert_allclose(out.poses, ref.poses, atol=1e-12)
    assert out.metadata["resample"]["n_frames_dropped"] == 3


def test_resample_rejects_nan_and_too_few_frames():
    t = np.arange(0, 1, 1 / 90)
    poses = _analytic(t)
    poses[17, 2, 4] = np.nan
    with pytest.raises(ReplayError) as e:
        resample(_rec(t, poses, "synthetic.bsor"))
    assert e.value.field == "frames[17].right.rotation" and e.value.file == "synthetic.bsor"
    with pytest.raises(ReplayError, match="at least 2"):
        resample(_rec(np.zeros(5), _analytic(np.zeros(5))))
    with pytest.raises(ReplayError, match="rate"):
        resample(_rec(t, _analytic(t)), rate=0)
    far = t.copy()
    far[-1] = 1e7  # one corrupted time must not allocate a 1e9-frame grid
    with pytest.raises(ReplayError, match="too long"):
        resample(_rec(far, _analytic(t)))


# ---------------------------------------------------------------- normalise


def test_normalise_height_and_centre(jungle):
    rec = resample(jungle[0])
    n = normalise(rec)
    h = rec.height
    # head_y' / 1.5044 == head_y / recorded height, for every frame and device
    np.testing.assert_allclose(n.poses[:, :, 1], rec.poses[:, :, 1] * 1.5044 / h, rtol=1e-12)
    assert n.height == 1.5044
    np.testing.assert_allclose(np.median(n.poses[:, 0, [0, 2]], axis=0), 0.0, atol=1e-12)
    np.testing.assert_array_equal(n.poses[:, :, 3:], rec.poses[:, :, 3:])
    # relative positions (hand − head) keep their horizontal size: only y is scaled
    rel = lambda r: r.poses[:, 1, [0, 2]] - r.poses[:, 0, [0, 2]]  # noqa: E731
    np.testing.assert_allclose(rel(n), rel(rec), atol=1e-12)
    back = denormalise(n)
    np.testing.assert_allclose(back.poses, rec.poses, atol=1e-12)
    assert back.height == h and "normalisation" not in back.metadata
    with pytest.raises(ReplayError, match="already"):
        normalise(n)


def test_normalise_needs_a_height():
    t = np.arange(0, 1, 1 / 60)
    rec = Recording(
        times=t, poses=_analytic(t), rate=60, height=float("nan"), left_handed=False, events=NoteEvents.empty()
    )
    with pytest.raises(ReplayError, match="height"):
        normalise(rec)


# ---------------------------------------------------------------- pose features


def test_pose_features_shape_and_6d_round_trip(jungle):
    rec = resample(jungle[1])
    X = pose_features(rec)
    assert X.shape == (rec.n_frames, FEATURE_DIM) == (rec.n_frames, 27)
    X3 = X.reshape(-1, 3, 9)
    np.testing.assert_array_equal(X3[:, :, :3], rec.poses[:, :, :3])
    R = quat_to_matrix(rec.poses[:, :, 3:])
    np.testing.assert_allclose(matrix_from_6d(X3[:, :, 3:]), R, atol=1e-6)
    # Gram-Schmidt also repairs a perturbed 6-D vector to a proper rotation
    noisy = matrix_from_6d(X3[:100, :, 3:] + 1e-3 * np.random.default_rng(1).normal(size=(100, 3, 6)))
    np.testing.assert_allclose(noisy @ np.swapaxes(noisy, -1, -2), np.broadcast_to(np.eye(3), noisy.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(noisy), 1.0, atol=1e-12)


def test_quat_to_matrix_known_rotation():
    q = _quat_axis_angle((0, 1, 0), np.array(np.pi / 2))  # +90° about y: x → −z
    np.testing.assert_allclose(quat_to_matrix(q) @ [1, 0, 0], [0, 0, -1], atol=1e-12)


def test_optional_controller_offsets_and_user_data(tmp_path, replays):
    data = _bsor_bytes(replays)
    offs = struct.pack("<14f", 0.01, 0.02, 0.03, 0, 0, 0, 1, -0.01, 0.02, 0.03, 0, 0, 0, 1)
    key = b"reesabers:tricks-replay"
    user = b"\x07" + struct.pack("<i", 1) + struct.pack("<i", len(key)) + key + struct.pack("<i", 3) + b"abc"
    rec = read_bsor(_write(tmp_path, data + b"\x06" + offs + user))
    np.testing.assert_allclose(rec.metadata["controller_offsets"][0, :3], [0.01, 0.02, 0.03], rtol=1e-6)
    assert rec.metadata["user_data"] == {key.decode(): b"abc"}
    with pytest.raises(ReplayError, match="unexpected bytes"):
        read_bsor(_write(tmp_path, data + b"\x06" + offs + user + b"\x00"))
    with pytest.raises(ReplayError, match="marker"):
        read_bsor(_write(tmp_path, data + b"\x09"))
