"""Population agents: a fixed panel of players spanning the population's skill, played on every grid map.

The paper simulates only each pair's own player: one synthetic row per new map. A **panel** of A agents gives
a new map rows from players across the whole skill range, so its embedding no longer hangs on one simulated
play — and a new map can be predicted for every player without simulating that player at all (the
**agents-only** configuration of ``psp fit``).

The panel is drawn from the paper split's ``main`` players (the population the player model trained on; never
a held-out player, so an agent is never a test pair's own player) with at least ``MIN_PLAYS`` plays there:
sorted by their mean human score on ``main``, cut into A strata of equal size, one player drawn per stratum
with ``default_rng([seed, AGENT_STREAM])``. Deterministic for (split, A, seed); recorded in the generate
run's JSON (``WS/synthetic/<source>.json``, key ``agents``).

Agent rows are synthetic rows flagged ``exemplars = "agent"`` (the agent plays with its own exemplars), so
:func:`psp.tables.select_synthetic` keeps the paper's rows unchanged and agent rows are read with
``exemplars="agent"``.

The **expert panel** is the paper's plan for P rows: a few reference players drawn (seeded) from the experts —
the top ``EXPERT_SHARE`` of main players by mean score among those with at least ``MIN_PLAYS`` plays — who
play every map of N ∪ R (``psp generate --synthetic K --experts 3``; their rollouts are what
``--synthetic P --from K`` tracks). Their rows are flagged ``exemplars = "expert"``. Agents and experts are
both panels of main players on the grid's maps: :func:`agent_training_rows` is the one rule for how such rows
enter a fit (on the maps of N ∪ R, never a test pair itself).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from generator.errors import TableError
from psp.tables import load_synthetic

AGENT = "agent"  # the exemplars flag of agent rows
AGENT_STREAM = 31  # random stream of the panel draw (grid's exemplars use 16, the oracle 20)
MIN_PLAYS = 6  # a player's skill is a mean over at least this many plays (as grid.elite_players)
EXPERT = "expert"  # the exemplars flag of expert reference players' rows (the paper's P plan)
EXPERT_STREAM = 12  # random stream of the expert panel draw
EXPERT_SHARE = 0.05  # experts: the top 5 % by mean main score, the rule of the rollouts' elite players
REFERENCE_PLAYERS = 3  # the paper's P rows: 3 randomly chosen expert reference players


def agent_panel(split, n_agents: int, seed: int, top: int = 0) -> pd.DataFrame:
    """The panel of ``n_agents`` main players (``player_id, skill, stratum``), weakest stratum first.

    ``top`` > 0 gives the panel the population's top: its last ``top`` strata are the ``top`` strongest eligible
    players by mean main score, one each, and the other ``n_agents - top`` strata split the rest as above. A
    stratum of equal size holds 1/A of the population, so without it the strongest agent is a draw from the top
    1/A, which a leaderboard's top 10 of thousands of players sit far above. ``top = 0`` draws the same panel as
    ever. Raises TableError when fewer eligible players exist than agents were asked for.
    """
    n_agents, top = int(n_agents), int(top)
    if n_agents < 0:
        raise TableError(f"expected --agents-per-map >= 0, got {n_agents}", field="--agents-per-map")
    if not 0 <= top <= n_agents:
        raise TableError(f"expected 0 <= top agents <= {n_agents} agents, got {top}", field="--top-agents")
    if n_agents == 0:
        return pd.DataFrame(
            {"player_id": pd.Series(dtype=str), "skill": pd.Series(dtype=float), "stratum": pd.Series(dtype=int)}
        )
    stats = _eligible(split)
    if len(stats) < n_agents:
        raise TableError(
            f"{n_agents} agents asked for, but only {len(stats)} players have {MIN_PLAYS} or more "
            f"plays in the split's main rows",
            field="--agents-per-map",
        )
    rng = np.random.default_rng([int(seed), AGENT_STREAM])
    rest = np.arange(len(stats) - top)
    strata = np.array_split(rest, n_agents - top) if n_agents > top else []
    picks = [int(stratum[rng.integers(len(stratum))]) for stratum in strata]
    picks += list(range(len(stats) - top, len(stats)))
    return pd.DataFrame(
        {
            "player_id": [str(stats.index[i]) for i in picks],
            "skill": [float(stats["mean"].iloc[i]) for i in picks],
            "stratum": np.arange(n_agents),
        }
    )


def _eligible(split) -> pd.DataFrame:
    """Main players with at least MIN_PLAYS plays (``count, mean`` by player_id), weakest mean score first."""
    main = split.main if split.main is not None else split.train
    stats = main.groupby(main["player_id"].astype(str))["score"].agg(["count", "mean"])
    return stats[stats["count"] >= MIN_PLAYS].sort_values(["mean"], kind="stable")


def expert_players(main: pd.DataFrame) -> np.ndarray:
    """Players in the top EXPERT_SHARE by mean score among those with ≥ MIN_PLAYS rows of ``main``, sorted."""
    g = main.groupby(main["player_id"].astype(str))["score"].agg(["mean", "count"])
    g = g[g["count"] >= MIN_PLAYS]
    if not len(g):
        raise TableError(f"no player has {MIN_PLAYS} or more plays in the split's main rows", field="player_id")
    cut = g["mean"].quantile(1.0 - EXPERT_SHARE)
    return np.sort(g.index[g["mean"] >= cut].astype(str).to_numpy())


def expert_panel(split, n_experts: int, seed: int) -> pd.DataFrame:
    """``n_experts`` expert reference players (``player_id, skill``: their mean main score), drawn without
    replacement with ``default_rng([seed, EXPERT_STREAM])``, sorted by player_id. Deterministic for (split,
    n, seed); main players only, so never a held-out player. Raises TableError when fewer experts exist."""
    n_experts = int(n_experts)
    if n_experts < 1:
        raise TableError(f"expected --experts >= 1, got {n_experts}", field="--experts")
    main = split.main if split.main is not None else split.train
    experts = expert_players(main)
    if len(experts) < n_experts:
        raise TableError(
            f"{n_experts} expert reference players asked for, but only {len(experts)} players are "
            f"experts (top {EXPERT_SHARE:.0%} by mean score with {MIN_PLAYS}+ main plays)",
            field="--experts",
        )
    rng = np.random.default_rng([int(seed), EXPERT_STREAM])
    picks = sorted(str(p) for p in rng.choice(experts, n_experts, replace=False))
    skill = main.groupby(main["player_id"].astype(str))["score"].mean()
    return pd.DataFrame({"player_id": picks, "skill": [float(skill[p]) for p in picks]})


def agent_pairs(panel: pd.DataFrame, maps) -> pd.DataFrame:
    """Every agent of ``panel`` on every map of ``maps`` (``player_id, map_id``), map by map."""
    maps = sorted({str(m) for m in maps})
    return pd.DataFrame(
        {
            "map_id": np.repeat(maps, len(panel)),
            "player_id": np.tile(panel["player_id"].astype(str).to_numpy(), len(maps)),
        }
    )[["player_id", "map_id"]]


def grid_maps(split, grid: tuple[str, ...]) -> list[str]:
    """The maps of the grid's parts (N: the test maps, R: the train maps), sorted."""
    parts = {"N": split.test, "R": split.train}
    return sorted({str(m) for g in grid if g in parts for m in parts[g]["map_id"]})


def panel_record(panel: pd.DataFrame, seed: int, top: int = 0) -> dict:
    """What a run's JSON keeps about its panel (``top``: its top agents, recorded when there are any)."""
    return {
        "n": int(len(panel)),
        "seed": int(seed),
        "min_plays": MIN_PLAYS,
        **({"top": int(top)} if top else {}),
        "players": panel["player_id"].astype(str).tolist(),
        "skill": [round(float(s), 6) for s in panel["skill"]],
    }


def agent_training_rows(split, agents: pd.DataFrame | None, sources: tuple[str, ...]) -> pd.DataFrame:
    """A panel's rows of ``sources`` on the maps of N ∪ R, never on a test pair itself (a panel player is not
    the pair's own player). ``agents``: selected rows of a panel — population agents, or the expert reference
    players of the paper's P plan (player_id, map_id, score, source)."""
    cols = ["player_id", "map_id", "score", "source"]
    if agents is None or not len(agents):
        return pd.DataFrame(columns=cols)
    rows = agents[agents["source"].isin(sources)]
    maps = set(split.test["map_id"].astype(str)) | set(split.train["map_id"].astype(str))
    rows = rows[rows["map_id"].astype(str).isin(maps)]
    test = pd.MultiIndex.from_frame(split.test[["player_id", "map_id"]].astype(str))
    own = pd.MultiIndex.from_frame(rows[["player_id", "map_id"]].astype(str)).isin(test)
    return rows[~own][cols].reset_index(drop=True)


def panel_players(meta_path) -> list[str] | None:
    """The players of the panel recorded in a synthetic table's JSON (None when none is recorded)."""
    import json
    from pathlib import Path

    meta_path = Path(meta_path)
    if not meta_path.exists():
        return None
    try:
        rec = json.loads(meta_path.read_text()).get("agents")
    except json.JSONDecodeError as exc:
        raise TableError(f"not valid JSON ({exc.msg})", file=meta_path) from None
    return None if rec is None else [str(p) for p in rec.get("players", [])]


def load_agent_rows(path, source: str, n_ref: int, meta_path=None, selection: str | None = None) -> pd.DataFrame | None:
    """The selected agent rows of ``WS/synthetic/<source>.csv`` (the panel recorded in ``meta_path``, when
    given; ``selection`` as psp.tables.select_synthetic), or None when the table has none."""
    from pathlib import Path

    path = Path(path)
    if not path.exists():
        return None
    head = pd.read_csv(path, nrows=0).columns
    if "exemplars" not in head:
        return None
    flags = pd.read_csv(path, usecols=["exemplars"], dtype=str)["exemplars"]
    if not (flags == AGENT).any():
        return None
    rows = load_synthetic(path, source, n_ref=n_ref, exemplars=AGENT, selection=selection).frame
    players = panel_players(meta_path) if meta_path is not None else None
    if players is not None:
        rows = rows[rows["player_id"].astype(str).isin(players)]
    return rows.reset_index(drop=True)
