"""Scores of predictions against held-out human scores, as ``psp fit`` writes them into ``metrics.json``.

``score``: MSE ± SE, Pearson r, n and coverage of one model's predictions. ``within_group_r``: the within-map
correlation (each map's mean of both values subtracted, maps with ≥ 2 pairs): map difficulty moves every
player's score on a map together, so the pooled r is mostly difficulty, and the within-map r is what a model
says about the players on a map — the held-out-maps protocol's second question. ``held_out_map_metrics``: per
model, within-map r and per-difficulty rows of a fit's predictions.

This is the one home of these figures: ``reports.metrics.within_pearson_r`` calls ``within_group_r`` (reports may
import psp, psp may not import reports).
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def score(y_true: np.ndarray, y_pred: np.ndarray) -> dict:
    """MSE, its standard error, Pearson r (NaN for a constant prediction), n and coverage (share not NaN)."""
    ok = ~np.isnan(y_pred)
    yt, yp = y_true[ok], y_pred[ok]
    se = (yt - yp) ** 2
    n = int(ok.sum())
    varies = n > 2 and np.ptp(yp) > 1e-12 and np.ptp(yt) > 1e-12  # r of a constant prediction is undefined
    r = float(np.corrcoef(yt, yp)[0, 1]) if varies else float("nan")
    return dict(
        mse=float(se.mean()) if n else float("nan"),
        mse_se=float(se.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan"),
        r=r,
        n=n,
        coverage=float(ok.mean()) if len(ok) else float("nan"),
    )


def within_group_r(y_true, y_pred, groups, min_group: int = 2) -> dict:
    """{"r", "n", "n_groups"}: Pearson r of the two values after subtracting each group's means, over groups
    with at least ``min_group`` finite pairs; r is NaN when no group qualifies or either side is constant."""
    f = pd.DataFrame({"t": np.asarray(y_true, float), "p": np.asarray(y_pred, float), "g": np.asarray(groups)})
    f = f[np.isfinite(f["t"]) & np.isfinite(f["p"])]
    f = f[f.groupby("g")["t"].transform("size") >= min_group]
    if not len(f):
        return dict(r=float("nan"), n=0, n_groups=0)
    dt = f["t"] - f.groupby("g")["t"].transform("mean")
    dp = f["p"] - f.groupby("g")["p"].transform("mean")
    den = float(np.sqrt((dt * dt).sum() * (dp * dp).sum()))
    r = float((dt * dp).sum() / den) if den > 1e-12 else float("nan")
    return dict(r=r, n=int(len(f)), n_groups=int(f["g"].nunique()))


def _model_rows(frame: pd.DataFrame) -> dict:
    """Pooled and within-map figures of one model's predictions (several seeds: r's averaged over seeds)."""
    seeds = [g for _, g in frame.groupby(frame["seed"].fillna(-1))]
    pooled = [score(g["y_true"].to_numpy(float), g["y_pred"].to_numpy(float)) for g in seeds]
    within = [within_group_r(g["y_true"], g["y_pred"], g["map_id"].astype(str)) for g in seeds]
    se = (frame["y_true"] - frame["y_pred"]) ** 2
    per_pair = se.groupby([frame["player_id"], frame["map_id"]]).mean().dropna()
    n = len(per_pair)
    return dict(
        mse=float(se.mean()),
        mse_se=float(per_pair.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan"),
        r=float(np.nanmean([p["r"] for p in pooled])) if any(np.isfinite(p["r"]) for p in pooled) else float("nan"),
        within_map_r=float(np.nanmean([w["r"] for w in within]))
        if any(np.isfinite(w["r"]) for w in within)
        else float("nan"),
        n=n,
        n_maps=int(frame["map_id"].nunique()),
    )


def held_out_map_metrics(
    predictions: pd.DataFrame, difficulty: pd.Series | None = None, main_embed: int | None = None
) -> dict:
    """{"within_map": {model: figures}, "by_difficulty": {difficulty: {model: figures}}} of a fit's
    predictions (``psp.experiment.PRED_COLUMNS``): figures are pooled MSE ± SE and r and the within-map r
    (:func:`within_group_r`, averaged over seeds). FM rows of other embedding sizes than ``main_embed`` are left
    out; ``difficulty`` (map_id → level) gives the per-difficulty rows (none without it)."""
    p = predictions
    if main_embed is not None:
        p = p[p["embed"].isna() | (p["embed"] == main_embed)]
    out = {"within_map": {m: _model_rows(g) for m, g in p.groupby("model", sort=False)}}
    if difficulty is not None and len(p):
        level = p["map_id"].astype(str).map(difficulty.astype(str))
        out["by_difficulty"] = {
            str(lv): {m: _model_rows(g) for m, g in part.groupby("model", sort=False)}
            for lv, part in p.groupby(level.fillna("unknown"), sort=True)
        }
    return out
