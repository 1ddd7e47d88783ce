"""The ``similar`` exemplar choice (issue 25, item 10): a pair's own exemplar plays taken from the player's maps
most like the target, opt-in and keyed apart; the default random draw is unchanged, exemplar for exemplar."""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from generator.errors import TableError
from generator.model.cache import build_cache, play_roles
from generator.model.config import preset
from generator.model.plays import WorldPlays
from generator.model.sampler import Items
from generator.rollout.grid import EXEMPLAR_STREAM, SIMILAR, JobMaker, Variant, map_profile, plan
from generator.world import WorldReader
from generator.world.builder import WORLD_VERSION
from psp.cli import generate as generate_cli
from psp.sources.base import GenerateRequest
from psp.sources.k import _variants
from psp.splits import paper_split
from psp.tables import load_scores
from psp.workspace import Workspace


@pytest.fixture(scope="module")
def maker(mini_world):
    """A JobMaker over the mini world's cache (no trained model: the exemplar choice reads only the cache)."""
    ws = Workspace.at(mini_world)
    source = WorldPlays(WorldReader.open(ws.world_paths()), WORLD_VERSION)
    split = paper_split(load_scores(ws.human_csv).human, seed=0)
    roles = play_roles(source.plays(), split.main, split.holdout_players, split.holdout_maps, split.dropped_maps)
    cache = build_cache(source, roles, source.identity(), progress=False)
    return JobMaker(cache, SimpleNamespace(cfg=preset("micro")[0]), lambda m: None, {})


def _target(maker: JobMaker, n_ref: int = 3):
    """(player id, target map id, pool) of the player with the largest exemplar pool (more plays than n_ref)."""
    c = maker.cache
    best = max(range(len(c.player_ids)), key=lambda p: len(maker.sampler.player_pool(p, -1)))
    pool_all = maker.sampler.player_pool(best, -1)
    target = int(c.map[pool_all[0]])
    pool = maker.sampler.player_pool(best, target)
    assert len(pool) > n_ref
    return str(c.player_ids[best]), str(c.map_ids[target]), pool


def test_map_profile_is_standardised_note_density(maker):
    c = maker.cache
    prof = map_profile(c.objects)
    assert prof.shape == (c.objects.n_maps, 2) and np.isfinite(prof).all()
    np.testing.assert_allclose(prof.mean(0), 0.0, atol=1e-9)
    notes = c.objects.notes
    counts = np.diff(notes.off)
    spans = [max(notes.time[notes.off[m + 1] - 1] - notes.time[notes.off[m]], 4.0) for m in range(len(counts))]
    density = np.log(counts / np.asarray(spans))
    assert np.corrcoef(density, prof[:, 0])[0, 1] == pytest.approx(1.0)  # feature 0: log notes per second


def test_similar_takes_the_nearest_maps_of_the_players_other_plays(maker):
    player, target, pool = _target(maker)
    prof = map_profile(maker.cache.objects)
    dist = np.linalg.norm(prof[maker.cache.map[pool]] - prof[maker.map_index[target]], axis=1)
    _, plays = maker.exemplars(player, target, 3, np.random.default_rng(1), choice="similar")
    assert len(plays) == 3 and len(set(plays.tolist())) == 3 and np.array_equal(plays, np.sort(plays))
    chosen = np.isin(pool, plays)
    assert dist[chosen].max() <= dist[~chosen].min()  # none left out is nearer than one taken
    assert not (maker.cache.map_ids[maker.cache.map[plays]] == target).any()
    assert (maker.cache.player_ids[maker.cache.player[plays]] == player).all()
    _, again = maker.exemplars(player, target, 3, np.random.default_rng(1), choice="similar")
    assert np.array_equal(plays, again)  # the seed decides ties, nothing else
    with pytest.raises(ValueError):
        maker.exemplars(player, target, 3, np.random.default_rng(1), choice="nearest")


def test_the_default_draw_is_unchanged(maker):
    """The random choice makes the draws it always made: the same plays and segment starts for a seed."""
    player, target, pool = _target(maker)
    ex, plays = maker.exemplars(player, target, 3, np.random.default_rng(7))
    rng = np.random.default_rng(7)
    want = np.sort(rng.choice(pool, size=3, replace=False))
    start = (rng.random(3) * maker.sampler.n_starts[want]).astype(np.int64)
    hist, chunk = maker.sampler.motion(Items(want, start))
    assert np.array_equal(plays, want)
    assert np.array_equal(ex.history.numpy(), hist) and np.array_equal(ex.chunk.numpy(), chunk)
    ex2, plays2 = maker.exemplars(player, target, 3, np.random.default_rng(7), choice="random")
    assert np.array_equal(plays2, plays) and np.array_equal(ex2.chunk.numpy(), chunk)


def test_similar_rows_are_keyed_apart_and_their_jobs_use_the_choice(maker):
    """A similar row is another job (key, seed) than the own row of its pair, and JobMaker.job gives each row
    the exemplars of its choice, drawn from its job seed's exemplar stream."""
    player, target, _ = _target(maker)
    pairs = pd.DataFrame({"player_id": [player], "map_id": [target]})
    jobs = plan(pairs, [Variant(3, 2, "best"), Variant(3, 2, "best", SIMILAR)], seed=0)
    assert sorted(jobs["exemplars"]) == ["own", SIMILAR] and jobs["job_seed"].nunique() == 2
    maker.heights[player] = 1.7
    for r in jobs.itertuples():
        job, used = maker.job(r)
        rng = np.random.default_rng([int(r.job_seed) % (2**63), EXEMPLAR_STREAM])
        ex, plays = maker.exemplars(player, target, 3, rng, "similar" if r.exemplars == SIMILAR else "random")
        assert used == len(plays) == 3 and np.array_equal(job.exemplars.chunk.numpy(), ex.chunk.numpy())


def test_the_flag_reaches_the_variants_and_is_refused_elsewhere():
    parser = argparse.ArgumentParser()
    generate_cli.register(parser.add_subparsers())
    args = parser.parse_args(["generate", "--workspace", "WS", "--exemplar-choice", "similar", "--argmax"])
    req = generate_cli.request(args)
    assert req.exemplar_choice == "similar"
    assert {v.exemplars for v in _variants(req)} == {SIMILAR}
    default = generate_cli.request(parser.parse_args(["generate", "--workspace", "WS"]))
    assert default.exemplar_choice == "random" and {v.exemplars for v in _variants(default)} == {"own"}
    with pytest.raises(TableError):
        GenerateRequest(source="oracle", exemplar_choice="similar").check()
    with pytest.raises(TableError):
        GenerateRequest(exemplar_choice="closest").check()
    GenerateRequest(exemplar_choice="similar").check()
