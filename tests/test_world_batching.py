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
