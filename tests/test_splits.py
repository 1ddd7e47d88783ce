"""Split protocols: the paper's N/R/main structure, determinism, and the pairs protocol."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from generator.errors import TableError
from psp.splits import check_r, maps_split, max_matching, pairs_split, paper_split, read_split, write_split
from psp.tables import planted_tables


@pytest.fixture(scope="module")
def human():
    return planted_tables(n_players=200, n_maps=120, density=0.4, seed=1)[0]


def test_paper_split_structure(human):
    s = paper_split(human, seed=0, drop_top=0.05, holdout_maps=0.2, holdout_players=0.2)
    hp, hm = set(s.holdout_players), set(s.holdout_maps)
    assert len(hp) == 40 and len(hm) == round(0.2 * (120 - 6)) and len(s.dropped_maps) == 6
    # the dropped maps are the most played by unique players
    pop = human.frame.groupby("map_id")["player_id"].nunique()
    assert pop[list(s.dropped_maps)].min() >= pop.drop(list(s.dropped_maps)).max()
    assert not hm & set(s.dropped_maps)
    n, r = s.test, s.train
    # N: one-to-one, inside the holdout block, a real human row each
    assert n["map_id"].is_unique and n["player_id"].is_unique
    assert set(n["player_id"]) <= hp and set(n["map_id"]) <= hm
    # R: holdout pairs on maps not in N; together with N they are the whole block
    assert set(r["player_id"]) <= hp and set(r["map_id"]) <= hm
    assert not set(r["map_id"]) & set(n["map_id"])
    f = human.frame
    block = f[f.player_id.isin(hp) & f.map_id.isin(hm)]
    assert len(r) + len(block[block.map_id.isin(n.map_id)]) == len(block)
    # main: neither held-out players nor held-out or dropped maps
    assert not set(s.main["player_id"]) & hp
    assert not set(s.main["map_id"]) & (hm | set(s.dropped_maps))
    assert len(s.main) == len(f[~f.player_id.isin(hp) & ~f.map_id.isin(hm | set(s.dropped_maps))])


def test_matching_is_maximum_and_capped(human):
    s = paper_split(human, seed=0, holdout_maps=0.3, holdout_players=0.3, max_n_share=1.0)
    # dense block (40 % density, 60 players, 36 maps): a perfect matching of maps exists
    assert len(s.test) == len(s.holdout_maps)
    capped = paper_split(human, seed=0, holdout_maps=0.3, holdout_players=0.3, n_size=5)
    assert len(capped.test) == 5 and capped.params["n_size"] == 5


def test_max_matching_on_a_small_graph():
    # a greedy matcher taking p1-m1 first would only match 1 map; the maximum is 2
    edges = pd.DataFrame({"player_id": ["p1", "p1", "p2"], "map_id": ["m1", "m2", "m1"]})
    m = max_matching(edges)
    assert len(m) == 2 and set(zip(m.player_id, m.map_id)) == {("p2", "m1"), ("p1", "m2")}


def test_paper_split_deterministic_and_seed_dependent(human):
    a, b = paper_split(human, seed=3), paper_split(human, seed=3)
    pd.testing.assert_frame_equal(a.test, b.test)
    assert a.holdout_maps == b.holdout_maps
    assert paper_split(human, seed=4).holdout_maps != a.holdout_maps


def test_pairs_split(human):
    s = pairs_split(human, test_fraction=0.1, seed=0)
    assert len(s.test) == round(0.1 * len(human))
    assert len(s.train) + len(s.test) == len(human)
    key = lambda d: set(zip(d.player_id, d.map_id))  # noqa: E731
    assert not key(s.train) & key(s.test)
    pd.testing.assert_frame_equal(s.test, pairs_split(human, test_fraction=0.1, seed=0).test)


def test_write_read_round_trip(tmp_path, human):
    s = paper_split(human, seed=0)
    write_split(s, tmp_path / "paper")
    t = read_split(tmp_path / "paper")
    pd.testing.assert_frame_equal(s.test, t.test)
    assert t.holdout_players == s.holdout_players and t.params == s.params


def test_bad_fractions_raise(human):
    with pytest.raises(TableError, match="fraction"):
        pairs_split(human, test_fraction=1.5)
    with pytest.raises(TableError, match="n_size"):
        paper_split(human, n_size=0)


def test_empty_r_is_a_clear_error():
    # 4 players x 4 maps, every pair played: with 1 held-out map it goes to N and R has nothing
    f = pd.DataFrame(
        {
            "player_id": [f"p{i}" for i in range(4) for _ in range(4)],
            "map_id": [f"m{j}" for _ in range(4) for j in range(4)],
            "score": 0.5,
            "source": "human",
        }
    )
    split = paper_split(f, seed=0, holdout_maps=0.25, holdout_players=0.5)
    assert len(split.test) == 1 and len(split.train) == 0
    with pytest.raises(TableError, match="R is empty"):
        check_r(split)


def test_too_few_plays_to_split_says_so():
    """A workspace of a few ingested replays (4 plays by 2 players) cannot make N: the error says why and what
    to do instead, and the pairs split still works on it."""
    rows = pd.DataFrame(
        {
            "player_id": ["a", "a", "a", "c"],
            "map_id": ["m1", "m2", "m3", "m4"],
            "score": [1.0, 0.99, 1.0, 0.98],
            "source": "human",
        }
    )
    said = set()
    for seed in range(8):  # whichever player and map are held out, the paper split refuses
        with pytest.raises(TableError, match="too few") as err:
            check_r(paper_split(rows, seed=seed))
        assert "--split pairs" in err.value.hint
        said.add("N" if "4 human plays (2 players, 4 maps) are too few to split" in str(err.value) else "R")
    assert "N" in said
    assert len(pairs_split(rows, seed=0).test) == 1


# ---------------------------------------------------------------- held-out maps (issue 24)


def _board(n_maps=40, per_map=6, seed=0):
    """A table of n_maps maps (difficulty cycling Easy..ExpertPlus), ``per_map`` plays each by random players."""
    rng = np.random.default_rng(seed)
    diffs = ["Easy", "Normal", "Hard", "Expert", "ExpertPlus"]
    rows = [
        {
            "player_id": f"p{rng.integers(30):02d}",
            "map_id": f"m{j:03d}",
            "score": float(rng.random()),
            "source": "human",
            "difficulty": diffs[j % 5],
        }
        for j in range(n_maps)
        for _ in range(per_map)
    ]
    return pd.DataFrame(rows).drop_duplicates(["player_id", "map_id"]).reset_index(drop=True)


def test_maps_split_holds_out_whole_maps(tmp_path):
    board = _board()
    s = maps_split(board, test_fraction=0.2, seed=3)
    held = set(s.holdout_maps)
    assert len(held) == 8 and s.params["n_test_maps"] == 8 and s.params["stratified_by"] == "difficulty"
    assert not held & set(s.train["map_id"])  # no held-out map in train
    assert set(s.test["map_id"]) == held  # every held-out map is tested ...
    assert len(s.test) == board["map_id"].isin(held).sum()  # ... with every play on it
    assert len(s.train) + len(s.test) == len(board)
    # stratified: 40 maps, 8 of each difficulty; 20 % is 1.6 a difficulty, 8 in all -> 1 or 2 each
    per = s.params["test_maps_per_stratum"]
    assert sum(per.values()) == 8 and all(c in (1, 2) for c in per.values())
    got = read_split(write_split(s, tmp_path / "maps"))
    assert got.name == "maps" and got.holdout_maps == s.holdout_maps
    pd.testing.assert_frame_equal(got.test, s.test)


def test_maps_split_is_seeded_and_fraction_respected():
    board = _board(n_maps=50).drop(columns="difficulty")
    a, b, c = (maps_split(board, 0.3, seed=k) for k in (1, 1, 2))
    assert a.holdout_maps == b.holdout_maps and a.holdout_maps != c.holdout_maps
    assert len(a.holdout_maps) == 15 and a.params["stratified_by"] is None
    assert len(maps_split(board, 0.01, seed=0).holdout_maps) == 1  # at least one map
    assert len(maps_split(board.head(12), 0.99, seed=0).holdout_maps) == board.head(12)["map_id"].nunique() - 1


def test_maps_split_strata_given_and_errors():
    board = _board(n_maps=10).drop(columns="difficulty")
    strata = pd.Series({f"m{j:03d}": ("hard" if j < 8 else "easy") for j in range(10)}, name="difficulty")
    s = maps_split(board, 0.5, seed=0, strata=strata)
    assert s.params["test_maps_per_stratum"] == {"easy": 1, "hard": 4} and s.params["stratified_by"] == "difficulty"
    with pytest.raises(TableError, match="no stratum"):
        maps_split(board, 0.5, seed=0, strata=strata.drop("m009"))
    with pytest.raises(TableError, match="fraction"):
        maps_split(board, 0.0)
    with pytest.raises(TableError, match="at least 2 maps"):
        maps_split(board[board.map_id == "m000"], 0.5)
