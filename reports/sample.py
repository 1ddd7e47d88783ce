"""A small made-up workspace in the formats the report reads, for tests, screenshots and demos.

Scores follow a simple latent model (player skill minus map difficulty through a logistic). The paper split
(``splits/paper/``) holds out players and maps; N is the held-out pairs on some held-out maps (several per
map, unlike the paper's one, so the fake fit has enough test pairs), R the held-out pairs on the others.
``synthetic/K.csv`` has the generator's column layout (``n_ref, n_traj, selection, exemplars, seed``): main
rows (own, best of 32, N_ref 5) and N_ref 0/1 over N ∪ R, N_traj 1/4/16 and argmax over N, one elite row per
N map. ``synthetic/oracle.csv`` replays the true player with fresh noise. Fake fit predictions get better
with more side information. It exercises every report section; it says nothing about psp's real accuracy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from generator.io import write_csv_atomic, write_json_atomic
from psp.splits import Split, write_split
from psp.workspace import Workspace

DIFFICULTIES = ["Easy", "Normal", "Hard", "Expert", "ExpertPlus"]
PERSONAL = {0: 0.0, 1: 0.5, 5: 0.8}  # how much of the player's skill K's rollouts carry, per N_ref
PAIR = ["player_id", "map_id"]


def _sigmoid(x):
    return 1 / (1 + np.exp(-x))


@dataclass
class _Sample:
    """The latent world every table is drawn from: players, maps, the played pairs and the one generator."""

    rng: np.random.Generator
    seed: int
    players: np.ndarray
    maps: np.ndarray
    skill: np.ndarray
    hard: np.ndarray
    pi: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    mj: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    human: pd.DataFrame | None = None


def write_sample_workspace(
    root: str | Path,
    seed: int = 0,
    n_players: int = 40,
    n_maps: int = 30,
    fit: bool = True,
    synthetic: bool = True,
    extras: bool = True,
    oracle: bool = True,
    embeds=(2, 4, 8, 16),
    seeds=(0, 1, 2),
) -> Path:
    """Write manifest, world tables, human scores, the paper split, (synthetic K and oracle scores) and
    (optionally) fit results under ``root``. ``extras=False`` writes K's main rows only, in 4 columns."""
    root = Path(root)
    ws = Workspace.at(root)  # the workspace's layout: psp.workspace, the one home of its paths
    w = _write_world(ws, seed, n_players, n_maps)
    _write_human(ws, w)
    in_block, is_n = _write_paper_split(ws, w)
    test = w.human.loc[is_n].reset_index(drop=True)
    syn: dict[str, pd.DataFrame] = {}
    if synthetic:
        syn["K"] = _write_k(ws, w, in_block, is_n, extras)
        if oracle:
            syn["oracle"] = _write_oracle(ws, w, in_block)
    if fit:
        _write_fit(ws, w, test, syn, embeds, seeds)
    return root


def _write_world(ws: Workspace, seed: int, n_players: int, n_maps: int) -> _Sample:
    """Draw players' skill and maps' hardness; write the manifest and the world tables."""
    rng = np.random.default_rng(seed)
    players = np.array([f"p{i:04d}" for i in range(n_players)])
    maps = np.array([f"m{j:04d}" for j in range(n_maps)])
    skill = rng.normal(0, 1, n_players)
    diff_idx = rng.integers(0, len(DIFFICULTIES), n_maps)
    hard = diff_idx * 0.5 + rng.normal(0, 0.3, n_maps) - 1.0
    write_json_atomic(
        ws.manifest,
        {"seed": seed, "scale": "sample", "kind": "reports.sample", "n_players": n_players, "n_maps": n_maps},
    )
    write_csv_atomic(ws.players_csv, pd.DataFrame({"player_id": players, "skill": skill}))
    write_csv_atomic(
        ws.maps_csv,
        pd.DataFrame(
            {
                "map_id": maps,
                "difficulty": [DIFFICULTIES[i] for i in diff_idx],
                "n_notes": rng.integers(100, 900, n_maps),
                "title": [f"Song <{j}> & co" for j in range(n_maps)],
            }
        ),
    )
    return _Sample(rng, seed, players, maps, skill, hard)


def _write_human(ws: Workspace, w: _Sample) -> None:
    """Choose the played pairs and write their human scores (with the pair's own luck) into ``w`` and disk."""
    played = w.rng.random((w.players.size, w.maps.size)) < 0.6
    w.pi, w.mj = np.nonzero(played)
    day = w.rng.normal(0, 0.25, w.pi.size)  # the pair's own luck: what no simulation can know
    truth = _sigmoid(1.2 + w.skill[w.pi] - w.hard[w.mj] + day)
    w.human = pd.DataFrame({"player_id": w.players[w.pi], "map_id": w.maps[w.mj], "score": truth, "source": "human"})
    write_csv_atomic(ws.human_csv, w.human)


def _write_paper_split(ws: Workspace, w: _Sample) -> tuple[np.ndarray, np.ndarray]:
    """Write the paper split (held-out players × held-out maps; N on some held-out maps, R on the others);
    return the held-out block's mask over the played pairs and N's."""
    n_players, n_maps = w.players.size, w.maps.size
    hold_p = w.rng.permutation(n_players)[: max(2, round(0.75 * n_players))]
    hold_m = w.rng.permutation(n_maps)[: max(2, round(0.75 * n_maps))]
    n_maps_n = hold_m[: max(1, round(2 / 3 * len(hold_m)))]
    in_block = np.isin(w.pi, hold_p) & np.isin(w.mj, hold_m)
    is_n, is_r = in_block & np.isin(w.mj, n_maps_n), in_block & ~np.isin(w.mj, n_maps_n)
    is_main = ~np.isin(w.pi, hold_p) & ~np.isin(w.mj, hold_m)
    cols = ["player_id", "map_id", "score"]
    split = Split(
        "paper",
        train=w.human.loc[is_r, cols].reset_index(drop=True),
        test=w.human.loc[is_n, cols].reset_index(drop=True),
        seed=w.seed,
        params={"kind": "reports.sample"},
        main=w.human.loc[is_main, cols].reset_index(drop=True),
        holdout_players=tuple(w.players[np.sort(hold_p)]),
        holdout_maps=tuple(w.maps[np.sort(hold_m)]),
    )
    write_split(split, ws.splits_dir / "paper")
    return in_block, is_n


def _k_rows(w: _Sample, mask, n_ref, n_traj=32, selection="best", exemplars="own", who=None) -> pd.DataFrame:
    """K rows for the pairs in ``mask`` at one generator setting (``who``: one player's skill stands in)."""
    p_idx, m_idx = w.pi[mask], w.mj[mask]
    s_eff = w.skill[p_idx] if who is None else np.full(p_idx.size, w.skill[who])
    share = PERSONAL[n_ref]
    lift = 0.06 * np.log2(n_traj) if selection == "best" else -0.05
    mean_skill = float(w.skill.mean())
    noise = w.rng.normal(0, 0.3, p_idx.size)
    logit = 1.2 + 0.1 + share * s_eff + (1 - share) * mean_skill - w.hard[m_idx] + lift + noise
    return pd.DataFrame(
        {
            "player_id": w.players[p_idx] if who is None else w.players[who],
            "map_id": w.maps[m_idx],
            "score": _sigmoid(logit),
            "source": "K",
            "n_ref": n_ref,
            "n_traj": n_traj,
            "selection": selection,
            "exemplars": exemplars,
            "seed": w.seed,
        }
    )


def _write_k(ws: Workspace, w: _Sample, in_block: np.ndarray, is_n: np.ndarray, extras: bool) -> pd.DataFrame:
    """Write synthetic K: the main rows, and with ``extras`` the N_ref, N_traj, argmax and elite variants."""
    parts = [_k_rows(w, in_block, 5)]
    if extras:
        parts += [_k_rows(w, in_block, n) for n in (0, 1)]
        parts += [_k_rows(w, is_n, 5, n_traj=n) for n in (1, 4, 16)]
        parts.append(_k_rows(w, is_n, 5, n_traj=1, selection="argmax"))
        elite = int(np.argmax(w.skill))
        first = np.zeros(w.pi.size, bool)
        first[[int(np.flatnonzero(is_n & (w.mj == m))[0]) for m in np.unique(w.mj[is_n])]] = True
        parts.append(_k_rows(w, first, 5, exemplars="elite", who=elite))
    k = pd.concat(parts, ignore_index=True)
    if not extras:
        k = k[["player_id", "map_id", "score", "source"]]
    write_csv_atomic(ws.synthetic_csv("K"), k)
    return k


def _write_oracle(ws: Workspace, w: _Sample, in_block: np.ndarray) -> pd.DataFrame:
    """Write oracle scores: the true player on the held-out block with fresh noise."""
    p_idx, m_idx = w.pi[in_block], w.mj[in_block]
    noise = w.rng.normal(0, 0.25, int(in_block.sum()))
    o = pd.DataFrame(
        {
            "player_id": w.players[p_idx],
            "map_id": w.maps[m_idx],
            "score": _sigmoid(1.2 + w.skill[p_idx] - w.hard[m_idx] + noise),
            "source": "oracle",
            "seed": w.seed,
        }
    )
    write_csv_atomic(ws.synthetic_csv("oracle"), o)
    return o


def _write_fit(ws: Workspace, w: _Sample, test: pd.DataFrame, syn: dict, embeds, seeds) -> None:
    """Write fake fit predictions (better with more side information) and their metrics."""
    rows = _fit_rows(w, test, syn, embeds, seeds)
    t = test["score"].to_numpy()
    parts = [
        pd.DataFrame(
            {
                "player_id": test["player_id"],
                "map_id": test["map_id"],
                "y_true": t,
                "y_pred": r["y_pred"],
                "model": r["model"],
                "seed": r["seed"],
                "embed": r["embed"],
            }
        )
        for r in rows
    ]
    pred = pd.concat(parts, ignore_index=True)
    write_csv_atomic(ws.fit_dir / "predictions.csv", pred)
    write_json_atomic(ws.fit_dir / "metrics.json", {"configs": _fit_configs(pred), "split": "sample"})


def _fit_rows(w: _Sample, test: pd.DataFrame, syn: dict, embeds, seeds) -> list[dict]:
    """One dict per (model, embed, seed): the baselines, player_sim per synthetic source, then the FMs."""
    t = test["score"].to_numpy()
    rows = [dict(model="mean", embed=np.nan, seed=0, y_pred=np.full(t.size, w.human["score"].mean()))]
    rows.append(dict(model="biases", embed=np.nan, seed=0, y_pred=t + w.rng.normal(0, 0.06, t.size)))
    for src in syn:
        ref = syn[src]
        if "n_ref" in ref:
            ref = ref[(ref["n_ref"] == 5) & (ref["n_traj"] == 32) & (ref["exemplars"] == "own")]
        mean = ref.groupby(PAIR, as_index=False)["score"].mean()
        sim = test.merge(mean, on=PAIR, how="left")["score_y"].to_numpy()
        rows.append(dict(model=f"player_sim:{src}", embed=np.nan, seed=0, y_pred=sim))
    for side, noise in (("none", 0.055), ("K", 0.045), ("oracle", 0.035)):
        if side != "none" and side not in syn:
            continue
        for k in embeds:
            for s in seeds:
                y_pred = t + w.rng.normal(0, noise + 0.004 * abs(np.log2(k) - 2), t.size)
                rows.append(dict(model=f"fm:{side}", embed=k, seed=s, y_pred=y_pred))
    return rows


def _fit_configs(pred: pd.DataFrame) -> dict:
    """metrics.json's configs: MSE, its standard error, r and n per model (``model@embed`` for FMs)."""
    configs = {}
    for (m, e), g in pred.groupby(["model", "embed"], dropna=False):
        sq = (g["y_pred"] - g["y_true"]) ** 2
        name = m if pd.isna(e) else f"{m}@{int(e)}"
        configs[name] = {
            "mse": float(sq.mean()),
            "mse_se": float(sq.std() / np.sqrt(len(sq))),
            "r": float(np.corrcoef(g["y_true"], g["y_pred"])[0, 1]) if g["y_pred"].std() > 0 else None,
            "n": int(len(g)),
            "fit_seconds": 0.1,
        }
    return configs
