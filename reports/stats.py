"""Paired tests between two models and multiple-comparison control, written out in full.

``wilcoxon_paired`` compares two models on the *same* (player, map) pairs through their squared errors:
the Wilcoxon signed-rank test on ``d = err_a - err_b`` (zero differences dropped, average ranks for ties),
with the exact null distribution for small untied samples and the tie-corrected normal approximation
otherwise, plus the matched-pairs rank-biserial correlation ``r = (T+ - T-) / (T+ + T-)`` as effect size:
``r > 0`` means model A's errors are larger (A is worse), ``r = 1`` means A is worse on every pair.

``benjamini_hochberg`` adjusts the p-values of a sweep (many configurations against one reference).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
import scipy.sparse as sp
from scipy import stats as _st

from reports.metrics import DegenerateWarning, demean_within, draw_counts, percentile_interval, within_pearson_r

EXACT_MAX_N = 25  # exact null distribution up to this many non-zero differences (no ties)


@dataclass(frozen=True)
class PairedTest:
    """Result of a paired comparison of A against B (difference = A - B)."""

    statistic: float  # min(T+, T-), as scipy reports it for the two-sided test
    p: float
    effect: float  # matched-pairs rank-biserial correlation in [-1, 1]
    n: int  # pairs used (non-zero differences)
    t_plus: float = math.nan
    t_minus: float = math.nan
    method: str = ""


def _exact_sf_two_sided(t_stat: float, n: int) -> float:
    """Two-sided exact p for the signed-rank statistic min(T+, T-) with ranks 1..n (no ties)."""
    total = n * (n + 1) // 2
    counts = np.zeros(total + 1, dtype=float)
    counts[0] = 1.0
    for k in range(1, n + 1):  # number of subsets of {1..k} with each sum
        counts[k:] = counts[k:] + counts[: total + 1 - k].copy()
    pmf = counts / 2.0**n
    lower = float(pmf[: int(math.floor(t_stat)) + 1].sum())
    return min(1.0, 2.0 * lower)


def wilcoxon_signed_rank(d) -> PairedTest:
    """Wilcoxon signed-rank test of differences ``d`` against zero (two-sided)."""
    d = np.asarray(d, dtype=float).ravel()
    d = d[np.isfinite(d)]
    d = d[d != 0]
    n = int(d.size)
    if n == 0:
        warnings.warn("Wilcoxon test of no non-zero differences", DegenerateWarning, stacklevel=2)
        return PairedTest(math.nan, math.nan, math.nan, 0, method="none")
    ranks = _st.rankdata(np.abs(d))
    t_plus = float(ranks[d > 0].sum())
    t_minus = float(ranks[d < 0].sum())
    effect = (t_plus - t_minus) / (t_plus + t_minus)
    t_stat = min(t_plus, t_minus)
    ties = np.unique(ranks).size < n
    if n <= EXACT_MAX_N and not ties:
        p, method = _exact_sf_two_sided(t_stat, n), "exact"
    else:
        mean = n * (n + 1) / 4
        _, cnt = np.unique(ranks, return_counts=True)
        var = n * (n + 1) * (2 * n + 1) / 24 - float((cnt**3 - cnt).sum()) / 48
        if var <= 0:
            warnings.warn("Wilcoxon variance is zero", DegenerateWarning, stacklevel=2)
            return PairedTest(t_stat, math.nan, effect, n, t_plus, t_minus, "normal")
        z = (t_stat - mean) / math.sqrt(var)
        p, method = float(min(1.0, 2 * _st.norm.sf(abs(z)))), "normal"
    return PairedTest(t_stat, p, float(effect), n, t_plus, t_minus, method)


def wilcoxon_paired(y_true, pred_a, pred_b) -> PairedTest:
    """Compare two models' squared errors on the same pairs (A - B; positive effect = A worse)."""
    t = np.asarray(y_true, dtype=float).ravel()
    a = np.asarray(pred_a, dtype=float).ravel()
    b = np.asarray(pred_b, dtype=float).ravel()
    if not (t.size == a.size == b.size):
        raise ValueError(f"expected equal lengths, got y_true={t.size}, a={a.size}, b={b.size}")
    return wilcoxon_signed_rank((a - t) ** 2 - (b - t) ** 2)


def benjamini_hochberg(p) -> np.ndarray:
    """Benjamini–Hochberg adjusted p-values (step-up, monotone, capped at 1); NaN stays NaN."""
    p = np.asarray(p, dtype=float).ravel()
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    if ok.size == 0:
        return out
    if ((p[ok] < 0) | (p[ok] > 1)).any():
        raise ValueError("expected p-values in [0, 1]")
    m = ok.size
    order = ok[np.argsort(p[ok], kind="stable")]
    scaled = p[order] * m / np.arange(1, m + 1)
    out[order] = np.minimum(1.0, np.minimum.accumulate(scaled[::-1])[::-1])
    return out


def with_p_adj(tbl: pd.DataFrame) -> pd.DataFrame:
    """``tbl`` with a ``p_adj`` column (Benjamini–Hochberg over the table's ``p``) right after ``p``, in place;
    a table without a ``p`` column (one built from no rows) is returned as it is."""
    if "p" in tbl.columns:
        tbl.insert(tbl.columns.get_loc("p") + 1, "p_adj", benjamini_hochberg(tbl["p"].to_numpy(float)))
    return tbl


def paired_frame(pred: pd.DataFrame, a: dict, b: dict, keys=("player_id", "map_id")) -> pd.DataFrame:
    """Align two models' predictions on the same pairs; columns y_true, pred_a, pred_b.

    ``a`` and ``b`` select rows by column values (e.g. ``{"model": "fm:K", "embed": 8}``; NaN matches NaN); several
    seeds of one model are averaged per pair first, so each pair counts once.
    """

    def pick(sel):
        m = np.ones(len(pred), dtype=bool)
        for col, val in sel.items():
            hit = pred[col].isna() if (isinstance(val, float) and math.isnan(val)) else pred[col] == val
            m &= hit.to_numpy()
        return pred.loc[m].groupby(list(keys), as_index=False).agg(y_true=("y_true", "mean"), y_pred=("y_pred", "mean"))

    left, right = pick(a), pick(b)
    both = left.merge(right, on=list(keys), suffixes=("_a", "_b"))
    return pd.DataFrame(
        {
            **{k: both[k] for k in keys},
            "y_true": both["y_true_a"],
            "pred_a": both["y_pred_a"],
            "pred_b": both["y_pred_b"],
        }
    )


@dataclass(frozen=True)
class BootstrapDiff:
    """A paired bootstrap of ``stat(A) - stat(B)`` over the same resampled pairs."""

    a: float
    b: float
    diff: float
    se: float
    lo: float
    hi: float
    p_one_sided: float  # H1: A > B; (1 + #{replicates <= 0}) / (1 + replicates)
    n: int  # pairs (in groups of at least min_group pairs)
    n_groups: int
    n_boot: int
    seed: int


def _within_r_reps(
    counts: np.ndarray, codes: np.ndarray, n_groups: int, x: np.ndarray, ys: list[np.ndarray]
) -> list[np.ndarray]:
    """Within-group r of x with each y for each row of ``counts`` (pair weights), by per-group moment sums."""
    ind = sp.csr_matrix((np.ones(codes.size), (np.arange(codes.size), codes)), shape=(codes.size, n_groups))

    def sums(col):  # (reps, groups): weighted per-group sums of col
        return np.asarray((ind.multiply(col[:, None]).T @ counts.T).T)

    s1, sx, sxx = sums(np.ones_like(x)), sums(x), sums(x * x)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(s1 > 0, 1.0 / np.where(s1 > 0, s1, 1.0), 0.0)
        cxx = (sxx - sx * sx * inv).sum(axis=1)
        out = []
        for y in ys:
            sy, syy, sxy = sums(y), sums(y * y), sums(x * y)
            cyy = (syy - sy * sy * inv).sum(axis=1)
            cxy = (sxy - sx * sy * inv).sum(axis=1)
            ok = (cxx > 1e-12 * max(float(x @ x), 1e-300)) & (cyy > 1e-12 * max(float(y @ y), 1e-300))
            out.append(np.where(ok, np.clip(cxy / np.sqrt(np.where(ok, cxx * cyy, 1.0)), -1, 1), np.nan))
    return out


def paired_bootstrap_within_r(
    y_true,
    pred_a,
    pred_b,
    groups,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
    min_group: int = 2,
    chunk: int = 256,
) -> BootstrapDiff:
    """Within-group Pearson r of A minus that of B, with a paired bootstrap over pairs.

    Pairs in groups (maps) of fewer than ``min_group`` pairs are dropped first. Each replicate draws as many
    pairs as there are, with replacement (``default_rng(seed).integers`` row by row, the same pairs for A and
    B), and recomputes both within-group r's on the drawn pairs (group means re-estimated on the draw). The
    CI is the replicates' percentile interval; the one-sided p tests A > B.
    """
    t = np.asarray(y_true, dtype=float).ravel()
    a = np.asarray(pred_a, dtype=float).ravel()
    b = np.asarray(pred_b, dtype=float).ravel()
    g = np.asarray(groups).ravel()
    if not (t.size == a.size == b.size == g.size):
        raise ValueError(f"expected equal lengths, got y_true={t.size}, a={a.size}, b={b.size}, groups={g.size}")
    keep = np.isfinite(t) & np.isfinite(a) & np.isfinite(b)
    t, a, b, g = t[keep], a[keep], b[keep], g[keep]
    codes, uniq = pd.factorize(pd.Series(g))
    size = np.bincount(codes, minlength=len(uniq)) if codes.size else np.zeros(0, int)
    big = size[codes] >= min_group if codes.size else np.zeros(0, bool)
    t, a, b, g = t[big], a[big], b[big], g[big]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateWarning)
        ra, rb = within_pearson_r(t, a, g).value, within_pearson_r(t, b, g).value
    n = int(t.size)
    codes, uniq = pd.factorize(pd.Series(g))
    nan = math.nan
    if n < 3 or not (math.isfinite(ra) and math.isfinite(rb)):
        warnings.warn(
            "paired bootstrap of within-group r: too few pairs or a constant input", DegenerateWarning, stacklevel=2
        )
        return BootstrapDiff(ra, rb, ra - rb, nan, nan, nan, nan, n, len(uniq), n_boot, seed)
    # centre within groups once: the replicate moments are then sums of small numbers
    t, a, b = demean_within(t, g), demean_within(a, g), demean_within(b, g)
    rng = np.random.default_rng(seed)
    diffs = []
    for start in range(0, n_boot, chunk):
        m = min(chunk, n_boot - start)
        counts = draw_counts(rng.integers(0, n, size=(m, n)), n)
        rep_a, rep_b = _within_r_reps(counts.astype(float), codes, len(uniq), t, [a, b])
        diffs.append(rep_a - rep_b)
    d = np.concatenate(diffs)
    d = d[np.isfinite(d)]
    if d.size < 2:
        return BootstrapDiff(ra, rb, ra - rb, nan, nan, nan, nan, n, len(uniq), n_boot, seed)
    lo, hi = percentile_interval(d, level)
    p = (1 + int((d <= 0).sum())) / (1 + d.size)
    return BootstrapDiff(
        float(ra),
        float(rb),
        float(ra - rb),
        float(d.std(ddof=1)),
        float(lo),
        float(hi),
        float(p),
        n,
        len(uniq),
        n_boot,
        seed,
    )
