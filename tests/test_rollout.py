"""One rollout job: emitted frames are the scored frames, keyframes land on their frames, seeds decide."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import copy_world, train_micro

from generator.model.cache import load_cache
from generator.model.sampler import ItemSampler
from generator.model.train import load_model
from generator.rollout.interpolate import keyframe_poses
from generator.rollout.rollout import Exemplars, Job, RolloutConfig, _frame, pick, rollout, rollout_many
from generator.world import WorldReader
from psp.workspace import Workspace


@pytest.fixture(scope="module")
def job(mini_world, tmp_path_factory):
    ws = copy_world(mini_world, tmp_path_factory.mktemp("rollout") / "ws")
    train_micro(ws)
    model, _ = load_model(ws / "generator" / "checkpoint.pt")
    cache = load_cache(ws / "generator" / "cache.npz")
    sampler = ItemSampler(cache, model.cfg, "val", "ref")
    play = int(sampler.targets[0])
    rng = np.random.default_rng(0)
    items = sampler.draw_items(rng, 1)
    items = type(items)(np.array([play]), items.start)
    ex, ex_item, got = sampler.draw_exemplars(rng, items, n_ref=3)
    batch = sampler.batch(items, ex, ex_item, got)
    reader = WorldReader.open(Workspace.at(ws).world_paths())
    map_id = cache.map_ids[cache.map[play]]
    height = float(reader.players.set_index("player_id").loc[cache.player_ids[cache.player[play]], "height"])
    return model, reader.beatmap(map_id), height, Exemplars(batch.ex_history, batch.ex_chunk, batch.ex_game)


def test_emitted_frames_are_the_scored_frames(job):
    model, bm, height, ex = job
    cfg = RolloutConfig(n_traj=4)
    r = rollout(model, bm, height, ex, cfg, seed=0)
    T, S, k = model.cfg.chunk, model.cfg.stride, cfg.context_frames
    n = len(r.rewards)
    assert r.poses.shape == (n * T * S - (S - 1), 3, 7) and r.times[-1] >= bm.song_duration
    new = r.scored[:, k:]  # each window's chunk frames, 64c−3 … 64c+60
    emitted = np.concatenate(new)[S - 1 :]  # from frame 0 on
    assert np.array_equal(emitted, r.poses)  # bitwise
    for c in range(1, n):  # each window's context is what was emitted
        assert np.array_equal(r.scored[c, :k], np.concatenate(new[:c])[-k:])
    for c in range(n):
        for kk in (0, 5, T - 1):
            f = T * S * c + S * kk
            want = _frame(keyframe_poses(r.keyframes[T * c + kk][None])[0], height)
            np.testing.assert_allclose(r.poses[f, :, :3], want[:, :3], atol=1e-9)
    assert 0.0 <= r.score <= 1.0


def test_same_seed_same_rollout(job):
    model, bm, height, ex = job
    cfg = RolloutConfig(n_traj=4)
    a, b = rollout(model, bm, height, ex, cfg, seed=3), rollout(model, bm, height, ex, cfg, seed=3)
    assert np.array_equal(a.poses, b.poses) and a.score == b.score
    c = rollout(model, bm, height, ex, cfg, seed=4)
    assert not np.array_equal(a.poses, c.poses)


def test_more_candidates_more_reward(job):
    """Best of 32 beats best of 1 on the mean chosen reward (same model, same map, a few seeds)."""
    model, bm, height, ex = job
    one = np.mean([rollout(model, bm, height, ex, RolloutConfig(n_traj=1), seed=s).rewards.mean() for s in range(3)])
    many = np.mean([rollout(model, bm, height, ex, RolloutConfig(n_traj=32), seed=s).rewards.mean() for s in range(3)])
    assert many >= one


def test_a_job_alone_equals_the_job_in_a_batch(job):
    """Stepping jobs together changes nothing for any of them: same frames and score as each alone."""
    model, bm, height, ex = job
    cfg = RolloutConfig(n_traj=4)
    none = Exemplars(ex.history[:0], ex.chunk[:0], ex.game.index(torch.zeros(0, dtype=torch.int64)))
    jobs = [Job(bm, height, ex, 1), Job(bm, height + 0.1, none, 2), Job(bm, height, ex, 5)]
    together = rollout_many(model, jobs, cfg)
    for j, t in zip(jobs, together):
        alone = rollout(model, j.beatmap, j.height, j.exemplars, cfg, seed=j.seed)
        np.testing.assert_allclose(t.poses, alone.poses, atol=1e-6)
        assert abs(t.score - alone.score) < 1e-9
    assert not np.array_equal(together[0].poses, together[2].poses)  # seeds differ


def test_argmax_is_one_deterministic_candidate(job):
    model, bm, height, ex = job
    a = rollout(model, bm, height, ex, RolloutConfig(n_traj=8, argmax=True), seed=0)
    b = rollout(model, bm, height, ex, RolloutConfig(n_traj=1, argmax=True), seed=9)
    assert np.array_equal(a.poses, b.poses)  # no draw depends on the seed


def test_pick_keeps_the_best_or_the_candidate_at_its_quantile():
    r = np.array([0.3, 0.9, 0.1, 0.9, 0.5])
    assert pick(r, 1.0) == 1  # the best, first of equals (np.argmax)
    assert pick(r, 0.0) == 2  # the worst
    assert pick(r, 0.5) == 4  # the median: order 2, 0, 4, 1, 3
    assert pick(r, 0.9) == 3  # round(0.9 · 4) = 4: the last of the equal best
    assert pick(np.array([0.2]), 0.3) == 0


def test_rank_orders_the_kept_rewards(job, monkeypatch):
    """Same seed, so the first chunk's candidates are the same: rank 0 keeps the worst of them, 1 the best; a
    job's default rank is the paper's best-of-n. The micro model hits no note (every TorchSaber reward ties at
    0), so a stand-in reward — the right hand's mean height over the new frames — orders the candidates."""
    import generator.rollout.rollout as ro

    model, bm, height, ex = job
    k = RolloutConfig().context_frames
    monkeypatch.setattr(
        ro,
        "window_reward",
        lambda scene, window, times, lambdas, context_frames: window[:, :, context_frames:, 2, 1].mean(-1),
    )
    low, mid, high, default = rollout_many(
        model,
        [Job(bm, height, ex, 3, rank=q) for q in (0.0, 0.5, 1.0)] + [Job(bm, height, ex, 3)],
        RolloutConfig(n_traj=8),
    )
    assert low.rewards[0] < mid.rewards[0] < high.rewards[0]
    assert low.rewards.mean() < high.rewards.mean()  # later chunks start from different states: not chunk-wise
    assert np.array_equal(default.poses, high.poses) and k == 24
    with pytest.raises(ValueError, match="rank"):
        Job(bm, height, ex, 3, rank=1.5)


def test_jobs_of_several_heights_share_one_reward_call_a_chunk(job, monkeypatch):
    """The jobs of one map share one reward call a chunk whatever their heights (a scene of several heights, row g
    job g's), and each job's rows — frames, kept rewards, score and verdict — are bit for bit those of the jobs
    of its height rolled out on their own. The micro model hits no note (TorchSaber's rewards tie at 0), so a
    stand-in reward that reads each row's own scene — the right hand's distance from the mean end height of
    the map's notes at that row's height — decides which candidate a job keeps."""
    import generator.rollout.rollout as ro

    model, bm, height, ex = job
    calls = []

    def stand_in(scene, window, times, lambdas, context_frames):
        calls.append(scene.rows)
        y_end = scene.notes.y_end.mean(-1).reshape(-1, 1)  # (rows or 1, 1): each row's height's notes
        return -(window[:, :, context_frames:, 2, 1].mean(-1) - y_end).abs()

    monkeypatch.setattr(ro, "window_reward", stand_in)
    heights = (height, height + 0.4, height - 0.3, height + 0.4)
    jobs = [Job(bm, h, ex, s) for s, h in enumerate(heights)]
    cfg = RolloutConfig(n_traj=8)
    together = rollout_many(model, jobs, cfg)
    assert calls == [len(jobs)] * len(together[0].rewards)  # one call a chunk, a row per job
    for h in set(heights):
        mine = [i for i, j in enumerate(jobs) if j.height == h]
        for i, alone in zip(mine, rollout_many(model, [jobs[i] for i in mine], cfg)):
            t = together[i]
            assert np.array_equal(t.poses, alone.poses) and np.array_equal(t.rewards, alone.rewards)
            assert t.score == alone.score == t.result.score
            assert np.array_equal(t.result.outcome, alone.result.outcome)
    assert not np.array_equal(together[1].poses, together[3].poses)  # same height, other seed
