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

from pathlib import Path

import numpy as np
import pandas as pd

from generator.io import write_csv_atomic, write_json_atomic
from psp.splits import Split, write_split

DIFFICULTIES = ["Easy", "Normal", "Hard", "Expert", "ExpertPlus"]
PERSONAL = {0: 0.0, 1: 0.5, 5: 0.8}  # how much of the player's skill K's rollouts carry, per N_ref
PAIR = ["player_id", "map_id"]


def _sigmoid(x):
    return 1 / (1 + np.exp(-x))


def write_sample_workspace(root: str | Path, seed: int = 0, n_players: int = 40, n_maps: int = 30,
                           fit: bool = True, synthetic: bool = True, extras: bool = True, oracle: bool = True,
                           embeds=(2, 4, 8, 16), seeds=(0, 1, 2)) -> Path:
    """Write manifest, world tables, human scores, the paper split, (synthetic K and oracle scores) and
    (optionally) fit results under ``root``. ``extras=False`` writes K's main rows only, in 4 columns."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    players = np.array([f"p{i:04d}" for i in range(n_players)])
    maps = np.array([f"m{j:04d}" for j in range(n_maps)])
    skill = rng.normal(0, 1, n_players)
    diff_idx = rng.integers(0, len(DIFFICULTIES), n_maps)
    hard = diff_idx * 0.5 + rng.normal(0, 0.3, n_maps) - 1.0
    write_json_atomic(root / "manifest.json", {"seed": seed, "scale": "sample", "kind": "reports.sample",
                                               "n_players": n_players, "n_maps": n_maps})
    write_csv_atomic(root / "world" / "players.csv", pd.DataFrame({"player_id": players, "skill": skill}))
    write_csv_atomic(root / "world" / "maps.csv", pd.DataFrame({
        "map_id": maps, "difficulty": [DIFFICULTIES[i] for i in diff_idx], "n_notes": rng.integers(100, 900, n_maps),
        "title": [f"Song <{j}> & co" for j in range(n_maps)]}))
    played = rng.random((n_players, n_maps)) < 0.6
    pi, mj = np.nonzero(played)
    day = rng.normal(0, 0.25, pi.size)  # the pair's own luck: what no simulation can know
    truth = _sigmoid(1.2 + skill[pi] - hard[mj] + day)
    human = pd.DataFrame({"player_id": players[pi], "map_id": maps[mj], "score": truth, "source": "human"})
    write_csv_atomic(root / "scores" / "human.csv", human)
    # the paper split: held-out players × held-out maps; N on some held-out maps, R on the others
    hold_p = rng.permutation(n_players)[: max(2, round(0.75 * n_players))]
    hold_m = rng.permutation(n_maps)[: max(2, round(0.75 * n_maps))]
    n_maps_n = hold_m[: max(1, round(2 / 3 * len(hold_m)))]
    in_block = np.isin(pi, hold_p) & np.isin(mj, hold_m)
    is_n, is_r = in_block & np.isin(mj, n_maps_n), in_block & ~np.isin(mj, n_maps_n)
    is_main = ~np.isin(pi, hold_p) & ~np.isin(mj, hold_m)
    cols = ["player_id", "map_id", "score"]
    split = Split("paper", train=human.loc[is_r, cols].reset_index(drop=True),
                  test=human.loc[is_n, cols].reset_index(drop=True), seed=seed, params={"kind": "reports.sample"},
                  main=human.loc[is_main, cols].reset_index(drop=True),
                  holdout_players=tuple(players[np.sort(hold_p)]), holdout_maps=tuple(maps[np.sort(hold_m)]))
    write_split(split, root / "splits" / "paper")
    test = human.loc[is_n].reset_index(drop=True)
    syn: dict[str, pd.DataFrame] = {}
    if synthetic:
        mean_skill = float(skill.mean())

        def k_rows(mask, n_ref, n_traj=32, selection="best", exemplars="own", who=None):
            p_idx, m_idx = pi[mask], mj[mask]
            s_eff = skill[p_idx] if who is None else np.full(p_idx.size, skill[who])
            w = PERSONAL[n_ref]
            lift = 0.06 * np.log2(n_traj) if selection == "best" else -0.05
            logit = 1.2 + 0.1 + w * s_eff + (1 - w) * mean_skill - hard[m_idx] + lift + rng.normal(0, 0.3, p_idx.size)
            return pd.DataFrame({"player_id": players[p_idx] if who is None else players[who],
                                 "map_id": maps[m_idx], "score": _sigmoid(logit), "source": "K", "n_ref": n_ref,
                                 "n_traj": n_traj, "selection": selection, "exemplars": exemplars, "seed": seed})
        parts = [k_rows(in_block, 5)]
        if extras:
            parts += [k_rows(in_block, n) for n in (0, 1)]
            parts += [k_rows(is_n, 5, n_traj=n) for n in (1, 4, 16)]
            parts.append(k_rows(is_n, 5, n_traj=1, selection="argmax"))
            elite = int(np.argmax(skill))
            first = np.zeros(pi.size, bool)
            first[[int(np.flatnonzero(is_n & (mj == m))[0]) for m in np.unique(mj[is_n])]] = True
            parts.append(k_rows(first, 5, exemplars="elite", who=elite))
        k = pd.concat(parts, ignore_index=True)
        if not extras:
            k = k[["player_id", "map_id", "score", "source"]]
        syn["K"] = k
        write_csv_atomic(root / "synthetic" / "K.csv", k)
        if oracle:
            o = pd.DataFrame({"player_id": players[pi[in_block]], "map_id": maps[mj[in_block]],
                              "score": _sigmoid(1.2 + skill[pi[in_block]] - hard[mj[in_block]]
                                                + rng.normal(0, 0.25, int(in_block.sum()))),
                              "source": "oracle", "seed": seed})
            syn["oracle"] = o
            write_csv_atomic(root / "synthetic" / "oracle.csv", o)
    if fit:
        t = test["score"].to_numpy()
        rows = [dict(model="mean", embed=np.nan, seed=0, y_pred=np.full(t.size, human["score"].mean()))]
        rows.append(dict(model="biases", embed=np.nan, seed=0, y_pred=t + rng.normal(0, 0.06, t.size)))
        for src in syn:
            ref = syn[src]
            ref = ref[(ref["n_ref"] == 5) & (ref["n_traj"] == 32) & (ref["exemplars"] == "own")] \
                if "n_ref" in ref else ref
            sim = test.merge(ref.groupby(PAIR, as_index=False)["score"].mean(), on=PAIR,
                             how="left")["score_y"].to_numpy()
            rows.append(dict(model=f"player_sim:{src}", embed=np.nan, seed=0, y_pred=sim))
        for side, noise in (("none", 0.055), ("K", 0.045), ("oracle", 0.035)):
            if side != "none" and side not in syn:
                continue
            for k in embeds:
                for s in seeds:
                    extra = 0.004 * abs(np.log2(k) - 2)
                    rows.append(dict(model=f"fm:{side}", embed=k, seed=s,
                                     y_pred=t + rng.normal(0, noise + extra, t.size)))
        parts = [pd.DataFrame({"player_id": test["player_id"], "map_id": test["map_id"], "y_true": t,
                               "y_pred": r["y_pred"], "model": r["model"], "seed": r["seed"],
                               "embed": r["embed"]}) for r in rows]
        pred = pd.concat(parts, ignore_index=True)
        write_csv_atomic(root / "fit" / "predictions.csv", pred)
        configs = {}
        for (m, e), g in pred.groupby(["model", "embed"], dropna=False):
            sq = (g["y_pred"] - g["y_true"]) ** 2
            name = m if pd.isna(e) else f"{m}@{int(e)}"
            configs[name] = {"mse": float(sq.mean()), "mse_se": float(sq.std() / np.sqrt(len(sq))),
                             "r": float(np.corrcoef(g["y_true"], g["y_pred"])[0, 1]) if g["y_pred"].std() > 0
                             else None, "n": int(len(g)),
                             "fit_seconds": 0.1}
        write_json_atomic(root / "fit" / "metrics.json", {"configs": configs, "split": "sample"})
    return root
