"""Split protocols as values: the paper's (N, R, main) protocol and the standard random-pairs protocol.

``paper`` (Robo-Saber, Kim et al. 2026): drop the most-played maps (by unique players), hold out a fraction of
the remaining maps and of the players uniformly at random; the holdout block is held-out players × held-out
maps. **N** is a maximum one-to-one matching of held-out maps with held-out players who played them (so each
test map and each test player appears once), capped at ``n_size`` pairs; **R** is the holdout block's pairs
whose map is not in N (what a model may learn from, with synthetic rows for N and R). **main** is the
non-held-out players × non-held-out maps (for training the generator).

``pairs``: a random fraction of the human (player, map) pairs goes to test — the usual CF evaluation.

``maps``: a random fraction of the maps is held out whole (stratified by difficulty where known); every play on
them is a test pair — a leaderboard's question, the maps nobody has scored.

Every split is deterministic for a seed and is a frozen :class:`Split` value; :func:`write_split` /
:func:`read_split` store it under ``WS/splits/<name>/``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.sparse as sp
from scipy.sparse.csgraph import maximum_bipartite_matching

from generator.errors import TableError
from generator.io import write_csv_atomic, write_json_atomic
from psp.errors import TooFewToSplit
from psp.tables import HUMAN, ScoreTable

PAIR = ["player_id", "map_id"]
SPLIT_NOTES = {
    "paper": "paper protocol: train = R, test = N",
    "pairs": "random pairs",
    "maps": "held-out maps: every play on a held-out map is a test pair",
}


@dataclass(frozen=True)
class Split:
    """A split value. ``train``/``test`` are human rows (player_id, map_id, score).

    For ``paper``: train = R, test = N, ``main`` = the generator's training rows, and the ID tuples say which
    players/maps were held out or dropped. For ``pairs`` only train/test are set.
    """

    name: str
    train: pd.DataFrame
    test: pd.DataFrame
    seed: int
    params: dict = field(default_factory=dict)
    main: pd.DataFrame | None = None
    holdout_players: tuple = ()
    holdout_maps: tuple = ()
    dropped_maps: tuple = ()

    @property
    def holdout_pairs(self) -> pd.DataFrame:
        """All pairs a paper-protocol model is evaluated or trained on (N ∪ R) — those to simulate."""
        return pd.concat([self.test[PAIR], self.train[PAIR]], ignore_index=True)


def check_rng(rng) -> np.random.Generator:
    """The one RNG rule: None | int | Generator → Generator."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def _fraction(value: float, name: str) -> float:
    if not (0.0 <= float(value) < 1.0):
        raise TableError(f"expected a fraction in [0, 1), got {value!r}", field=name)
    return float(value)


def _human_frame(table: ScoreTable | pd.DataFrame) -> pd.DataFrame:
    frame = table.frame if isinstance(table, ScoreTable) else table
    if "source" in frame.columns:
        frame = frame[frame["source"] == HUMAN]
    return frame[PAIR + ["score"]].reset_index(drop=True)


def max_matching(pairs: pd.DataFrame) -> pd.DataFrame:
    """A maximum one-to-one matching of maps with players over the given (player, map) edges.

    Uses Hopcroft–Karp (``scipy.sparse.csgraph.maximum_bipartite_matching``); deterministic because IDs are
    sorted before the graph is built. Returns the matched pairs sorted by map_id.
    """
    if len(pairs) == 0:
        return pairs[PAIR].iloc[:0].copy()
    maps, mi = np.unique(pairs["map_id"].to_numpy(str), return_inverse=True)
    players, pi = np.unique(pairs["player_id"].to_numpy(str), return_inverse=True)
    graph = sp.csr_matrix((np.ones(len(pairs), dtype=np.int8), (mi, pi)), shape=(len(maps), len(players)))
    match = maximum_bipartite_matching(graph, perm_type="column")  # for each map: matched player or -1
    ok = match >= 0
    return pd.DataFrame({"player_id": players[match[ok]], "map_id": maps[ok]})


def paper_split(
    table: ScoreTable | pd.DataFrame,
    seed: int = 0,
    drop_top: float = 0.01,
    holdout_maps: float = 0.1,
    holdout_players: float = 0.1,
    n_size: int = 1000,
    max_n_share: float = 0.7,
) -> Split:
    """The paper's protocol (see module docstring). Fractions are options; ``n_size`` caps |N|.

    ``max_n_share`` also caps |N| at that share of the matched maps, so that R keeps human rows on other
    held-out maps (with few held-out maps a maximum matching covers them all and R would be empty). At the
    paper's scale (thousands of held-out maps) ``n_size`` binds; ``max_n_share=1`` is the paper's rule exactly.
    """
    drop_top = _fraction(drop_top, "drop_top")
    holdout_maps = _fraction(holdout_maps, "holdout_maps")
    holdout_players = _fraction(holdout_players, "holdout_players")
    if int(n_size) < 1:
        raise TableError(f"expected n_size >= 1, got {n_size}", field="n_size")
    rng = check_rng(seed)
    human = _human_frame(table)
    if len(human) == 0:
        raise TableError("no human rows to split", field="source")
    popularity = human.groupby("map_id")["player_id"].nunique()
    order = sorted(popularity.index, key=lambda m: (-popularity[m], m))
    n_drop = int(np.floor(drop_top * len(order)))
    dropped = tuple(sorted(order[:n_drop]))
    maps = np.array(sorted(order[n_drop:]))
    players = np.array(sorted(human["player_id"].unique()))
    n_hm = max(1, int(round(holdout_maps * len(maps)))) if holdout_maps > 0 else 0
    n_hp = max(1, int(round(holdout_players * len(players)))) if holdout_players > 0 else 0
    h_maps = np.sort(rng.choice(maps, size=n_hm, replace=False)) if n_hm else maps[:0]
    h_players = np.sort(rng.choice(players, size=n_hp, replace=False)) if n_hp else players[:0]
    in_hm, in_hp = human["map_id"].isin(h_maps), human["player_id"].isin(h_players)
    block = human[in_hm & in_hp]
    matched = max_matching(block)
    if not (0 < max_n_share <= 1):
        raise TableError(f"expected max_n_share in (0, 1], got {max_n_share!r}", field="max_n_share")
    cap = min(int(n_size), max(1, int(np.floor(max_n_share * len(matched)))))
    if len(matched) > cap:  # deterministic cap: a seeded random subset of the matching
        keep = np.sort(rng.choice(len(matched), size=cap, replace=False))
        matched = matched.iloc[keep]
    n = block.merge(matched, on=PAIR, how="inner").sort_values(PAIR).reset_index(drop=True)
    r = block[~block["map_id"].isin(n["map_id"])].sort_values(PAIR).reset_index(drop=True)
    if len(n) == 0:
        raise TooFewToSplit(
            f"{len(human)} human plays ({len(players)} players, {len(maps)} maps) are too few to "
            f"split: the {n_hp} held-out player(s) have no plays on the {n_hm} held-out map(s), so N "
            f"(the pairs to predict) is empty",
            field="player_id",
            hint="add more plays (the paper protocol needs held-out players who played held-out "
            "maps), raise --holdout-maps/--holdout-players, or use --split pairs",
        )
    main = human[~in_hm & ~in_hp & ~human["map_id"].isin(dropped)].sort_values(PAIR).reset_index(drop=True)
    params = dict(
        drop_top=drop_top,
        holdout_maps=holdout_maps,
        holdout_players=holdout_players,
        n_size=int(n_size),
        max_n_share=float(max_n_share),
        n_matched=len(matched),
    )
    return Split(
        "paper",
        train=r,
        test=n,
        seed=int(seed),
        params=params,
        main=main,
        holdout_players=tuple(h_players),
        holdout_maps=tuple(h_maps),
        dropped_maps=dropped,
    )


def pairs_split(table: ScoreTable | pd.DataFrame, test_fraction: float = 0.1, seed: int = 0) -> Split:
    """Hold out a random ``test_fraction`` of the human (player, map) pairs; the rest is train."""
    test_fraction = _fraction(test_fraction, "test_fraction")
    human = _human_frame(table).sort_values(PAIR).reset_index(drop=True)
    if len(human) < 2:
        raise TableError(f"need at least 2 human rows to split, got {len(human)}", field="source")
    rng = check_rng(seed)
    n_test = max(1, int(round(test_fraction * len(human))))
    test_idx = np.zeros(len(human), bool)
    test_idx[rng.choice(len(human), size=n_test, replace=False)] = True
    return Split(
        "pairs",
        train=human[~test_idx].reset_index(drop=True),
        test=human[test_idx].reset_index(drop=True),
        seed=int(seed),
        params=dict(test_fraction=test_fraction),
    )


def _map_strata(table: ScoreTable | pd.DataFrame, strata) -> tuple[pd.Series | None, str | None]:
    """map_id → stratum: ``strata`` as given (a mapping or Series), else the table's ``difficulty`` column."""
    if strata is not None:
        if isinstance(strata, pd.Series):
            return strata.astype(str), str(strata.name) if strata.name else "given strata"
        return pd.Series(dict(strata)).astype(str), "given strata"
    frame = table.frame if isinstance(table, ScoreTable) else table
    if "difficulty" in frame.columns:
        return frame.groupby("map_id")["difficulty"].first().astype(str), "difficulty"
    return None, None


def _allocate(sizes: pd.Series, n_test: int) -> pd.Series:
    """Test maps per stratum: proportional to its size, rounded by largest remainder (ties by stratum name) so
    the counts add up to ``n_test``."""
    want = sizes / sizes.sum() * n_test
    base = np.floor(want).astype(int)
    order = sorted(sizes.index, key=lambda k: (-(want[k] - base[k]), str(k)))
    for k in order[: n_test - int(base.sum())]:
        base[k] += 1
    return base


def maps_split(table: ScoreTable | pd.DataFrame, test_fraction: float = 0.2, seed: int = 0, strata=None) -> Split:
    """Hold out whole maps: a seeded ``test_fraction`` of the maps (rounded, at least 1, never all), every human
    play on them a test pair; the rest is train. The question a leaderboard asks: how well is a map nobody has
    scored predicted?

    Stratified when map strata are known — ``strata`` (map_id → label), else the table's ``difficulty`` column:
    each stratum gives its proportional share of test maps (largest remainder), so held-out maps have the
    difficulty mix of the table; ``params['stratified_by']`` says which (None: a plain random draw)."""
    test_fraction = _fraction(test_fraction, "test_fraction")
    if test_fraction <= 0:
        raise TableError(f"expected a test fraction in (0, 1), got {test_fraction!r}", field="test_fraction")
    human = _human_frame(table).sort_values(PAIR).reset_index(drop=True)
    maps = np.array(sorted(human["map_id"].unique()))
    if len(maps) < 2:
        raise TooFewToSplit(f"need at least 2 maps with human rows to hold maps out, got {len(maps)}", field="map_id")
    n_test = min(len(maps) - 1, max(1, int(round(test_fraction * len(maps)))))
    rng = check_rng(seed)
    by, how = _map_strata(table, strata)
    if by is None:
        held = rng.choice(maps, size=n_test, replace=False)
        per = {}
    else:
        missing = [m for m in maps if m not in by.index]
        if missing:
            raise TableError(f"map {missing[0]!r} has no stratum ({how})", field="map_id")
        label = by.reindex(maps)
        counts = _allocate(label.value_counts().sort_index(), n_test)
        held = np.concatenate(
            [
                rng.choice(np.sort(label.index[label == k].to_numpy()), size=int(c), replace=False)
                for k, c in counts.items()
            ]
        )
        per = {str(k): int(c) for k, c in counts.items()}
    held = np.sort(held)
    is_test = human["map_id"].isin(held).to_numpy()
    train, test = human[~is_test].reset_index(drop=True), human[is_test].reset_index(drop=True)
    params = dict(
        test_fraction=test_fraction,
        n_maps=int(len(maps)),
        n_test_maps=int(len(held)),
        stratified_by=how,
        test_maps_per_stratum=per,
        n_test_players_unseen=int(len(set(test["player_id"]) - set(train["player_id"]))),
    )
    return Split("maps", train=train, test=test, seed=int(seed), params=params, holdout_maps=tuple(held))


def check_r(split: Split) -> Split:
    """Raise a clear TableError when a paper split leaves R empty (nothing human to learn from)."""
    if split.name == "paper" and len(split.train) == 0:
        raise TableError(
            f"R is empty: the {len(split.test)} held-out map(s) with human rows all went to N, so "
            f"no human row is left to learn from (too few plays to split this way)",
            field="player_id",
            hint="use a larger table, larger --holdout-maps/--holdout-players, a smaller "
            "--n-size / --max-n-share, or --split pairs",
        )
    return split


def split_fingerprint(split: Split) -> str:
    """A short hash of what a split holds out (held-out players and maps, dropped maps, main rows).

    A player model trained on one split must not be used with another: its training rows could be the other
    split's test rows. The hash changes whenever any of those sets does.
    """
    import hashlib

    h = hashlib.sha256()
    for part in (split.name, split.holdout_players, split.holdout_maps, split.dropped_maps):
        h.update(json.dumps(list(part) if isinstance(part, tuple) else part).encode())
    if split.main is not None:
        pairs = split.main[PAIR].astype(str).sort_values(PAIR)
        h.update(pd.util.hash_pandas_object(pairs, index=False).to_numpy().tobytes())
    return h.hexdigest()[:16]


def write_split(split: Split, directory: str | Path) -> Path:
    """Write ``train.csv`` (R), ``test.csv`` (N), ``main.csv`` and ``split.json`` under ``directory`` atomically."""
    directory = Path(directory)
    write_csv_atomic(directory / "train.csv", split.train)
    write_csv_atomic(directory / "test.csv", split.test)
    if split.main is not None:
        write_csv_atomic(directory / "main.csv", split.main)
    meta = dict(
        name=split.name,
        seed=split.seed,
        params=split.params,
        n_train=len(split.train),
        n_test=len(split.test),
        holdout_players=list(split.holdout_players),
        holdout_maps=list(split.holdout_maps),
        dropped_maps=list(split.dropped_maps),
        files=dict(train="train.csv", test="test.csv", main="main.csv" if split.main is not None else None),
        note=SPLIT_NOTES.get(split.name, split.name),
    )
    write_json_atomic(directory / "split.json", meta)  # written last: its presence marks a complete split
    return directory


def read_split(directory: str | Path) -> Split:
    """Read a split written by :func:`write_split`."""
    directory = Path(directory)
    meta_path = directory / "split.json"
    if not meta_path.exists():
        raise TableError("missing split.json", file=meta_path)
    meta = json.loads(meta_path.read_text())
    dt = {"player_id": str, "map_id": str}
    main = pd.read_csv(directory / "main.csv", dtype=dt) if meta["files"].get("main") else None
    return Split(
        meta["name"],
        train=pd.read_csv(directory / "train.csv", dtype=dt),
        test=pd.read_csv(directory / "test.csv", dtype=dt),
        seed=meta["seed"],
        params=meta["params"],
        main=main,
        holdout_players=tuple(meta["holdout_players"]),
        holdout_maps=tuple(meta["holdout_maps"]),
        dropped_maps=tuple(meta["dropped_maps"]),
    )
