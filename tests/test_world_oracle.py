"""The world oracle: fresh plays of (player, map) pairs by the true players, scored like the world's."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from generator.errors import TableError, WorldError
from generator.world import ORACLE_STREAM, WorldReader, oracle_scores
from generator.world.store import DRAW_STREAM


@pytest.fixture(scope="module")
def reader(mini_world):
    from psp.workspace import Workspace

    return WorldReader.open(Workspace.at(mini_world).world_paths())


@pytest.fixture(scope="module")
def stored(reader):
    return reader.play_table()


@pytest.fixture(scope="module")
def oracle(reader, stored):
    return oracle_scores(reader, stored[["player_id", "map_id"]], seed=0)


def test_world_stream_replays_stored_scores(reader, stored):
    sub = stored.iloc[::10].reset_index(drop=True)
    rep = oracle_scores(reader, sub, seed=reader.seed, stream=DRAW_STREAM)
    np.testing.assert_allclose(rep["score"].to_numpy(), sub["score"].to_numpy(), rtol=0, atol=1e-6)


def test_frame_shape_and_order(stored, oracle):
    assert list(oracle.columns) == ["player_id", "map_id", "score", "source", "seed"]
    assert (oracle["player_id"].to_numpy() == stored["player_id"].to_numpy()).all()
    assert (oracle["map_id"].to_numpy() == stored["map_id"].to_numpy()).all()
    assert (oracle["source"] == "oracle").all() and (oracle["seed"] == 0).all()
    assert np.isfinite(oracle["score"]).all() and oracle["score"].between(0, 1).all()


def test_oracle_differs_from_stored_but_correlates(stored, oracle):
    x, y = oracle["score"].to_numpy(), stored["score"].to_numpy()
    assert ORACLE_STREAM != DRAW_STREAM
    assert np.mean(np.abs(x - y) > 1e-9) > 0.8  # fresh draws: most plays change
    assert np.corrcoef(x, y)[0, 1] > 0.8  # measured 0.91-0.92 (seeds 0-2)
    d = pd.DataFrame({"m": stored["map_id"], "x": x, "y": y})
    d = d[d.groupby("m")["m"].transform("size") >= 2]
    xc = d["x"] - d.groupby("m")["x"].transform("mean")
    yc = d["y"] - d.groupby("m")["y"].transform("mean")
    assert np.corrcoef(xc, yc)[0, 1] > 0.7  # within maps; measured 0.88-0.89


def test_deterministic_and_independent_of_other_pairs(reader, stored, oracle):
    sub = stored.iloc[[3, 40, 41, 200]].reset_index(drop=True)
    again = oracle_scores(reader, sub, seed=0)
    np.testing.assert_array_equal(oracle_scores(reader, sub, seed=0)["score"].to_numpy(), again["score"].to_numpy())
    # other pairs in the call change only TorchSaber's float32 batch rounding (measured <= 6e-8), never the draws
    np.testing.assert_allclose(
        again["score"].to_numpy(), oracle["score"].to_numpy()[[3, 40, 41, 200]], rtol=0, atol=1e-6
    )
    for i in range(len(sub)):  # alone, and with batch 1
        alone = oracle_scores(reader, sub.iloc[[i]], seed=0, batch=1)
        assert alone["score"].iloc[0] == pytest.approx(again["score"].iloc[i], abs=1e-6)
    other = oracle_scores(reader, sub, seed=1)
    assert not np.allclose(other["score"].to_numpy(), again["score"].to_numpy())


def test_unplayed_pairs_duplicates_and_progress(reader, stored):
    played = set(zip(stored["player_id"], stored["map_id"]))
    pid = reader.players["player_id"].iloc[0]
    mid = next(m for m in reader.maps["map_id"] if (pid, m) not in played)
    pairs = pd.DataFrame({"player_id": [pid, pid], "map_id": [mid, mid]})
    seen = []
    out = oracle_scores(reader, pairs, seed=0, progress=seen.append)
    assert sum(seen) == 2 and out["score"].iloc[0] == out["score"].iloc[1]
    assert len(oracle_scores(reader, pairs.iloc[:0], seed=0)) == 0


def test_unknown_ids_raise(reader, stored):
    pid, mid = stored["player_id"].iloc[0], stored["map_id"].iloc[0]
    with pytest.raises(WorldError, match="p99999"):
        oracle_scores(reader, pd.DataFrame({"player_id": ["p99999"], "map_id": [mid]}), seed=0)
    with pytest.raises(WorldError, match="m-nope"):
        oracle_scores(reader, pd.DataFrame({"player_id": [pid], "map_id": ["m-nope"]}), seed=0)
    with pytest.raises(TableError, match="map_id"):
        oracle_scores(reader, pd.DataFrame({"player_id": [pid]}), seed=0)
    with pytest.raises(WorldError, match="seed"):
        oracle_scores(reader, stored.iloc[:1], seed=-1)


def test_whole_blocks_scored_apart_keep_the_one_call_bits(reader, stored):
    """The executor's oracle shards are runs of whole blocks: scored in separate calls, in any order, they give
    the bits of one call (batch 2 here, so that maps span several blocks)."""
    from generator.world import oracle_blocks

    sub = stored.iloc[:40].reset_index(drop=True)
    plan = oracle_blocks(reader, sub, batch=2)
    assert len(plan) == len(sub.drop_duplicates(["player_id", "map_id"]))
    assert (plan.groupby("block")["map_id"].nunique() == 1).all() and plan.groupby("block").size().max() == 2
    whole = oracle_scores(reader, plan, seed=0, batch=2)["score"].to_numpy()
    cuts = np.r_[0, np.nonzero(np.diff(plan["block"].to_numpy()))[0] + 1, len(plan)]
    runs = [(cuts[i], cuts[i + 2 if i + 2 < len(cuts) else -1]) for i in range(0, len(cuts) - 1, 2)]
    parts = {a: oracle_scores(reader, plan.iloc[a:b], seed=0, batch=2)["score"].to_numpy() for a, b in runs[::-1]}
    np.testing.assert_array_equal(np.concatenate([parts[a] for a, _ in runs]), whole)
    assert len(oracle_blocks(reader, sub.iloc[:0])) == 0
