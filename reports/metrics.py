"""Accuracy and ranking metrics for score predictions, as pure functions of arrays.

Every metric follows one rule: degenerate input (too few values, zero variance) gives NaN plus a
``DegenerateWarning``, never a crash; arguments of the wrong shape raise ``ValueError`` saying
"expected X, got Y". Scores are floats (fraction of the map's maximum score); predictions are
compared with truth pair by pair.

Pairs that share a map are not independent (one hard map makes every player's error large), so the
bootstrap here resamples *maps* (clusters) with all their pairs, not individual pairs.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as _st

from psp.evaluation import score, within_group_r


class DegenerateWarning(RuntimeWarning):
    """A metric got input it cannot say anything about (too few values, constant values)."""


def _degenerate(what: str) -> float:
    warnings.warn(what, DegenerateWarning, stacklevel=3)
    return math.nan


def _pair(y_true, y_pred) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(y_true, dtype=float).ravel()
    p = np.asarray(y_pred, dtype=float).ravel()
    if t.shape != p.shape:
        raise ValueError(f"expected y_true and y_pred of equal length, got {t.size} and {p.size}")
    keep = np.isfinite(t) & np.isfinite(p)
    return t[keep], p[keep]


def _rng(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


# --------------------------------------------------------------------------- accuracy


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its standard error and a confidence interval (any may be NaN)."""

    value: float
    se: float = math.nan
    lo: float = math.nan
    hi: float = math.nan
    n: int = 0


def mse_se(y_true, y_pred) -> Estimate:
    """Mean squared error and its standard error ``sd(squared errors) / sqrt(n)`` over the finite pairs: the
    figures of psp.evaluation.score (their one home, what metrics.json holds), with a warning where degenerate."""
    t, p = _pair(y_true, y_pred)
    if t.size == 0:
        return Estimate(_degenerate("mse of no pairs"), n=0)
    fig = score(t, p)
    se = fig["mse_se"] if t.size > 1 else _degenerate("SE of one pair")
    return Estimate(fig["mse"], se, n=int(t.size))


def pearson_r(y_true, y_pred) -> float:
    t, p = _pair(y_true, y_pred)
    if t.size < 3:
        return _degenerate(f"Pearson r needs at least 3 pairs, got {t.size}")
    if np.ptp(t) == 0 or np.ptp(p) == 0:
        return _degenerate("Pearson r of a constant input")
    tc, pc = t - t.mean(), p - p.mean()
    return float(np.clip((tc @ pc) / math.sqrt((tc @ tc) * (pc @ pc)), -1.0, 1.0))


def spearman_rho(y_true, y_pred) -> float:
    t, p = _pair(y_true, y_pred)
    if t.size < 3:
        return _degenerate(f"Spearman rho needs at least 3 pairs, got {t.size}")
    if np.ptp(t) == 0 or np.ptp(p) == 0:
        return _degenerate("Spearman rho of a constant input")
    return pearson_r(_st.rankdata(t), _st.rankdata(p))


def pearson_fisher_ci(y_true, y_pred, level: float = 0.95) -> Estimate:
    """Pearson r with the Fisher z-transform CI ``tanh(atanh(r) ± z / sqrt(n - 3))``."""
    t, p = _pair(y_true, y_pred)
    r = pearson_r(t, p)
    n = int(t.size)
    if not math.isfinite(r) or n < 4:
        if math.isfinite(r):
            _degenerate(f"Fisher CI needs at least 4 pairs, got {n}")
        return Estimate(r, n=n)
    if abs(r) == 1.0:
        return Estimate(r, 0.0, r, r, n)
    z = math.atanh(r)
    half = _st.norm.ppf(0.5 + level / 2) / math.sqrt(n - 3)
    return Estimate(r, 1 / math.sqrt(n - 3), math.tanh(z - half), math.tanh(z + half), n)


def _cluster_draws(clusters, n_boot: int, seed) -> tuple[np.ndarray, int, np.ndarray]:
    """(cluster code per row, number of clusters, (n_boot, C) clusters drawn): the one draw of every cluster
    bootstrap here, so the loop and the vectorised forms resample the same maps for a seed."""
    codes, uniq = pd.factorize(pd.Series(clusters), sort=True)
    return codes, len(uniq), _rng(seed).integers(0, len(uniq), size=(n_boot, len(uniq)))


def draw_counts(draws: np.ndarray, n: int) -> np.ndarray:
    """(replicates, n) how often each of ``n`` items is drawn in each replicate (row) of ``draws``: what a
    vectorised bootstrap weights the items' sums by (reports.stats draws pairs, the cluster CIs here maps)."""
    m = draws.shape[0]
    return np.bincount((np.arange(m)[:, None] * n + draws).ravel(), minlength=m * n).reshape(m, n)


def percentile_interval(reps: np.ndarray, level: float) -> tuple[float, float]:
    """The ``level`` percentile interval of bootstrap replicates (``reps`` finite, at least 2)."""
    a = (1 - level) / 2
    lo, hi = np.quantile(reps, [a, 1 - a])
    return float(lo), float(hi)


def _cluster_index(clusters, seed, n_boot: int) -> tuple[list[np.ndarray], np.ndarray]:
    codes, c, draws = _cluster_draws(clusters, n_boot, seed)
    return [np.flatnonzero(codes == k) for k in range(c)], draws


def cluster_bootstrap(stat, clusters, *arrays, n_boot: int = 1000, level: float = 0.95, seed=0) -> Estimate:
    """Percentile CI for ``stat(*arrays)`` resampling whole clusters (maps) with replacement.

    ``stat`` is a function of arrays aligned with ``clusters``; each replicate draws as many clusters as
    there are, with replacement, and concatenates their rows. The SE is the replicates' sd.
    """
    arrays = [np.asarray(a, dtype=float).ravel() for a in arrays]
    clusters = np.asarray(clusters).ravel()
    if any(a.size != clusters.size for a in arrays):
        raise ValueError(
            f"expected arrays aligned with clusters ({clusters.size} rows), got {[a.size for a in arrays]}"
        )
    point = stat(*arrays)
    members, draws = _cluster_index(clusters, seed, n_boot)
    if len(members) < 2:
        _degenerate(f"cluster bootstrap needs at least 2 clusters, got {len(members)}")
        return Estimate(float(point), n=clusters.size)
    reps = np.empty(n_boot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateWarning)
        for b in range(n_boot):
            idx = np.concatenate([members[c] for c in draws[b]])
            reps[b] = stat(*(a[idx] for a in arrays))
    return _percentile(point, reps, level, int(clusters.size))


def _mse(t, p) -> float:
    return float(np.mean((p - t) ** 2)) if t.size else math.nan


def _boot_counts(clusters, n_boot: int, seed) -> tuple[np.ndarray, np.ndarray]:
    """(cluster code per row, (n_boot, C) times each cluster is drawn) — the same draws as the loop above."""
    codes, c, draws = _cluster_draws(clusters, n_boot, seed)
    return codes, draw_counts(draws, c).astype(float)


def _percentile(point: float, reps: np.ndarray, level: float, n: int) -> Estimate:
    """The estimate of a cluster bootstrap: ``point``, the finite replicates' sd and percentile interval."""
    reps = reps[np.isfinite(reps)]
    if reps.size < 2:
        _degenerate("cluster bootstrap gave no finite replicates")
        return Estimate(float(point), n=n)
    lo, hi = percentile_interval(reps, level)
    return Estimate(float(point), float(reps.std(ddof=1)), lo, hi, n)


def _cluster_sums(codes: np.ndarray, columns: list[np.ndarray]) -> np.ndarray:
    """(C, k) per-cluster sums of each column: the sufficient statistics of a replicate."""
    c = int(codes.max()) + 1
    return np.stack([np.bincount(codes, weights=col, minlength=c) for col in columns], axis=1)


def mse_cluster_ci(y_true, y_pred, maps, n_boot: int = 1000, level: float = 0.95, seed=0) -> Estimate:
    """MSE with a cluster-bootstrap CI that resamples maps.

    Vectorised through per-map sufficient statistics (count, sum of squared errors): a replicate is
    ``counts @ sums``, identical to ``cluster_bootstrap(mse, ...)`` with the same seed, without a loop.
    """
    t, p, maps = _aligned(y_true, y_pred, maps)
    point = _mse(t, p)
    if t.size == 0 or np.unique(maps).size < 2:
        _degenerate(f"cluster bootstrap needs at least 2 clusters, got {np.unique(maps).size}")
        return Estimate(point, n=int(t.size))
    codes, counts = _boot_counts(maps, n_boot, seed)
    sums = _cluster_sums(codes, [np.ones_like(t), (p - t) ** 2])
    rep = counts @ sums
    return _percentile(point, rep[:, 1] / rep[:, 0], level, int(t.size))


def pearson_bootstrap_ci(y_true, y_pred, maps, n_boot: int = 1000, level: float = 0.95, seed=0) -> Estimate:
    """Pearson r with a cluster-bootstrap CI that resamples maps (vectorised via per-map moment sums)."""
    t, p, maps = _aligned(y_true, y_pred, maps)
    point = pearson_r(t, p)
    if t.size == 0 or np.unique(maps).size < 2:
        _degenerate(f"cluster bootstrap needs at least 2 clusters, got {np.unique(maps).size}")
        return Estimate(point, n=int(t.size))
    # centre first so the moment formula does not cancel catastrophically
    tc, pc = t - t.mean(), p - p.mean()
    codes, counts = _boot_counts(maps, n_boot, seed)
    n, sx, sy, sxx, syy, sxy = (counts @ _cluster_sums(codes, [np.ones_like(t), tc, pc, tc * tc, pc * pc, tc * pc])).T
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = sxy - sx * sy / n
        vx, vy = sxx - sx**2 / n, syy - sy**2 / n
        ok = (vx > 1e-15 * np.maximum(sxx, 1e-300)) & (vy > 1e-15 * np.maximum(syy, 1e-300)) & (n >= 3)
        reps = np.where(ok, cov / np.sqrt(vx * vy), np.nan)
    return _percentile(point, np.clip(reps, -1, 1), level, int(t.size))


def _aligned(y_true, y_pred, maps):
    t = np.asarray(y_true, dtype=float).ravel()
    p = np.asarray(y_pred, dtype=float).ravel()
    m = np.asarray(maps).ravel()
    if not (t.size == p.size == m.size):
        raise ValueError(f"expected y_true, y_pred and maps of equal length, got {t.size}, {p.size}, {m.size}")
    keep = np.isfinite(t) & np.isfinite(p)
    return t[keep], p[keep], m[keep]


# --------------------------------------------------------------------------- breakdowns


def per_group(frame: pd.DataFrame, by: str | list[str], truth: str = "y_true", pred: str = "y_pred") -> pd.DataFrame:
    """MSE ± SE, Pearson r and n for each group of ``frame`` (e.g. by difficulty)."""
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateWarning)
        for key, g in frame.groupby(by, sort=True, observed=True):
            m = mse_se(g[truth], g[pred])
            key = key if isinstance(key, tuple) else (key,)
            rows.append((*key, m.value, m.se, pearson_r(g[truth], g[pred]), m.n))
    cols = [by] if isinstance(by, str) else list(by)
    return pd.DataFrame(rows, columns=[*cols, "mse", "mse_se", "r", "n"])


# --------------------------------------------------------------------------- ranking


def ndcg_at_k(relevance_true, score_pred, k: int = 10) -> float:
    """NDCG@k of one ranking: items ordered by ``score_pred``, gains are ``relevance_true`` (>= 0).

    Uses linear gains and log2 discounts; the ideal ordering sorts by true relevance.
    """
    if k < 1:
        raise ValueError(f"expected k >= 1, got {k}")
    rel, pred = _pair(relevance_true, score_pred)
    if rel.size == 0:
        return _degenerate("NDCG of an empty ranking")
    if (rel < 0).any():
        raise ValueError("expected non-negative relevance, got negative values")
    disc = 1.0 / np.log2(np.arange(2, min(k, rel.size) + 2))
    order = np.argsort(-pred, kind="stable")[:k]
    ideal = np.sort(rel)[::-1][:k]
    idcg = float(ideal @ disc[: ideal.size])
    if idcg == 0:
        return _degenerate("NDCG with all-zero relevance")
    return float(rel[order] @ disc[: order.size]) / idcg


def hit_rate_in_band(y_true, y_pred, band: tuple[float, float], k: int = 10) -> float:
    """Of the top-k items by prediction *inside* ``band``, the fraction whose true score is in the band.

    This is the recommendation question "maps predicted to land me in [lo, hi] — do they?".
    Returns NaN (with a warning) when no prediction falls inside the band.
    """
    lo, hi = band
    if not lo <= hi:
        raise ValueError(f"expected band lo <= hi, got {band}")
    t, p = _pair(y_true, y_pred)
    inside = np.flatnonzero((p >= lo) & (p <= hi))
    if inside.size == 0:
        return _degenerate("no prediction falls in the band")
    top = inside[np.argsort(-p[inside], kind="stable")[:k]]
    return float(np.mean((t[top] >= lo) & (t[top] <= hi)))


def ranking_metrics(
    frame: pd.DataFrame,
    k: int = 10,
    band: tuple[float, float] | None = None,
    player: str = "player_id",
    truth: str = "y_true",
    pred: str = "y_pred",
) -> pd.DataFrame:
    """Per-player Spearman rho, NDCG@k (gains = true score) and, with ``band``, hit rate in band."""
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateWarning)
        for pid, g in frame.groupby(player, sort=True):
            row = {
                player: pid,
                "n": len(g),
                "spearman": spearman_rho(g[truth], g[pred]),
                f"ndcg@{k}": ndcg_at_k(np.clip(g[truth].to_numpy(float), 0, None), g[pred], k),
            }
            if band is not None:
                row["hit_rate"] = hit_rate_in_band(g[truth], g[pred], band, k)
            rows.append(row)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- synthetic vs humans


def percentile_vs_humans(
    synthetic: pd.DataFrame, human: pd.DataFrame, map_col: str = "map_id", score_col: str = "score"
) -> pd.Series:
    """For each synthetic row, the percentile (0–100) of its score among the human scores on that map.

    Mid-rank convention (scipy's ``percentileofscore(kind="mean")``): 100 × (#humans below + ½ #equal) /
    #humans. Maps without human scores give NaN. One ``searchsorted`` over all maps at once: humans are
    sorted by (map, score), and each synthetic score is looked up inside its map's block.
    """
    h_maps = human[map_col].astype(str).to_numpy()
    h_score = human[score_col].to_numpy(float)
    order = np.lexsort((h_score, h_maps))
    h_maps, h_score = h_maps[order], h_score[order]
    uniq, start, count = np.unique(h_maps, return_index=True, return_counts=True)
    s_maps = synthetic[map_col].astype(str).to_numpy()
    s_score = synthetic[score_col].to_numpy(float)
    pos = np.searchsorted(uniq, s_maps)
    pos_c = np.minimum(pos, max(len(uniq) - 1, 0))
    known = (len(uniq) > 0) & (uniq[pos_c] == s_maps) if len(uniq) else np.zeros(len(s_maps), bool)
    out = np.full(len(s_maps), np.nan)
    idx = np.flatnonzero(known)
    if idx.size:
        # rank inside the row's map block: composite keys (block × 4 + score) keep blocks apart, scores in [0, 1]
        comp_h = np.repeat(np.arange(len(uniq)), count) * 4.0 + np.clip(h_score, -1.0, 2.0)
        blk = pos_c[idx]
        comp_s = blk * 4.0 + np.clip(s_score[idx], -1.0, 2.0)
        below = np.searchsorted(comp_h, comp_s, side="left") - start[blk]
        upto = np.searchsorted(comp_h, comp_s, side="right") - start[blk]
        out[idx] = 100.0 * (below + 0.5 * (upto - below)) / count[blk]
    return pd.Series(out, index=synthetic.index, dtype=float)


def player_calibration(
    synthetic: pd.DataFrame,
    human: pd.DataFrame,
    player_col: str = "player_id",
    map_col: str = "map_id",
    score_col: str = "score",
) -> pd.DataFrame:
    """Per player: mean synthetic and mean human score over the maps both have (skill calibration)."""
    both = (
        synthetic.groupby([player_col, map_col], as_index=False)[score_col]
        .mean()
        .merge(
            human.groupby([player_col, map_col], as_index=False)[score_col].mean(),
            on=[player_col, map_col],
            suffixes=("_synthetic", "_human"),
        )
    )
    return both.groupby(player_col, as_index=False).agg(
        synthetic=(f"{score_col}_synthetic", "mean"), human=(f"{score_col}_human", "mean"), n_maps=(map_col, "size")
    )


# --------------------------------------------------------------------------- within-map calibration


def demean_within(values, groups) -> np.ndarray:
    """``values`` minus the mean of their group (NaN stays NaN and is left out of the means)."""
    v = pd.Series(np.asarray(values, dtype=float).ravel())
    g = np.asarray(groups).ravel()
    if g.size != v.size:
        raise ValueError(f"expected values and groups of equal length, got {v.size} and {g.size}")
    return (v - v.groupby(g).transform("mean")).to_numpy()


@dataclass(frozen=True)
class WithinR:
    """Pearson r of group-demeaned values: the part of the agreement not explained by group means."""

    value: float
    n: int  # pairs in groups of at least ``min_group`` pairs
    n_groups: int


def within_pearson_r(y_true, y_pred, groups, min_group: int = 2) -> WithinR:
    """Pearson r after subtracting each group's mean of both values (groups with >= ``min_group`` pairs).

    With groups = maps this is the *within-map* correlation: map difficulty moves every player's score on
    a map together, so the pooled r is mostly difficulty; the within-map r is what is left for the player.
    The definition is ``psp.evaluation.within_group_r`` (what ``psp fit`` writes to metrics.json); this adds the
    report's rules: unequal lengths raise, and no qualifying group, fewer than 3 pairs or a constant side give
    NaN with a DegenerateWarning.
    """
    t = np.asarray(y_true, dtype=float).ravel()
    p = np.asarray(y_pred, dtype=float).ravel()
    g = np.asarray(groups).ravel()
    if not (t.size == p.size == g.size):
        raise ValueError(f"expected y_true, y_pred and groups of equal length, got {t.size}, {p.size}, {g.size}")
    w = within_group_r(t, p, g, min_group)
    if w["n_groups"] == 0:
        return WithinR(_degenerate(f"within-group r needs a group of at least {min_group} pairs"), 0, 0)
    if w["n"] < 3 or not np.isfinite(w["r"]):
        return WithinR(
            _degenerate("within-group r of a constant input or of fewer than 3 pairs"), w["n"], w["n_groups"]
        )
    return WithinR(float(np.clip(w["r"], -1.0, 1.0)), w["n"], w["n_groups"])


def gain_share(mse_without: float, mse_with: float, mse_oracle: float) -> float:
    """Share of the oracle's MSE gain that a side source captures: (without − with) / (without − oracle).

    1 means the source gains as much as the oracle, 0 nothing, < 0 that it hurts. NaN (with a warning) when
    any value is missing or the oracle gains nothing (denominator <= 0): there is no gain to share.
    """
    vals = [float(x) if x is not None else math.nan for x in (mse_without, mse_with, mse_oracle)]
    if not all(math.isfinite(v) for v in vals):
        return _degenerate("gain share needs three finite MSEs")
    den = vals[0] - vals[2]
    if den <= 0:
        return _degenerate("gain share undefined: the oracle does not lower the MSE")
    return (vals[0] - vals[1]) / den
