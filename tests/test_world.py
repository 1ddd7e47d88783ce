"""The synthetic world: maps round-trip through the parser, plays regenerate exactly from disk,
builds are deterministic and resumable, bad parameters fail clearly, and the world has structure."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from generator.beatmap import load_beatmap
from generator.errors import WorldError
from generator.world import WorldPaths, WorldReader, build_world, motion, preset
from generator.world.mapfiles import write_song
from generator.world.mapgen import DIFFICULTIES, generate_song
from generator.world.players import player_arrays, sample_players


def paths_in(root: Path) -> WorldPaths:
    return WorldPaths(
        root / "world" / "maps",
        root / "world" / "plays",
        root / "world" / "players.csv",
        root / "world" / "maps.csv",
        root / "scores" / "human.csv",
        root / "manifest.json",
    )


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def micro(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("micro")
    man = build_world(preset("micro"), 0, paths_in(root), progress=False)
    assert man["complete"]
    return root


# ---------------------------------------------------------------- maps


def test_maps_round_trip_through_the_parser(tmp_path):
    specs = generate_song(7, preset("tiny"), np.random.default_rng(3))
    folder = write_song(tmp_path / specs[0].song, specs)
    for spec in specs:
        bm = load_beatmap(folder, spec.difficulty)
        beat = 60.0 / spec.bpm
        assert bm.difficulty == spec.difficulty and bm.bpm == spec.bpm
        assert bm.njs == pytest.approx(spec.njs) and bm.jump_offset == pytest.approx(spec.offset)
        n = spec.notes
        order = np.lexsort((n["x"], n["b"]))  # the parser sorts by time; ties may come in any order
        got = np.lexsort((bm.notes.x, bm.notes.time))
        np.testing.assert_allclose(bm.notes.time[got], n["b"][order] * beat, rtol=0, atol=1e-9)
        for ours, theirs in (("x", "x"), ("y", "y"), ("c", "color"), ("d", "direction"), ("a", "angle")):
            np.testing.assert_array_equal(np.asarray(getattr(bm.notes, theirs))[got], n[ours][order])
        assert len(bm.bombs) == len(spec.bombs["b"]) and len(bm.walls) == len(spec.walls["b"])
        np.testing.assert_allclose(np.sort(bm.walls.duration), np.sort(spec.walls["d"]) * beat, atol=1e-9)


def test_difficulty_drives_density_speed_and_patterns():
    cfg = preset("tiny")
    by = {d: [] for d in DIFFICULTIES}
    for i in range(60):
        for s in generate_song(i, cfg, np.random.default_rng([9, i])):
            by[s.difficulty].append((len(s.notes["b"]) / s.duration, s.njs))
    nps = [np.mean([x[0] for x in by[d]]) for d in DIFFICULTIES]
    njs = [np.mean([x[1] for x in by[d]]) for d in DIFFICULTIES]
    assert all(a < b for a, b in zip(nps, nps[1:])), nps
    assert all(a < b for a, b in zip(njs, njs[1:])), njs
    assert 0.8 <= nps[0] <= 2.5 and 4.4 <= nps[-1] <= 8.7  # the shared real maps' ranges
    assert 10 <= njs[0] <= 12.5 and 17.5 <= njs[-1] <= 23


# ---------------------------------------------------------------- motion


def _one_map(tmp_path, level=3, seed=5, njs=None):
    """A 14 s procedural map of ``level`` (optionally with its NJS replaced), read back from disk."""
    from generator.world.mapgen import generate_difficulty

    spec = generate_difficulty(f"t{seed:05d}", level, 150.0, 14.0, np.random.default_rng(seed))
    if njs is not None:
        spec.njs = njs
    write_song(tmp_path / spec.song, [spec])
    return load_beatmap(tmp_path / spec.song, DIFFICULTIES[level])


def test_a_perfect_player_cuts_everything_and_poses_are_valid(tmp_path):
    from generator.torchsaber.simulate import simulate_batch

    bm = _one_map(tmp_path)
    P = {k: v.copy() for k, v in player_arrays(sample_players(3, np.random.default_rng(0))).items()}
    for k, v in dict(
        timing_sd=1e-4,
        spatial_sd=1e-4,
        dir_sd=1e-3,
        weakness=0.0,
        fatigue_rate=0.0,
        reaction_need=0.1,
        cross_skill=1.0,
        hand_speed=50.0,
        swing_rate=3000.0,
        anticipation=-0.033,
        backswing=120.0,
        followthrough=80.0,
        height=1.8,
        tech_cap=1e3,
        stream_cap=50.0,
    ).items():
        P[k][:] = v
    g = motion.map_geometry(bm)
    nd = np.zeros((3, len(bm.notes), 6))
    nd[..., 4] = 0.999
    poses, times, _ = motion.generate(g, P, nd, np.zeros((3, 4)), np.ones((3, len(bm.walls))))
    assert poses.shape == (3, len(times), 3, 7) and np.isfinite(poses).all()
    np.testing.assert_allclose(np.linalg.norm(poses[..., 3:], axis=-1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.diff(times), 1 / 60)
    res = simulate_batch(bm, poses[:1], times, 1.8, device="cpu")[0]
    assert res.n_good >= 0.98 * len(bm.notes)
    # the arm's joint ranges bound the swings' extremes (world 5: back-swings measured shorter than world 4's,
    # benchmarks/RESULTS.md), so a perfect player keeps ~0.96 of the points rather than 0.97+
    assert res.score > 0.95


def _mean_score(bm, P, n=12):
    from generator.torchsaber.simulate import simulate_batch

    rng = np.random.default_rng(1)
    nd = rng.standard_normal((n, len(bm.notes), 6))
    nd[..., 4] = rng.random((n, len(bm.notes)))
    poses, times, _ = motion.generate(
        motion.map_geometry(bm), P, nd, rng.random((n, 4)), rng.random((n, len(bm.walls)))
    )
    return float(np.mean([r.score for r in simulate_batch(bm, poses, times, 1.8, device="cpu")]))


def test_players_differ_in_which_maps_are_hard(tmp_path):
    """A fast-but-imprecise and a precise-but-slow player on a dense map with slow notes and a sparse
    map with fast notes: which map is harder depends on who plays (a player × map interaction)."""
    dense_slow = _one_map(tmp_path / "a", level=4, seed=11, njs=12.0)
    sparse_fast = _one_map(tmp_path / "b", level=1, seed=12, njs=22.0)
    base = {k: np.repeat(v, 12) for k, v in player_arrays(sample_players(1, np.random.default_rng(0))).items()}
    for k, v in dict(
        weakness=0.0,
        fatigue_rate=0.0,
        cross_skill=0.7,
        anticipation=-0.033,
        height=1.8,
        backswing=150.0,
        followthrough=130.0,
        reaction_need=0.45,
        tech_cap=250.0,
    ).items():
        base[k] = np.full(12, v)
    fast = dict(
        base,
        swing_rate=np.full(12, 3000.0),
        hand_speed=np.full(12, 9.0),
        stream_cap=np.full(12, 8.0),
        timing_sd=np.full(12, 0.070),
        spatial_sd=np.full(12, 0.10),
        dir_sd=np.full(12, 20.0),
    )
    slow = dict(
        base,
        swing_rate=np.full(12, 900.0),
        hand_speed=np.full(12, 3.0),
        stream_cap=np.full(12, 2.5),
        timing_sd=np.full(12, 0.012),
        spatial_sd=np.full(12, 0.03),
        dir_sd=np.full(12, 6.0),
    )
    f_d, f_s = _mean_score(dense_slow, fast), _mean_score(sparse_fast, fast)
    s_d, s_s = _mean_score(dense_slow, slow), _mean_score(sparse_fast, slow)
    assert f_d - f_s > 0.05, (f_d, f_s, s_d, s_s)  # the fast player finds the fast notes harder
    assert s_s - s_d > 0.05, (f_d, f_s, s_d, s_s)  # the slow player finds the dense map harder


# ---------------------------------------------------------------- builder


def test_disk_and_memory_trajectories_score_identically(micro):
    from generator.torchsaber.simulate import simulate

    reader = WorldReader.open(paths_in(micro))
    human = pd.read_csv(micro / "scores" / "human.csv")
    assert set(human.columns) >= {"player_id", "map_id", "score", "source"}
    assert (human["source"] == "human").all() and human["score"].between(0, 1).all()
    for row in human.iloc[[0, len(human) // 2, len(human) - 1]].itertuples():
        rec = reader.recording(row.player_id, row.map_id)
        assert rec.rate == 60.0 and rec.poses.shape[1:] == (3, 7)
        # the stored score came from TorchSaber's batch over the map's plays, float32: equal to its rounding
        assert simulate(reader.beatmap(row.map_id), rec, device="cpu").score == pytest.approx(row.score, abs=1e-6)
        # the motion itself regenerates bit for bit, alone or with the map's other plays
        others = human.loc[human["map_id"] == row.map_id, "player_id"].tolist()
        together, _, _ = reader.map_trajectories(row.map_id, others, reader.beatmap(row.map_id))
        assert np.array_equal(together[others.index(row.player_id)], rec.poses)


def test_same_seed_same_files_other_seed_other_scores(micro, tmp_path):
    build_world(preset("micro"), 0, paths_in(tmp_path / "again"), progress=False)
    a, b = tree_bytes(micro), tree_bytes(tmp_path / "again")
    assert a.keys() == b.keys()
    assert [k for k in a if a[k] != b[k]] == []
    build_world(preset("micro"), 1, paths_in(tmp_path / "other"), progress=False)
    assert (tmp_path / "other" / "scores" / "human.csv").read_bytes() != a["scores/human.csv"]


def test_a_stopped_build_continues_to_the_same_result(micro, tmp_path):
    root = tmp_path / "resume"
    part = build_world(preset("micro"), 0, paths_in(root), progress=False, max_chunks=2)
    assert part["complete"] is False and part["chunks_done"] == 2
    assert not (root / "scores" / "human.csv").exists()
    # a killed writer leaves at most a temp file: it must not count as a chunk
    (root / "world" / "plays" / ".chunk-00002.npz.abc.tmp").write_bytes(b"partial")
    shutil.rmtree(root / "world" / "maps" / "m00005")  # a map folder lost mid-build
    done = build_world(preset("micro"), 0, paths_in(root), progress=False)
    assert done["complete"]
    assert tree_bytes(root) == tree_bytes(micro)


KILL_CFG = dict(n_songs=24, n_players=40, maps_per_chunk=1)


def test_a_killed_build_continues_to_the_same_result(tmp_path):
    """SIGKILL a real build process mid-way through its chunks; rerunning finishes it, file for file."""
    import os
    import signal
    import subprocess
    import sys
    import time

    root = tmp_path / "killed"
    code = (
        "import sys; from pathlib import Path; from generator.world import WorldPaths, build_world, preset; "
        "r = Path(sys.argv[1]); "
        f"build_world(preset('micro', **{KILL_CFG!r}), 0, WorldPaths(r / 'world' / 'maps', r / 'world' / 'plays', "
        "r / 'world' / 'players.csv', r / 'world' / 'maps.csv', r / 'scores' / 'human.csv', "
        f"r / 'manifest.json'), progress=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(root)], cwd=Path(__file__).resolve().parents[1])
    deadline = time.time() + 120
    while time.time() < deadline and len(list((root / "world" / "plays").glob("chunk-*.npz"))) < 3:
        if proc.poll() is not None:
            break
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL, "the build finished before it could be killed"
    assert not (root / "manifest.json").exists()
    done = build_world(preset("micro", **KILL_CFG), 0, paths_in(root), progress=False)
    assert done["complete"]
    fresh = tmp_path / "fresh"
    build_world(preset("micro", **KILL_CFG), 0, paths_in(fresh), progress=False)
    assert tree_bytes(root) == tree_bytes(fresh)  # temp files of the killed writer are gone too


def test_bad_parameters_raise_world_errors(tmp_path):
    with pytest.raises(WorldError, match="unknown scale"):
        preset("huge")
    with pytest.raises(WorldError, match="positive integer"):
        preset("tiny", n_players=0)
    with pytest.raises(WorldError, match="song_seconds"):
        preset("tiny", song_seconds=(30.0, 10.0))
    with pytest.raises(WorldError, match="unknown world parameter"):
        preset("tiny", players=3)
    with pytest.raises(WorldError, match="seed"):
        build_world(preset("micro"), -1, paths_in(tmp_path), progress=False)
    with pytest.raises(WorldError, match="workers"):
        build_world(preset("micro"), 0, paths_in(tmp_path), progress=False, workers=0)


def test_refuses_to_mix_two_worlds(micro, tmp_path):
    root = tmp_path / "mix"
    build_world(preset("micro"), 0, paths_in(root), progress=False, max_chunks=1)
    with pytest.raises(WorldError, match="refusing to mix"):
        build_world(preset("micro"), 3, paths_in(root), progress=False)


def test_play_matrix_is_heavy_tailed_and_skill_matched():
    from generator.world.playmatrix import sample_plays

    cfg = preset("tiny")
    rng = np.random.default_rng(0)
    n = 3000
    level = rng.integers(0, 5, n)
    maps = pd.DataFrame(
        {
            "map_id": [f"m{i:05d}" for i in range(n)],
            "difficulty_value": level + rng.random(n),
            # song factor × difficulty factor, as build_maps draws them
            "popularity": np.exp(rng.normal(0, np.hypot(cfg.popularity_sigma, 0.4), n)),
        }
    )
    players = sample_players(3000, np.random.default_rng(1))
    plays = sample_plays(maps, players, cfg, np.random.default_rng(2))
    assert not plays.duplicated(["player_id", "map_id"]).any()
    per_map = plays.groupby("map_id").size().sort_values(ascending=False)
    top = per_map.iloc[: len(per_map) // 100].mean()
    assert top > 4 * per_map.median()  # the top 1 % is a real head
    per_player = plays.groupby("player_id").size()
    assert per_player.max() > 4 * per_player.median()  # a few players play many maps
    d = plays.merge(maps, on="map_id").merge(players[["player_id", "skill"]], on="player_id")
    assert np.corrcoef(d["skill"], d["difficulty_value"])[0, 1] > 0.5


def test_hands_are_the_bodys_arm_within_its_joint_ranges(tmp_path):
    """Every frame's controller is the physics arm's forward kinematics at joint angles inside their AAOS ranges,
    from a shoulder placed by the body's proportions under the headset (which sways and dodges), so it is never
    beyond the straight arm; the quaternion's blade is the arm's."""
    from generator.physics import arm
    from generator.physics.body import EYE, HEADSET_FORWARD, SHOULDER, SHOULDER_WIDTH, arm_length
    from generator.replay.features import quat_to_matrix

    bm = _one_map(tmp_path, level=3, seed=5)
    rng = np.random.default_rng(0)
    P = player_arrays(sample_players(4, rng))
    nd = rng.standard_normal((4, len(bm.notes), 6))
    nd[..., 4] = rng.random((4, len(bm.notes)))
    poses, times, info = motion.generate(
        motion.map_geometry(bm), P, nd, rng.random((4, 4)), rng.random((4, len(bm.walls)))
    )
    h = P["height"][:, None]
    for hand, sigma in enumerate((-1.0, 1.0)):
        q = motion.eval_hand(info[hand], times)
        assert ((q >= arm.LOWER) & (q <= arm.UPPER)).all()
        rel, mat = arm.forward(q, sigma, h, np.zeros(3))
        shoulder = poses[:, :, 0, :3] + np.stack(
            np.broadcast_arrays(sigma * SHOULDER_WIDTH / 2 * h, -(EYE - SHOULDER) * h, -HEADSET_FORWARD + 0 * h), -1
        )
        np.testing.assert_allclose(poses[:, :, 1 + hand, :3], shoulder + rel, atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(poses[:, :, 1 + hand, 3:]), mat, atol=1e-9)
        assert (np.linalg.norm(rel, axis=-1) <= arm_length(1.0) * h + 1e-9).all()
    assert np.ptp(poses[:, :, 0, 0]) > 0.05  # the head (and the shoulders) moved


def test_dodges_and_crouches_accelerate_the_head_at_most_one_g():
    """A full wall over the head's lanes and a crouch wall: the head moves aside and down at no more than
    motion.DODGE_ACC (1 g) and reaches it (the move is the shortest such); an aware player is fully aside before
    the wall arrives, a late one is still in its way when it does."""
    from types import SimpleNamespace

    from generator.beatmap.types import Walls

    walls = Walls(
        time=np.array([2.0, 5.0]),
        beat=np.array([4.0, 10.0]),
        duration=np.array([1.0, 1.0]),
        x=np.array([1, 0]),
        y=np.array([0, 2]),
        w=np.array([2, 4]),
        h=np.array([5, 3]),
    )
    geom = SimpleNamespace(beatmap=SimpleNamespace(walls=walls))
    P = {
        "sway_amp": np.zeros(2),
        "sway_freq": np.full(2, 0.3),
        "lean_x": np.zeros(2),
        "height": np.full(2, 1.8),
        "wall_awareness": np.array([1.0, 0.0]),
    }  # player 0 aware, 1 late
    rate = 600.0
    times = np.arange(0.0, 7.0, 1.0 / rate)
    head = motion.eval_head(geom, P, np.zeros((2, 2)), np.full((2, 2), 0.5), np.zeros((2, len(times))), times)
    acc = np.abs(np.diff(head[..., :2], 2, axis=1)) * rate**2
    assert acc.max() <= 1.01 * motion.DODGE_ACC
    assert acc[..., 0].max(1).min() >= 0.97 * motion.DODGE_ACC and acc[..., 1].max(1).min() >= 0.97 * motion.DODGE_ACC
    at = {s: int(round(s * rate)) for s in (2.0 - motion.DODGE_READY, 2.0, 5.0 - motion.DODGE_READY, 5.0)}
    rest_y = motion.EYE_Y * 1.8
    assert abs(head[0, at[2.0 - motion.DODGE_READY], 0]) == pytest.approx(motion.DODGE_X, abs=1e-3)
    assert head[0, at[5.0 - motion.DODGE_READY], 1] == pytest.approx(rest_y - motion.CROUCH_Y, abs=1e-3)
    assert abs(head[1, at[2.0], 0]) < 0.05 and head[1, at[5.0], 1] > rest_y - 0.05
