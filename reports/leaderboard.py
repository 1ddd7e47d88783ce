"""The report's answer on a leaderboard workspace (issue 24, item 5): how well are maps nobody has scored predicted?

Reads ``fit/predictions.csv`` of a held-out-maps fit (``psp fit --split maps``): every test pair is a play on a map
the models never saw. Per model (at its best embedding size on these pairs, as the report's summary does —
optimistic for the FMs, said in the caption) and with each pair's prediction averaged over seeds, so each pair
counts once:

* pooled MSE ± SE over pairs and Pearson r (``reports.metrics``);
* within-map r: r after removing each map's mean from truth and prediction — does the model order the players
  on a map correctly? (maps with ≥ 2 test plays);
* Wilcoxon signed-rank on paired squared errors against each baseline (``mean``, ``player_bias``,
  ``map_features``), Benjamini–Hochberg adjusted over all the comparisons (``reports.stats``);
* per difficulty (when the workspace's maps.csv names each map's difficulty);
* per map: plays, observed mean score, each model's predicted mean.

Numbers only here (:func:`leaderboard_answer`); :func:`leaderboard_section` makes the report section.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from psp.leaderboard.ingest import KIND as LEADERBOARD_KIND
from reports import metrics as M
from reports import stats as S
from reports.questions import is_diagnostic
from reports.tree import Note, Paragraph, Section, Table

# the models a leaderboard fit names (psp fit --split maps); others in predictions.csv are listed after them
MODELS = ("mean", "player_bias", "map_features", "fm:map_features", "fm:K-agents", "fm:K-agents+map_features")
BASELINES = ("mean", "player_bias", "map_features")
DIFF_ORDER = ("Easy", "Normal", "Hard", "Expert", "ExpertPlus")
KEY = ["player_id", "map_id"]


@dataclass
class LeaderboardAnswer:
    models: pd.DataFrame  # model, embed, pairs, maps, mse, mse_se, r, within_r, seeds
    tests: pd.DataFrame  # model, baseline, mse_model, mse_baseline, p, p_adj, effect, pairs
    per_map: pd.DataFrame  # map_id [, difficulty], plays, observed, <model>...
    per_difficulty: pd.DataFrame | None = None  # difficulty, model, pairs, mse, r, within_r
    notes: list[str] = field(default_factory=list)


def _order(models) -> list[str]:
    known = [m for m in MODELS if m in set(models)]
    return known + sorted(set(models) - set(known))


def _best_embed(pred: pd.DataFrame) -> pd.DataFrame:
    """Each model's rows at its embedding size with the lowest MSE (NaN embed: models without one)."""
    pred = pred.copy()
    pred["embed"] = pd.to_numeric(pred["embed"], errors="coerce") if "embed" in pred.columns else np.nan
    err = (pred["y_pred"] - pred["y_true"]) ** 2
    mse = err.groupby([pred["model"], pred["embed"].fillna(-1)]).mean().rename("mse").reset_index()
    best = mse.sort_values(["model", "mse", "embed"]).groupby("model").head(1)
    keep = pred["embed"].fillna(-1).to_numpy()
    chosen = dict(zip(best["model"], best["embed"]))
    return pred[[chosen[m] == e for m, e in zip(pred["model"], keep)]]


def _per_pair(pred: pd.DataFrame) -> pd.DataFrame:
    """One prediction per (model, pair): the mean over seeds."""
    return pred.groupby(["model"] + KEY, as_index=False).agg(
        y_true=("y_true", "mean"), y_pred=("y_pred", "mean"), embed=("embed", "first")
    )


def _scores(g: pd.DataFrame) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        mse = M.mse_se(g["y_true"], g["y_pred"])
        return {
            "pairs": int(len(g)),
            "maps": int(g["map_id"].nunique()),
            "mse": mse.value,
            "mse_se": mse.se,
            "r": M.pearson_r(g["y_true"], g["y_pred"]),
            "within_r": M.within_pearson_r(g["y_true"], g["y_pred"], g["map_id"].to_numpy()).value,
        }


def _tests(pairs: pd.DataFrame, models: list[str]) -> pd.DataFrame:
    rows = []
    for base in [b for b in BASELINES if b in models]:
        b = pairs[pairs["model"] == base]
        for m in models:
            if m == base or (m in BASELINES and models.index(m) < models.index(base)):
                continue  # each pair of baselines once: the later vs the earlier
            both = pairs[pairs["model"] == m].merge(b, on=KEY, suffixes=("", "_b"))
            if not len(both):
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t = S.wilcoxon_paired(both["y_true"], both["y_pred"], both["y_pred_b"])
            rows.append(
                {
                    "model": m,
                    "baseline": base,
                    "mse_model": float(((both["y_pred"] - both["y_true"]) ** 2).mean()),
                    "mse_baseline": float(((both["y_pred_b"] - both["y_true"]) ** 2).mean()),
                    "p": t.p,
                    "effect": t.effect,
                    "pairs": int(len(both)),
                }
            )
    out = pd.DataFrame(rows, columns=["model", "baseline", "mse_model", "mse_baseline", "p", "effect", "pairs"])
    out.insert(5, "p_adj", S.benjamini_hochberg(out["p"].to_numpy()) if len(out) else [])
    return out


def leaderboard_answer(predictions: pd.DataFrame, maps: pd.DataFrame | None = None) -> LeaderboardAnswer:
    """The held-out-maps numbers from predictions.csv rows (see the module docstring). ``maps``: the workspace's
    maps.csv (map_id, difficulty) for the per-difficulty rows and the per-map table's difficulty column."""
    pred = _best_embed(predictions.dropna(subset=["y_true", "y_pred"]))
    pairs = _per_pair(pred)
    models = _order(pairs["model"].unique())
    seeds = pred.groupby("model")["seed"].nunique() if "seed" in pred.columns else pd.Series(dtype=int)
    rows = [
        {
            "model": m,
            "embed": pairs.loc[pairs["model"] == m, "embed"].iloc[0],
            **_scores(pairs[pairs["model"] == m]),
            "seeds": int(seeds.get(m, 1)),
        }
        for m in models
    ]
    notes = []
    diff = None
    if maps is not None and "difficulty" in maps.columns:
        diff = maps.drop_duplicates("map_id").set_index("map_id")["difficulty"].astype(str)
    per_map = _per_map(pairs, models, diff)
    per_diff = None
    if diff is not None:
        pairs = pairs.assign(difficulty=pairs["map_id"].map(diff).fillna("unknown"))
        order = [d for d in DIFF_ORDER if d in set(pairs["difficulty"])] + sorted(
            set(pairs["difficulty"]) - set(DIFF_ORDER)
        )
        per_diff = pd.DataFrame(
            [
                {"difficulty": d, "model": m, **_scores(g)}
                for d in order
                for m in models
                if len(g := pairs[(pairs["difficulty"] == d) & (pairs["model"] == m)])
            ]
        )
    else:
        notes.append("maps.csv names no difficulty, so there are no per-difficulty rows.")
    return LeaderboardAnswer(pd.DataFrame(rows), _tests(pairs, models), per_map, per_diff, notes)


def _per_map(pairs: pd.DataFrame, models: list[str], diff: pd.Series | None) -> pd.DataFrame:
    obs = pairs.groupby(["map_id", "player_id"])["y_true"].first().groupby("map_id")
    out = pd.DataFrame({"plays": obs.size(), "observed": obs.mean()})
    wide = pairs.pivot_table(index="map_id", columns="model", values="y_pred", aggfunc="mean")
    out = out.join(wide[[m for m in models if m in wide.columns]])
    if diff is not None:
        out.insert(0, "difficulty", diff.reindex(out.index).fillna("unknown"))
    return out.reset_index().sort_values("observed", ascending=False).reset_index(drop=True)


def _headline(m: pd.DataFrame) -> str:
    """The answer in a sentence: the lowest MSE among the results; the world-motion panel's models (oracle-agents,
    a labelled extra) said apart when one of them is lower still."""
    extra = m["model"].map(is_diagnostic)
    ranked = m[~extra].sort_values("mse") if (~extra).any() else m.sort_values("mse")
    best = ranked.iloc[0]
    text = (
        f"Held-out maps: every play on {int(best['maps'])} maps the models never saw is a test pair "
        f"({int(best['pairs'])} pairs). Lowest MSE: {best['model']} ({best['mse']:.4g} ± {best['mse_se']:.2g})"
        + (f"; its within-map r is {best['within_r']:.3f}." if math.isfinite(best["within_r"]) else ".")
    )
    other = m[extra].sort_values("mse")
    if len(other) and other["mse"].iloc[0] < best["mse"]:
        o = other.iloc[0]
        text += (
            f" The panel moved by the donor world's own motion model gives {o['model']} {o['mse']:.4g} "
            f"± {o['mse_se']:.2g}: a labelled extra, not a learned model (on a world exported as a leaderboard it is "
            "the process that made the scores)."
        )
    return text


def leaderboard_section(ans: LeaderboardAnswer, max_map_rows: int = 40) -> Section:
    """The report section: the answer table, the tests against each baseline, per difficulty, per map."""
    sec = Section("How well are maps nobody has scored predicted?", key="leaderboard")
    m = ans.models
    if len(m):
        sec.blocks.append(Paragraph(_headline(m)))
    sec.blocks.append(
        Table(
            "Per model, at its best embedding size on these pairs (optimistic for the FMs); each pair's prediction is "
            "the mean over seeds. MSE ± SE over pairs; r pooled; within-map r: r after removing each map's mean "
            "(does the model order the players on a map?), maps with ≥ 2 test plays.",
            m,
            {"mse": ".4g", "mse_se": ".2g", "r": ".3f", "within_r": ".3f", "embed": ".0f"},
            key="leaderboard_models",
        )
    )
    if len(ans.tests):
        sec.blocks.append(
            Table(
                "Each model against each baseline: two-sided Wilcoxon signed-rank on the paired squared errors, "
                "Benjamini–Hochberg adjusted over every comparison listed; effect (rank-biserial) < 0: smaller errors "
                "than the baseline.",
                ans.tests,
                {"mse_model": ".4g", "mse_baseline": ".4g", "p": ".2g", "p_adj": ".2g", "effect": ".3f"},
                key="leaderboard_tests",
            )
        )
    if ans.per_difficulty is not None and len(ans.per_difficulty):
        sec.blocks.append(
            Table(
                "Per difficulty of the held-out maps.",
                ans.per_difficulty,
                {"mse": ".4g", "mse_se": ".2g", "r": ".3f", "within_r": ".3f"},
                key="leaderboard_difficulty",
            )
        )
    pm = ans.per_map
    shown = pm.head(max_map_rows)
    sec.blocks.append(
        Table(
            f"Per held-out map: observed mean score of its test plays and each model's predicted mean"
            f"{f' (the {max_map_rows} best-scored of {len(pm)} maps)' if len(pm) > max_map_rows else ''}.",
            shown,
            {c: ".3f" for c in shown.columns if c not in ("map_id", "difficulty", "plays")},
            key="leaderboard_maps",
        )
    )
    for n in ans.notes:
        sec.blocks.append(Note(n))
    return sec


def describe_leaderboard(inp) -> LeaderboardAnswer | None:
    """The answer for a report's inputs (``reports.inputs.ReportInputs``) when it applies: a leaderboard workspace
    (manifest kind ``psp-leaderboard``) or a fit whose predictions hold the leaderboard baselines (``psp fit
    --split maps`` on a world) — else None, and the report has no such section."""
    pred = inp.predictions
    if pred is None or not len(pred):
        return None
    if (inp.manifest or {}).get("kind") != LEADERBOARD_KIND and not set(pred["model"]) & {
        "player_bias",
        "map_features",
    }:
        return None
    return leaderboard_answer(pred, inp.maps)
