"""The player model's data side: keyframes, game-state windows, play roles, the cache and the item sampler."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from generator.beatmap.types import Bombs, ColorNotes, Walls
from generator.model.batch import BOMB_DIM, NOTE_DIM, WALL_DIM
from generator.model.cache import ROLES, build_cache, load_cache, play_roles, save_cache
from generator.model.config import preset
from generator.model.gamestate import gather, note_static, object_table, time_code
from generator.model.keyframes import features_to_world, keyframe_features, pose_errors
from generator.model.plays import WorldPlays
from generator.model.sampler import ItemSampler
from generator.replay.features import quat_to_matrix
from generator.world import WorldReader
from generator.world.builder import WORLD_VERSION
from psp.splits import paper_split
from psp.tables import load_scores
from psp.workspace import Workspace


@pytest.fixture(scope="module")
def world(mini_world):
    ws = Workspace.at(mini_world)
    reader = WorldReader.open(ws.world_paths())
    split = paper_split(load_scores(ws.human_csv).human, seed=0)
    return ws, WorldPlays(reader, WORLD_VERSION), split


@pytest.fixture(scope="module")
def cache(world):
    _, source, split = world
    roles = play_roles(source.plays(), split.main, split.holdout_players, split.holdout_maps, split.dropped_maps)
    return build_cache(source, roles, source.identity(), progress=False)


# --- keyframes ------------------------------------------------------------------------------------------
def _random_poses(rng, F):
    q = rng.standard_normal((F, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.concatenate([rng.normal(0, 0.5, (F, 3, 3)), q], -1)


def test_keyframes_invert_to_world_poses():
    rng = np.random.default_rng(0)
    poses = _random_poses(rng, 41)
    kf = keyframe_features(poses, stride=4)
    assert kf.shape == (11, 27) and kf.dtype == np.float32
    pos, rot = features_to_world(kf)
    np.testing.assert_allclose(pos, poses[::4, :, :3], atol=1e-5)
    np.testing.assert_allclose(rot, quat_to_matrix(poses[::4, :, 3:]), atol=1e-5)
    p_err, r_err = pose_errors(kf, kf)
    assert p_err.max() < 1e-6 and r_err.max() < 0.05


def test_hand_rotation_is_relative_to_the_head():
    """Turning the whole body (head and hands) about the vertical leaves the hands' rotation features alone."""
    rng = np.random.default_rng(1)
    poses = _random_poses(rng, 5)
    yaw = np.array([0.0, np.sin(0.35), 0.0, np.cos(0.35)])  # quaternion xyzw, 40° about y
    x1, y1, z1, w1 = yaw
    turned = poses.copy()
    q = poses[..., 3:]
    x2, y2, z2, w2 = np.moveaxis(q, -1, 0)
    turned[..., 3:] = np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        -1,
    )
    a, b = keyframe_features(poses, 1), keyframe_features(turned, 1)
    for dev in (1, 2):
        np.testing.assert_allclose(a[:, dev * 9 + 3 : dev * 9 + 9], b[:, dev * 9 + 3 : dev * 9 + 9], atol=1e-5)
    assert not np.allclose(a[:, 3:9], b[:, 3:9], atol=1e-3)  # the head itself did turn


# --- game state -----------------------------------------------------------------------------------------
def _brute_force(bm, t, cfg):
    """The window rule written as a plain loop over one map's objects."""
    lo, hi = cfg.lookahead_lo, cfg.lookahead_hi
    notes = [(bm.notes.time[i], i) for i in range(len(bm.notes)) if lo < bm.notes.time[i] - t <= hi]
    bombs = [(bm.bombs.time[i], i) for i in range(len(bm.bombs)) if lo < bm.bombs.time[i] - t <= hi]
    walls = [
        (bm.walls.time[i], i)
        for i in range(len(bm.walls))
        if bm.walls.time[i] + bm.walls.duration[i] - t > lo and bm.walls.time[i] - t <= hi
    ]
    static = note_static(bm)
    out = {}
    for name, rows, cap in (
        ("notes", notes, cfg.max_notes),
        ("bombs", bombs, cfg.max_bombs),
        ("walls", walls, cfg.max_walls),
    ):
        rows = sorted(rows, key=lambda r: (r[0], r[1]))[:cap]
        feats = []
        for time, i in rows:
            tc = time_code(np.array(time - t))
            if name == "notes":
                feats.append(np.concatenate([tc, static[i]]))
            elif name == "bombs":
                feats.append(np.concatenate([tc, [(bm.bombs.x[i] - 1.5) / 1.5, bm.bombs.y[i] - 1.0]]))
            else:
                w = bm.walls
                feats.append(
                    np.concatenate(
                        [
                            tc,
                            [
                                (w.x[i] - 1.5) / 1.5,
                                w.y[i] - 1.0,
                                w.w[i],
                                w.h[i],
                                w.duration[i],
                                w.time[i] + w.duration[i] - t,
                            ],
                        ]
                    )
                )
        out[name] = np.array(feats) if feats else np.zeros((0, 0))
    return out


def _empty(bm):
    f, i = np.zeros(0), np.zeros(0, np.int64)
    return dataclasses.replace(
        bm, notes=ColorNotes(f, f, i, i, i, i, f, i, f, f), bombs=Bombs(f, f, i, i), walls=Walls(f, f, f, i, i, i, i)
    )


@pytest.mark.parametrize("cap", [20, 3])
def test_gather_equals_a_brute_force_loop(world, cap):
    _, source, _ = world
    maps = list(source.reader.maps["map_id"][:12])
    bms = [source.beatmap(m) for m in maps]
    bms.append(_empty(bms[0]))  # a map with no objects at all
    assert any(len(b.walls) for b in bms) and any(len(b.bombs) for b in bms)
    cfg = preset("micro", max_notes=cap, max_bombs=cap, max_walls=cap)[0]
    table = object_table(bms)
    rng = np.random.default_rng(2)
    map_idx = rng.integers(0, len(bms), 200)
    t = rng.uniform(-3.0, 14.0, 200)  # before the first note and after the last too
    g = gather(table, map_idx, t, cfg)
    assert g["notes"].shape[2] == NOTE_DIM and g["bombs"].shape[2] == BOMB_DIM and g["walls"].shape[2] == WALL_DIM
    assert g["notes"].shape[1] <= cap
    if cap == 3:
        assert g["notes_mask"].sum(1).max() == 3  # some windows hold more than 3 notes
    for b in range(200):
        ref = _brute_force(bms[map_idx[b]], t[b], cfg)
        for name in ("notes", "bombs", "walls"):
            m = g[f"{name}_mask"][b]
            assert m.sum() == len(ref[name]) and m[: len(ref[name])].all()
            if len(ref[name]):
                np.testing.assert_allclose(g[name][b][m], ref[name], atol=1e-5)
            assert not g[name][b][~m].any()


def test_gather_with_no_objects_anywhere(world):
    _, source, _ = world
    bm = _empty(source.beatmap(source.reader.maps["map_id"][0]))
    cfg = preset("micro")[0]
    g = gather(object_table([bm]), np.zeros(4, np.int64), np.linspace(0, 5, 4), cfg)
    assert g["notes"].shape == (4, 0, NOTE_DIM) and g["walls_mask"].shape == (4, 0)


def test_time_code_resolves_one_frame():
    """Two arrivals one 60 Hz frame apart differ by at least 0.3 in some component (released code: 0.017)."""
    t = np.linspace(-0.1, 2.0, 200)
    d = np.abs(time_code(t + 1 / 60) - time_code(t))[:, 1:].max(1)
    assert d.min() > 0.3


# --- roles, cache, sampler ------------------------------------------------------------------------------
def test_no_held_out_pair_or_map_is_trained_on(cache, world):
    _, _, split = world
    train = cache.plays_of("train")
    players = set(cache.player_ids[cache.player[train]])
    maps = set(cache.map_ids[cache.map[train]])
    assert not players & set(split.holdout_players)
    assert not maps & (set(split.holdout_maps) | set(split.dropped_maps))
    pairs = set(zip(cache.player_ids[cache.player[train]], cache.map_ids[cache.map[train]]))
    assert pairs == set(zip(split.main["player_id"], split.main["map_id"]))
    ref = cache.plays_of("ref")
    assert set(cache.player_ids[cache.player[ref]]) <= set(split.holdout_players)
    assert not set(cache.map_ids[cache.map[ref]]) & (set(split.holdout_maps) | set(split.dropped_maps))
    val = cache.plays_of("val")
    assert len(val) and set(cache.map_ids[cache.map[val]]) <= set(split.holdout_maps)


def test_roles_drop_plays_nobody_may_use():
    plays = pd.DataFrame(
        {"player_id": ["a", "a", "h", "h", "a", "h"], "map_id": ["m", "x", "m", "x", "d", "d"], "score": [0.5] * 6}
    )
    main = pd.DataFrame({"player_id": ["a"], "map_id": ["m"]})
    r = play_roles(plays, main, holdout_players=["h"], holdout_maps=["x"], dropped_maps=["d"])
    assert dict(zip(zip(r.player_id, r.map_id), r.role)) == {("a", "m"): "train", ("h", "m"): "ref", ("h", "x"): "val"}


def test_cache_round_trips(cache, tmp_path):
    save_cache(cache, tmp_path / "c.npz")
    back = load_cache(tmp_path / "c.npz")
    for f in ("keyframes", "kf_off", "t0", "player", "map", "role", "score", "player_ids", "map_ids", "mean", "std"):
        np.testing.assert_array_equal(getattr(back, f), getattr(cache, f))
    np.testing.assert_array_equal(back.objects.walls.key, cache.objects.walls.key)
    assert back.identity == cache.identity and back.stride == cache.stride


def test_keyframes_match_the_stored_play(cache, world):
    """A cached play's keyframes are its regenerated recording, normalised, every 4th frame."""
    _, source, _ = world
    from generator.replay.normalise import normalise

    p = int(cache.plays_of("train")[3])
    rec = normalise(source.reader.recording(cache.player_ids[cache.player[p]], cache.map_ids[cache.map[p]]))
    ref = keyframe_features(rec.poses, 4)
    got = cache.keyframes[cache.kf_off[p] : cache.kf_off[p + 1]].astype(np.float32)
    np.testing.assert_allclose(got, ref, atol=2e-3)


def test_keyframe_frames_alone_give_the_full_plays_keyframes(world):
    """``every=4`` (the cache's path) computes the body limits at the keyframe frames only: the same keyframes
    bit for bit, the head complete, and every other frame's hands NaN so nothing reads them unawares."""
    _, source, _ = world
    plays = source.plays()
    map_id = plays["map_id"].value_counts().index[0]
    pids = plays.loc[plays["map_id"] == map_id, "player_id"].tolist()[:6]
    full = source.trajectories(map_id, pids)
    sparse = source.trajectories(map_id, pids, every=4)
    from generator.replay.normalise import normalise_poses

    for a, b in zip(full, sparse):
        np.testing.assert_array_equal(a.poses[:, 0], b.poses[:, 0])
        np.testing.assert_array_equal(a.poses[::4, 1:, :3], b.poses[::4, 1:, :3])
        assert np.isnan(b.poses[1::4, 1:]).all() and np.isnan(b.poses[3::4, 1:]).all()
        ka = keyframe_features(normalise_poses(a.poses, a.height)[0], 4)
        kb = keyframe_features(normalise_poses(b.poses, b.height)[0], 4)
        assert ka.tobytes() == kb.tobytes()


def test_exemplars_come_from_the_same_player_on_other_maps(cache):
    cfg = preset("micro")[0]
    s = ItemSampler(cache, cfg, "train", "train")
    rng = np.random.default_rng(3)
    items = s.draw_items(rng, 300)
    ex, ex_item, n_ref = s.draw_exemplars(rng, items)
    assert n_ref.max() <= cfg.max_ref and np.bincount(ex_item, minlength=300).tolist() == n_ref.tolist()
    assert np.all(cache.player[ex.play] == cache.player[items.play[ex_item]])
    assert np.all(cache.map[ex.play] != cache.map[items.play[ex_item]])
    assert np.all(cache.role[ex.play] == ROLES.index("train"))
    for b in range(300):  # distinct plays: one segment repeated is not 5 exemplars
        mine = ex.play[ex_item == b]
        assert len(set(mine.tolist())) == len(mine)
    donors = s.draw_items(rng, 300).play
    ex, ex_item, _ = s.draw_exemplars(rng, items, n_ref=2, donors=donors)
    assert np.all(cache.player[ex.play] == cache.player[donors[ex_item]])
    assert np.all(cache.map[ex.play] != cache.map[items.play[ex_item]])


def test_held_out_exemplars_are_their_ref_plays(cache):
    cfg = preset("micro")[0]
    s = ItemSampler(cache, cfg, "val", "ref")
    rng = np.random.default_rng(4)
    items = s.draw_items(rng, 50)
    assert np.all(cache.role[items.play] == ROLES.index("val"))
    ex, ex_item, _ = s.draw_exemplars(rng, items, n_ref=5)
    assert len(ex.play) and np.all(cache.role[ex.play] == ROLES.index("ref"))
    assert np.all(cache.map[ex.play] != cache.map[items.play[ex_item]])


def test_batch_shapes_and_history_clamp(cache):
    cfg = preset("micro")[0]
    s = ItemSampler(cache, cfg, "train", "train")
    batch = s.sample(np.random.default_rng(5), 16)
    assert batch.history.shape == (16, cfg.history, 27) and batch.target.shape == (16, cfg.chunk, 27)
    assert batch.ex_chunk.shape[1:] == (cfg.chunk, 27) and int(batch.n_ref.sum()) == batch.ex_item.shape[0]
    from generator.model.sampler import Items

    p = int(s.targets[0])
    hist, chunk = s.motion(Items(np.array([p]), np.array([0])))
    first = cache.keyframes[cache.kf_off[p]].astype(np.float32)
    np.testing.assert_array_equal(hist[0], np.stack([first, first]))  # before the song: the first pose held
    np.testing.assert_array_equal(chunk[0, 0], first)


def test_player_skill_is_the_mean_within_map_percentile_of_the_pool(cache):
    """The skill head's target, by a plain loop: each pool play's score ranked among the pool's plays of its map
    (ties counted half), averaged per player; 0.5 for players with no pool play. Sent only when asked for."""
    from dataclasses import replace

    cfg = preset("micro")[0]
    s = ItemSampler(cache, cfg, "train", "train")
    want = {}
    for p in s.refs:
        others = cache.score[s.refs[cache.map[s.refs] == cache.map[p]]]
        below, ties = np.sum(others < cache.score[p]), np.sum(others == cache.score[p])
        want.setdefault(int(cache.player[p]), []).append((below + 0.5 * ties) / len(others))
    skill = s.player_skill
    assert skill.shape == (len(cache.player_ids),) and skill.dtype == np.float32
    for player in range(len(cache.player_ids)):
        assert skill[player] == pytest.approx(np.mean(want[player]) if player in want else 0.5, abs=1e-6)
    assert s.sample(np.random.default_rng(5), 8).ex_skill is None
    batch = ItemSampler(cache, replace(cfg, skill_weight=1.0), "train", "train").sample(np.random.default_rng(5), 8)
    np.testing.assert_array_equal(batch.ex_skill.numpy(), skill[batch.ex_player.numpy()])
