"""Batching that must not change bits: a world chunk's maps planned together (the arm's solves batched across them),
TorchSaber's game scores of many plays at once, and the grid offset of many heights at once."""

from __future__ import annotations

import numpy as np

from generator.beatmap import load_beatmap
from generator.torchsaber.placement import height_offset
from generator.torchsaber.scoring import game_score, game_scores
from generator.torchsaber.types import OUTCOME_BAD, OUTCOME_GOOD, OUTCOME_MISS
from generator.world import motion
from generator.world.config import preset
from generator.world.mapfiles import write_song
from generator.world.mapgen import generate_song
from generator.world.players import player_arrays, sample_players


def _maps(tmp_path, n_songs=2):
    cfg = preset("micro")
    out = []
    for i in range(n_songs):
        specs = generate_song(i, cfg, np.random.default_rng([11, i]))
        write_song(tmp_path / specs[0].song, specs)
        out += [load_beatmap(tmp_path / s.song, s.difficulty) for s in specs[:2]]
    return out


def _items(beatmaps, rng):
    items = []
    for j, bm in enumerate(beatmaps):
        C = 2 + j  # batches of different sizes
        P = player_arrays(sample_players(C, rng))
        nd = rng.standard_normal((C, len(bm.notes), motion.N_NOTE_DRAWS))
        nd[..., 4] = rng.random((C, len(bm.notes)))
        items.append(
            (motion.map_geometry(bm), P, nd, rng.random((C, motion.N_PLAY_DRAWS)), rng.random((C, len(bm.walls))))
        )
    return items


def test_maps_planned_together_get_the_bits_they_get_alone(tmp_path):
    items = _items(_maps(tmp_path), np.random.default_rng(3))
    assert len(items) >= 3
    together = list(motion.generate_many(items))
    for item, (poses, times, info) in zip(items, together):
        alone, t_alone, info_alone = motion.generate(*item)
        assert np.array_equal(poses, alone, equal_nan=True) and np.array_equal(times, t_alone)
        for hand in (0, 1):
            assert np.array_equal(info[hand]["seg"], info_alone[hand]["seg"])
            assert np.array_equal(info[hand]["T"], info_alone[hand]["T"])
    # and every=k leaves the positions it computes as they are with every frame (the quaternions' sign chain runs
    # over the kept frames only, so a rotation may come out as −q)
    poses4 = next(motion.generate_many(items[:1], every=4))[0]
    assert np.array_equal(poses4[:, ::4, :, :3], together[0][0][:, ::4, :, :3])
    assert np.isnan(poses4[:, 1::4, 1:]).all() and not np.isnan(poses4[:, :, 0]).any()


def test_game_scores_are_game_score_play_by_play():
    rng = np.random.default_rng(0)
    C, N = 6, 40
    outcome = rng.choice([OUTCOME_GOOD, OUTCOME_GOOD, OUTCOME_BAD, OUTCOME_MISS], (C, N))
    pre, post, dist = rng.random((C, N)), rng.random((C, N)), rng.uniform(0, 0.3, (C, N))
    kind = rng.choice([0, 0, 0, 1, 2, 3], N)
    times = np.sort(rng.uniform(0, 30, (C, N)), axis=1)
    bombs = [np.sort(rng.uniform(0, 30, rng.integers(0, 4))) for _ in range(C)]
    walls = [np.sort(rng.uniform(0, 30, rng.integers(0, 3))) for _ in range(C)]
    got = game_scores(outcome, pre, post, dist, kind, times, bombs, walls)
    want = [game_score(outcome[c], pre[c], post[c], dist[c], kind, times[c], bombs[c], walls[c]) for c in range(C)]
    assert got.tolist() == want and len(set(want)) > 1


def test_height_offset_of_many_heights_is_each_ones():
    h = np.array([1.2, 1.5044, 1.8, 1.95, 2.4, np.nan])
    assert np.array_equal(height_offset(h), [height_offset(float(v)) for v in h])
    assert height_offset(h)[-1] == 0.0 and height_offset(None) == 0.0 and isinstance(height_offset(1.7), float)


def test_hand_poses_once_per_run_of_equal_angles_are_every_frames(tmp_path):
    """The hands' forward kinematics, done once per run of frames holding the same joint angles (a resting hand),
    are bit for bit the arm's forward kinematics and quaternion at every frame."""
    from generator.physics import arm
    from generator.replay.features import matrix_to_quat

    items = _items(_maps(tmp_path, n_songs=1), np.random.default_rng(5))
    geom, P = items[0][0], items[0][1]
    _, times, info = motion.generate(*items[0])
    h = P["height"][:, None]
    for hand, side in enumerate((-1.0, 1.0)):
        q = motion.eval_hand(info[hand], times)
        assert (q[:, 1:] == q[:, :-1]).all(-1).mean() > 0.05  # resting runs exist: the shortcut is exercised
        pos, quat = motion._hand_poses(q, side, h)
        want_pos, mat = arm.forward(q, side, h, np.zeros(3))
        assert pos.tobytes() == want_pos.tobytes() and quat.tobytes() == matrix_to_quat(mat).tobytes()
    assert geom.n_notes > 0


def test_arm_jacobian_and_stacking_in_place_are_np_stack():
    """arm's Jacobian and forward kinematics write their components into one array: the numbers np.stack of the
    components gives, bit for bit."""
    from generator.physics import arm

    rng = np.random.default_rng(2)
    q = rng.uniform(arm.LOWER, arm.UPPER, (5, 9, 7))
    h = rng.uniform(1.4, 2.0, (5, 9))
    for sigma in (-1.0, 1.0):
        c = arm._chain(q, sigma, h)
        shape = q.shape[:-1]
        rows = []
        for ax, org in zip(c["axes"], c["origins"]):
            jp = arm._cross(ax, [c["pos"][k] - org[k] for k in range(3)])
            jb = [v * arm.BLADE_WEIGHT for v in arm._cross(ax, c["blade"])]
            rows.append(np.stack([np.broadcast_to(v, shape) for v in jp + jb], -1))
        assert arm._jacobian_t(c, shape).tobytes() == np.stack(rows, -2).tobytes()
        pos, mat = arm.forward(q, sigma, h, np.zeros(3))
        want_mat = np.stack([np.stack([np.broadcast_to(v, shape) for v in row], -1) for row in c["mat"]], -2)
        assert mat.tobytes() == want_mat.tobytes()
        assert pos.tobytes() == (np.zeros(3) + np.stack([np.broadcast_to(v, shape) for v in c["pos"]], -1)).tobytes()


def test_distinct_targets_solved_once_are_each_ones_solve():
    """The arm's targets, each distinct one solved once (repeats, as a play's rest keyframes are, take its angles),
    are bit for bit arm.solve of all of them, with and without starting postures."""
    from generator.physics import arm

    rng = np.random.default_rng(4)
    q = np.clip(np.radians([30, 10, 0, 80, 0, 0, -5]) + np.radians(rng.uniform(-25, 25, (12, 7))), arm.LOWER, arm.UPPER)
    h = rng.uniform(1.5, 1.9, 12)
    pos, mat = arm.forward(q, 1.0, h, np.zeros(3))
    pick = np.array([0, 1, 1, 2, 3, 3, 3, 4, 5, 6, 6, 7, 8, 9, 10, 11, 0])  # repeats, in any order
    pos, blade, h = pos[pick] + 0.01, mat[pick, :, 2], h[pick]
    for start, pull in ((None, 0.0), (q[pick] + 0.05, 0.3)):
        got = motion._solve_distinct(pos, blade, 1.0, h, start, pull)
        assert got.tobytes() == arm.solve(pos, blade, 1.0, h, start=start, pull=pull).tobytes()
