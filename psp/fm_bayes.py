"""A Bayesian second-order factorization machine trained by Gibbs sampling (MCMC, as libFM / myFM).

Same model and inputs as :class:`psp.fm.FMRegressor` (one-hot ``player``, ``map`` and ``source`` flag fields,
optional standardised numeric map features):

    ŷ = w0 + Σ_i w_i x_i + Σ_{i<j} <v_i, v_j> x_i x_j,     y ~ N(ŷ, 1/α)

Priors (Freudenthaler, Schmidt-Thieme & Rendle 2011; Rendle 2012, "Factorization Machines with libFM", §4.3):
α ~ Gamma(1/2, var(y)/2); w0 ~ N(0, 1/λ0) (λ0 tiny); per *group* g the linear weights w_j ~ N(μ_g, 1/λ_g) and, for
each embedding dimension f, v_{j,f} ~ N(μ_{g,f}, 1/λ_{g,f}), with hyper-priors μ ~ N(0, 1/(γ0 λ)),
λ ~ Gamma(αλ = 1, βλ) (γ0 = 1), all sampled too, so the regularisation of each group and dimension is learnt
from the data instead of being one hand-set L2 weight. The targets are centred (their mean added back to
predictions). libFM's constants are meant for unit-scale targets (1–5 star ratings), so the priors are put on
the targets' scale: the noise prior's rate is β0 = 1 times var(y) (β0 = 1 alone claims a noise variance ~1,
which on the paper protocol's small R tables swamped Σe²: a 39-row R gave a posterior noise variance of 0.13
and predictions off by ~0.3), and βλ is 1 times sd(y) for embedding entries and var(y) for linear weights
(:func:`_precision_rates`: the rates libFM's prior implies for standardised targets). The chain starts with the
linear weights at ridge player + map biases and the embeddings at a scale set from the variance those biases
leave (:func:`_initial_state`, :func:`_auto_init_std`) unless ``init_std`` is given. Standardising the targets,
the fix used until 2026-12-14, made the chain mix
slowly on the world's 100 k-row human table. Groups: flag, numeric features, and players + maps. By default
(``shared_prior=True``) players and maps share one group, as myFM does when given no groups; one group
per field (``shared_prior=False``, libFM's per-field grouping) measured worse on the planted peers table
(0.00336 vs 0.00324 MSE at 100 sweeps; on the world's table it was a little better, 0.01007 vs 0.01016),
plausibly because the product v_p·v_m is invariant
to rescaling v_p up and v_m down, and separate priors let the two scales drift apart.

Sampler: every parameter θ enters ŷ linearly, ŷ = g_θ + θ h_θ, so its full conditional is Gaussian with
precision α Σ h² + λ and mean (α Σ (e + θ h) h + μ λ) / precision, where e = y − ŷ are cached residuals
updated after each draw. Because a one-hot field has exactly one active level per row, all the linear
weights of a field — or dimension f of all its embeddings — are conditionally independent given everything
else (h_{v_{j,f}} = q_f − v_{j,f} with q_f = Σ_l v_{l,f} x_l does not involve the field's other levels), so
each such block is drawn in one vectorised step from per-level group sums (rows sorted by player:
``np.add.reduceat`` over contiguous segments; other fields: a sparse level × row indicator matrix, i.e. a
``bincount``). Numeric features are dense and drawn one feature at a time (a loop over features, never over
rows). A sweep costs O(n · k · fields). e and q live in float32 (half the memory traffic: ~2x faster on the
loaded 2-core machine) and are recomputed exactly in float64 every ``REFRESH`` sweeps so rounding cannot
drift. A field whose training rows all share one level (e.g. the flag when every row is human) is redundant
with w0 and the other fields' linear weights and is left at zero.

Number of sweeps: ``n_iter`` is a cap. Unless ``tune_fraction`` is None, a pilot chain on the other rows
holds out that share of the human rows and records, after every sweep t, the held-out MSE of the posterior mean
over sweeps [t/5, t); the final chain on all rows runs the best t (:meth:`BayesianFMRegressor._tune_sweeps`;
about 1.9x the time of one chain). The reason is that on tables with ~10 rows per player and map the posterior
itself overfits (libFM and myFM do the same): on the world's top 10 per map the posterior noise sd falls from
0.07 to 0.02 over 600 sweeps and the test MSE rises with it, while on the world's full table and the planted
peers table the test MSE still falls at 100 sweeps. Tables too small to hold out ``MIN_TUNE_ROWS`` rows run
``n_iter`` sweeps; ``psp fit`` turns the pilot off at leaderboard scale, where it chose the cap (psp.fitting).
From ``OVERLAP_ROWS`` rows on (with two CPUs; ``overlap`` forces it on or off) the pilot and the final chain run
at once in two threads (:meth:`BayesianFMRegressor._overlapped`): a chain's draws do not depend on its length, so
the final chain runs until the pilot has chosen and keeps what a chain of that length keeps — the same samples,
bit for bit, in about one chain's time on two cores.

Prediction is the posterior predictive mean: the average of ŷ over the samples after ``burn_in`` (thinned to
at most ``max_samples`` stored draws, float32; default 40: on the planted peers table 40 instead of 80 stored
draws cost +0.3 % MSE and halve the saved model, which is ``max_samples × rows × (k+1) × 4`` bytes),
clipped to [0, 1]. :meth:`predict_dist` also returns the spread of
ŷ over the samples (posterior uncertainty of the mean score); ``residual_var_`` is the posterior mean noise
variance 1/α (used by ``psp recommend`` for band probabilities).

The sampler is NumPy (float64) on the CPU; ``device`` is accepted for interface parity and ignored. Same seed
→ same samples → same predictions.
"""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.sparse as sp
import torch
from sklearn.base import BaseEstimator, RegressorMixin

from generator.errors import TableError
from generator.io import atomic_path
from psp.baselines import ridge_biases
from psp.fm import FMRegressor, NotFittedError, saved_state  # noqa: F401  (NotFittedError re-exported)
from psp.tables import HUMAN

# libFM's hyper-prior constants: α ~ Gamma(A0/2, B0/2), λ ~ Gamma((AL + n + 1)/2, ...), μ ~ N(M0, 1/(G0 λ))
A0, B0, AL, BL, M0, G0, LAMBDA_W0 = 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1e-6
REFRESH = 10  # sweeps between exact recomputations of e and q
GROUPS = ("player", "map", "source", "features")  # hyper-parameter groups; idx columns are player, map, source


INIT_SHARE = 1 / 16  # the share of the biases' residual variance the initial interactions carry (auto init_std)
BIAS_REG = 5.0  # ridge pseudo-count of the biases fit behind the auto init (BiasesBaseline's default)
# the fewest held-out rows for which the pilot chain chooses the number of sweeps: below it the held-out MSE's own
# sampling sd (~√(2/n) of it: 10 % at 200 rows) exceeds the gains measured from choosing (2–5 %), and on the
# 2 000-row leaderboards (~180 held out) choosing measured 2 % worse than 100 fixed sweeps (RESULTS.md, 2026-12-19)
MIN_TUNE_ROWS = 200
# from this many training rows (and with >= 2 CPUs) the pilot and final chains run at once in two threads
# (``overlap=None``; same samples): below it the threads' Python overhead contends for the GIL
OVERLAP_ROWS = 50_000
STATE_BLOCK = 1 << 16  # rows per block when a parameter state's ŷ and q are computed (_state_parts)


def _noise_rate(y: np.ndarray) -> float:
    """The noise prior's rate β0 on the targets' scale: libFM's β0 = 1 times var(y) (floored)."""
    return B0 * max(float(y.var()) if len(y) > 1 else 1.0, 1e-6)


def _precision_rates(y: np.ndarray, k: int) -> np.ndarray:
    """The rates of the Gamma hyper-priors on the weights' precisions λ, per column of a parameter table
    (k embedding dimensions, then the linear weight), on the targets' scale.

    libFM's rate βλ = 1 is meant for unit-scale targets. Dividing the targets by their sd s divides the linear
    weights by s and the embedding entries by √s (an interaction is a product of two entries), so
    λ ~ Gamma(αλ, βλ) on the standardised model is λ ~ Gamma(αλ, βλ·s) for an embedding entry and
    Gamma(αλ, βλ·s²) for a linear weight here. The targets themselves stay centred, not standardised (that
    made the chain mix slowly on the world's human table: benchmarks/RESULTS.md). With βλ = 1 on [0, 1] scores
    the posterior mean precision is at most (levels + 2) / βλ, which kept the embeddings' prior sd above
    ~0.05 on a leaderboard table of sd 0.035, so 16 free dimensions per one-play player fitted noise."""
    s2 = max(float(y.var()) if len(y) > 1 else 1.0, 1e-12)
    rates = np.full(k + 1, BL * math.sqrt(s2))
    rates[k] = BL * s2
    return rates


def _auto_init_std(y: np.ndarray, players: np.ndarray, maps: np.ndarray, k: int) -> float:
    """The embeddings' initial sd, set so that the initial interactions' variance (k·σ⁴ for two independent
    N(0, σ²) vectors) is ``INIT_SHARE`` of the variance that ridge player + map biases leave unexplained.

    A fixed σ = 0.1 gave interactions of sd 0.04 at k = 16, as large as a near-ceiling leaderboard's whole
    spread (sd 0.035), and the chain needed ~1 000 sweeps to shrink them; starting them small everywhere
    instead (σ ∝ √sd(y)) made the world's table, whose interactions are real, grow them too slowly. Scaling to
    the biases' residual serves both (benchmarks/fm_peers.py, RESULTS.md)."""
    return _initial_state(y, players, maps, k, int(max(players.max(), maps.max())) + 1)[1]


def _initial_state(y: np.ndarray, players: np.ndarray, maps: np.ndarray, k: int, rows: int) -> tuple[np.ndarray, float]:
    """The chain's start: the linear weights of each table row (``rows`` long; players and maps are row
    numbers) at the ridge player + map biases of the centred targets, and the embeddings' initial sd
    (:func:`_auto_init_std`).

    Why start the biases there rather than at zero, as libFM does: with the weights at zero the first draw of
    their prior precision is huge (about levels / (βλ + Σw²) with Σw² = 0 and βλ = var(y)), which pins them
    near zero, and the chain needed 40–80 sweeps to escape: on the world's top 10 per map the posterior mean
    after 20 sweeps still had the MSE of the plain mean (2.1e-2), against 8.2e-3 from the biases' start."""
    bp, bm = ridge_biases(players, maps, y, BIAS_REG)
    b = np.zeros(rows)
    b[: len(bp)] += bp  # bp is zero off the player rows, bm off the map rows
    b[: len(bm)] += bm
    r2 = max(float(np.mean((y - bp[players] - bm[maps]) ** 2)), 1e-12)
    return b, (INIT_SHARE * r2 / k) ** 0.25


class _Field:
    """Group sums and gathers for one one-hot field over the training rows.

    ``sum(v)`` = per-level Σ v over the rows of that level (length n_levels); ``expand(a)`` = a[level of
    each row]. The rows are sorted by the first field, so that field sums contiguous segments
    (``np.add.reduceat``); the others use a CSR level × row indicator matrix (``A @ v`` measured ~2x faster
    than ``np.bincount`` on scattered rows). ``expand`` is ``np.take`` for every field: the same values as
    ``np.repeat`` over the segments, 3.4x faster at 1 M rows and 100 k levels (benchmarks/fm_scale.py)."""

    def __init__(self, local: np.ndarray, n_levels: int, sorted_rows: bool):
        self.local, self.n = local, n_levels
        self.counts = np.bincount(local, minlength=n_levels).astype(float)
        self.sorted = sorted_rows
        if sorted_rows:
            self.present = np.flatnonzero(self.counts > 0)
            self.starts = np.r_[0, np.cumsum(self.counts[self.present])[:-1]].astype(np.int64)
        else:
            m = len(local)
            self.A = sp.csr_matrix((np.ones(m, np.float32), (local, np.arange(m))), shape=(n_levels, m))

    def sum(self, v: np.ndarray) -> np.ndarray:
        if not self.sorted:
            return self.A @ v
        out = np.zeros(self.n)
        out[self.present] = np.add.reduceat(v, self.starts)
        return out

    def expand(self, a: np.ndarray) -> np.ndarray:
        return np.take(a, self.local)


class _Chain:
    """One Gibbs chain's state and its sweep, in the order the sampler draws (see the module docstring).

    A sweep draws α, then each group's (μ, λ), then w0, then per column f of the parameter tables (the k
    embedding dimensions, then the linear weights) each active one-hot field's block and each numeric feature.
    e (n,) and q (k, n) are cached in float32 and recomputed exactly every ``REFRESH`` sweeps."""

    def __init__(
        self, fm: BayesianFMRegressor, idx: np.ndarray, num: np.ndarray, y: np.ndarray, rng: np.random.Generator
    ):
        self.fm, self.rng = fm, rng
        self.noise_b0 = _noise_rate(y)
        self.rates = _precision_rates(y, int(fm.embed_dim))
        order = np.argsort(idx[:, 0], kind="stable")  # rows sorted by player: contiguous segments
        self.idx, self.num, self.y = idx[order], np.ascontiguousarray(num[order]), y[order]
        idx, num, y = self.idx, self.num, self.y
        self.numT = np.ascontiguousarray(num.T, dtype=np.float32)  # (D, n): one contiguous row per feature
        self.k, self.n, self.D = k, n, D = int(fm.embed_dim), len(y), num.shape[1]
        self.slices = slices = fm._field_slices()
        R = slices[1].stop
        biases, auto_std = _initial_state(y, idx[:, 0], idx[:, 1], k, R)
        self.init_std = init_std = float(fm.init_std) if fm.init_std is not None else auto_std
        self.E = E = np.zeros((R, k + 1))
        E[1:, :k] = rng.normal(0, init_std, (R - 1, k))
        E[:, k] = biases
        self.Nf = np.zeros((D, k + 1))
        self.Nf[:, :k] = rng.normal(0, init_std, (D, k))
        # per field: local level of each row, counts; fields with one observed level stay at zero
        self.fields = [
            _Field(idx[:, c] - s.start, s.stop - s.start, sorted_rows=(c == 0)) for c, s in enumerate(slices)
        ]
        self.active = [int((fd.counts > 0).sum()) > 1 for fd in self.fields]
        for c, s in enumerate(slices):
            if not self.active[c]:
                E[s] = 0.0
        self.w0 = 0.0
        self.mu, self.lam = np.zeros((len(GROUPS), k + 1)), np.ones((len(GROUPS), k + 1))
        self.e, self.q = self.exact()
        self.xx = (self.numT * self.numT).sum(1) if D else None
        self.hb, self.tb = np.empty(n, np.float32), np.empty(n, np.float32)  # work buffers: no allocation per step
        self.alpha = float("nan")

    def exact(self) -> tuple[np.ndarray, np.ndarray]:
        """Residuals e (n,) and q (k, n), q[f] = Σ_l v_{l,f} x_l, from the parameters in float64. The sampler
        keeps them in float32 (half the memory traffic) updated incrementally, and recomputes them every
        ``REFRESH`` sweeps so rounding cannot drift."""
        pred, q64 = self.fm._state_parts(self.E, self.Nf, self.w0, self.idx, self.num)
        e64 = self.y - pred
        return e64.astype(np.float32), np.ascontiguousarray(q64.T, dtype=np.float32)

    def sweep(self, it: int) -> None:
        if it and it % REFRESH == 0:
            self.e, self.q = self.exact()
        # noise precision
        self.alpha = self.rng.gamma((A0 + self.n) / 2, 2.0 / (self.noise_b0 + float(np.dot(self.e, self.e))))
        self._hyper()
        # global bias (h = 1)
        prec = self.alpha * self.n + LAMBDA_W0
        new = self.rng.normal(
            self.alpha * (float(self.e.sum(dtype=np.float64)) + self.n * self.w0) / prec, 1.0 / math.sqrt(prec)
        )
        self.e -= np.float32(new - self.w0)
        self.w0 = new
        # linear weights (h = 1 for the active level; h = x_d for a numeric feature), then dimension f
        for f in list(range(self.k)) + [self.k]:
            for c in range(3):
                if self.active[c]:
                    self._field_column(c, f)
            for d in range(self.D):  # numeric features: one at a time
                self._feature(d, f)

    def _hyper(self) -> None:
        """Group hyper-parameters (μ_g, λ_g) for the linear weights and each embedding dimension."""
        E, mu, lam, rng = self.E, self.mu, self.lam, self.rng
        for g, c in enumerate((0, 1, 2, None)):
            if c is None:
                T = self.Nf
            elif not self.active[c]:
                continue
            else:
                T = E[self.slices[c]]
            if self.fm.shared_prior and c == 0 and self.active[1]:  # one prior for players and maps
                T = np.concatenate([T, E[self.slices[1]]])
            elif self.fm.shared_prior and c == 1 and self.active[0]:
                lam[1], mu[1] = lam[0], mu[0]
                continue
            if len(T) == 0:
                continue
            ng = len(T)
            lam[g] = rng.gamma(
                (AL + ng + 1) / 2, 2.0 / (self.rates + ((T - mu[g]) ** 2).sum(0) + G0 * (mu[g] - M0) ** 2)
            )
            mu[g] = rng.normal((T.sum(0) + G0 * M0) / (ng + G0), 1.0 / np.sqrt((ng + G0) * lam[g]))

    def _field_column(self, c: int, f: int) -> None:
        """Draw column f (an embedding dimension, or the linear weight when f = k) of field c's levels at once."""
        s, fd, e, hb, tb, alpha = self.slices[c], self.fields[c], self.e, self.hb, self.tb, self.alpha
        old = self.E[s, f]
        if f == self.k:  # linear weight
            hh = fd.counts
            eh = fd.sum(e) + old * hh
        else:  # embedding dimension f
            np.subtract(self.q[f], fd.expand(old.astype(np.float32)), out=hb)  # h = q_f − v_f
            hh = fd.sum(np.multiply(hb, hb, out=tb))
            eh = fd.sum(np.multiply(e, hb, out=tb)) + old * hh
        prec = alpha * hh + self.lam[c, f]
        new = (alpha * eh + self.mu[c, f] * self.lam[c, f]) / prec + self.rng.standard_normal(fd.n) / np.sqrt(prec)
        dl = fd.expand((new - old).astype(np.float32))
        if f == self.k:
            e -= dl
        else:
            e -= np.multiply(dl, hb, out=tb)
            self.q[f] += dl
        self.E[s, f] = new

    def _feature(self, d: int, f: int) -> None:
        """Draw column f of numeric feature d (its linear weight when f = k)."""
        x, old, k, q = self.numT[d], self.Nf[d, f], self.k, self.q
        h = x if f == k else x * (q[f] - x * old)
        hh = self.xx[d] if f == k else float(h @ h)
        prec = self.alpha * hh + self.lam[3, f]
        new = self.rng.normal(
            (self.alpha * (float(self.e @ h) + old * hh) + self.mu[3, f] * self.lam[3, f]) / prec, 1.0 / math.sqrt(prec)
        )
        self.e -= np.float32(new - old) * h
        if f < k:
            q[f] += np.float32(new - old) * x
        self.Nf[d, f] = new


class BayesianFMRegressor(BaseEstimator, RegressorMixin):
    """Bayesian FM over (player, map, source flag [, numeric features]) → score in [0, 1], fitted by Gibbs sampling.

    ``fit(X, y=None)``: X a DataFrame with ``player_id``, ``map_id``, optional ``source`` (default human) and
    the ``features`` columns; y defaults to ``X["score"]``. ``predict(X)`` uses X's ``source`` if present,
    else human; unknown player/map IDs give NaN (``unknown="ignore"``: they contribute nothing).
    At most ``n_iter`` Gibbs sweeps (``n_epochs_`` says how many ran: a pilot chain on ``1 - tune_fraction`` of
    the human rows chooses, ``pilot_mse_`` its held-out MSE per sweep count, ``val_mse_`` the chosen one's), the
    first ``burn_in`` (default a fifth) discarded.

    >>> import pandas as pd
    >>> X = pd.DataFrame({"player_id": ["a", "a", "b"], "map_id": ["m", "n", "m"], "score": [.9, .5, .8]})
    >>> fm = BayesianFMRegressor(embed_dim=2, n_iter=20).fit(X)
    >>> fm.predict(X).shape, bool(((fm.predict(X) >= 0) & (fm.predict(X) <= 1)).all())
    ((3,), True)
    >>> fm.predict(pd.DataFrame({"player_id": ["zz"], "map_id": ["m"]}))   # unknown player
    array([nan])
    """

    def __init__(
        self,
        embed_dim: int = 16,
        n_iter: int = 100,
        burn_in: int | None = None,
        max_samples: int = 40,
        init_std: float | None = None,
        shared_prior: bool = True,
        features: tuple | None = None,
        tune_fraction: float | None = 0.1,
        unknown: str = "nan",
        seed: int = 0,
        device: str | None = None,
        verbose: bool = False,
        overlap: bool | None = None,
    ):
        self.embed_dim = embed_dim
        self.n_iter = n_iter
        self.burn_in = burn_in
        self.max_samples = max_samples
        self.init_std = init_std
        self.shared_prior = shared_prior
        self.features = features
        self.tune_fraction = tune_fraction
        self.unknown = unknown
        self.seed = seed
        self.device = device
        self.verbose = verbose
        self.overlap = overlap

    # the ID <-> table-row bookkeeping and input encoding are exactly FMRegressor's
    rows_of = FMRegressor.rows_of
    _encode = FMRegressor._encode
    knows = FMRegressor.knows
    _require_fitted = FMRegressor._require_fitted

    def is_fitted(self) -> bool:
        return hasattr(self, "samples_")

    def _check_params(self):
        if int(self.embed_dim) < 1:
            raise ValueError(f"embed_dim: expected >= 1, got {self.embed_dim}")
        if self.init_std is not None and not float(self.init_std) > 0:
            raise ValueError(f"init_std: expected > 0 or None (auto), got {self.init_std}")
        if int(self.n_iter) < 1 or int(self.max_samples) < 1:
            raise ValueError(f"n_iter and max_samples: expected >= 1, got {self.n_iter}, {self.max_samples}")
        if self.burn_in is not None and not (0 <= int(self.burn_in) < int(self.n_iter)):
            raise ValueError(f"burn_in: expected in [0, n_iter), got {self.burn_in}")
        if self.tune_fraction is not None and not 0 < float(self.tune_fraction) < 1:
            raise ValueError(f"tune_fraction: expected in (0, 1) or None, got {self.tune_fraction}")
        if self.unknown not in ("nan", "ignore"):
            raise ValueError(f"unknown: expected 'nan' or 'ignore', got {self.unknown!r}")

    def _field_slices(self) -> list[slice]:
        """Rows of table E per idx column (player, map, source); E = [unknown | players | sources | maps]."""
        P, S, R = len(self.players_), len(self.sources_), 1 + len(self.players_) + len(self.sources_) + len(self.maps_)
        return [slice(1, P + 1), slice(P + S + 1, R), slice(P + 1, P + S + 1)]

    # ----- training -----
    def fit(self, X: pd.DataFrame, y=None) -> BayesianFMRegressor:
        """Run the Gibbs sampler on rows X (see class docstring) and keep the post-burn-in samples; first, unless
        ``tune_fraction`` is None or the table is too small, a pilot chain chooses the number of sweeps
        (:meth:`_tune_sweeps`). Returns self."""
        self._check_params()
        t0 = time.perf_counter()
        y = np.asarray(X["score"] if y is None else y, dtype=np.float64)
        if len(y) != len(X) or len(X) == 0:
            raise TableError(f"expected {len(X)} > 0 targets, got {len(y)}", field="score")
        if not np.isfinite(y).all():
            raise TableError("targets must be finite", field="score")
        self.device_ = "cpu"
        idx, num = self._encode(X, fit=True)
        # centred targets, and the priors on the targets' scale (_noise_rate, _precision_rates). Standardising
        # the targets instead (until 2026-12-14) made every prior relatively stronger and the chain mixed slowly
        # on the world's 100 k-row human table (0.01287 vs 0.00999 MSE at 100 sweeps; benchmarks/RESULTS.md).
        self.y_mean_, self.y_scale_ = float(y.mean()), 1.0
        y = y - self.y_mean_
        rng = np.random.default_rng(int(self.seed))
        if self._overlaps(len(y)):
            n_iter, keep, rmse, active, init_std = self._overlapped(idx, num, y, rng)
        else:
            n_iter, self.pilot_mse_ = self._tune_sweeps(idx, num, y)
            burn = n_iter // 5 if self.burn_in is None else int(self.burn_in)
            keep, e, _, active, init_std = self._sample(idx, num, y, n_iter, burn, rng)
            rmse = float(math.sqrt(e @ e / len(e)))
        self.init_std_ = init_std
        self.samples_ = {key: np.stack(v) for key, v in keep.items()}
        self.active_ = np.array(active)
        self.n_epochs_ = n_iter  # sweeps (the experiment records n_epochs_ for every FM)
        self.n_samples_ = len(keep["E"])
        self.val_mse_ = float("nan") if self.pilot_mse_ is None else float(self.pilot_mse_[n_iter])
        self.residual_var_ = float(np.mean(1.0 / self.samples_["alpha"])) * self.y_scale_**2
        self.train_rmse_ = rmse * self.y_scale_
        self.fit_seconds_ = time.perf_counter() - t0
        return self

    def _overlaps(self, n_rows: int) -> bool:
        """Whether :meth:`fit` runs the pilot chain and the final chain at once (:meth:`_overlapped`)."""
        if self.tune_fraction is None or self.overlap is False:
            return False
        return bool(self.overlap) or (n_rows >= OVERLAP_ROWS and len(os.sched_getaffinity(0)) >= 2)

    def _overlapped(self, idx: np.ndarray, num: np.ndarray, y: np.ndarray, rng: np.random.Generator):
        """The pilot chain (this thread) and the final chain (a second thread) at once: the final chain runs
        until the pilot has chosen t sweeps, keeping every state from the earliest burn-in any t can have, and
        then keeps the states a chain of exactly t sweeps keeps. Same samples, bit for bit, as pilot then final
        (a chain's draws do not depend on its length), in about the time of one chain on two cores: NumPy
        releases the GIL in its array loops. Costs the memory of up to ``n_iter`` stored states.
        Returns (t, kept states, training RMSE after sweep t, active fields, initial sd)."""
        n_iter = int(self.n_iter)
        burn0 = None if self.burn_in is None else int(self.burn_in)
        lo = burn0 if burn0 is not None else max(1, n_iter // 5) // 5  # the pilot's t >= max(1, n_iter // 5)
        stop_at, out = [n_iter], {}

        def final():
            try:
                out["chain"] = self._sample(idx, num, y, n_iter, None, rng, keep_from=lo, stop=lambda: stop_at[0])
            except BaseException as exc:  # re-raised in the caller's thread below
                out["error"] = exc

        worker = threading.Thread(target=final, name="psp-bayes-final", daemon=True)
        worker.start()
        t = 0  # a failing pilot stops the final chain at its next sweep
        try:
            t, self.pilot_mse_ = self._tune_sweeps(idx, num, y)
        finally:
            stop_at[0] = t
            worker.join()
        if "error" in out:
            raise out["error"]
        allkeep, _, _, active, init_std = out["chain"]
        burn = t // 5 if burn0 is None else burn0
        stride = max(1, math.ceil((t - burn) / int(self.max_samples)))
        kept = range(burn - lo, t - lo, stride)
        keep = {key: [v[i] for i in kept] for key, v in allkeep.items() if key != "rmse"}
        return t, keep, allkeep["rmse"][t - 1], active, init_std

    def _tune_sweeps(self, idx: np.ndarray, num: np.ndarray, y: np.ndarray):
        """The number of sweeps, chosen on a pilot chain: ``tune_fraction`` of the human rows (drawn with the
        seed) are held out, the sampler runs ``n_iter`` sweeps on the rest, and after every sweep t the held-out
        MSE of the posterior mean over sweeps [burn(t), t) is recorded; the t ≤ ``n_iter`` with the lowest MSE
        wins. Returns (t, the MSE per t with inf below the first candidate), or (``n_iter``, None) when tuning
        is off or fewer than ``MIN_TUNE_ROWS`` held-out rows have a player and map seen by the pilot.

        Why: on tables with ~10 rows per player and map the posterior itself overfits. On the world's top 10
        per map the posterior noise sd falls from 0.07 to 0.02 over 600 sweeps while the test MSE of the
        posterior mean rises from 8.1e-3 (40 sweeps) to 9.2e-3; myFM does the same (8.3e-3 at 40, 8.8e-3 at
        600), so the best fixed sweep count depends on the table (benchmarks/RESULTS.md, 2026-12-19)."""
        n_iter = int(self.n_iter)
        if self.tune_fraction is None:
            return n_iter, None
        rng = np.random.default_rng([int(self.seed), 1])
        human = np.flatnonzero(idx[:, 2] == int(self.rows_of("source", [HUMAN])[0]))
        held = human[rng.random(len(human)) < float(self.tune_fraction)]
        rest = np.setdiff1d(np.arange(len(y)), held)
        seen = np.isin(idx[held, 0], idx[rest, 0]) & np.isin(idx[held, 1], idx[rest, 1])
        held = held[seen]
        if len(held) < MIN_TUNE_ROWS:
            return n_iter, None
        vi, vn, vy = idx[held], num[held], y[held] + self.y_mean_
        preds = []

        def record(E, Nf, w0):
            preds.append(self._predict_state(E, Nf, w0, vi, vn))

        burn0 = 0 if self.burn_in is None else int(self.burn_in)
        self._sample(idx[rest], num[rest], y[rest], n_iter, n_iter, rng, monitor=record)
        cs = np.cumsum(np.stack(preds), 0)
        mse = np.full(n_iter + 1, np.inf)
        first = max(burn0 + 1, n_iter // 5)
        for t in range(first, n_iter + 1):
            b = t // 5 if self.burn_in is None else burn0
            mean = (cs[t - 1] - (cs[b - 1] if b else 0.0)) / (t - b)
            mse[t] = float(np.mean((np.clip(mean + self.y_mean_, 0.0, 1.0) - vy) ** 2))
        return int(np.argmin(mse)), mse

    def _sample(
        self,
        idx: np.ndarray,
        num: np.ndarray,
        y: np.ndarray,
        n_iter: int,
        burn: int | None,
        rng: np.random.Generator,
        monitor=None,
        keep_from: int | None = None,
        stop=None,
    ):
        """Gibbs-sample the model on rows (idx, num, centred y) for ``n_iter`` sweeps; keep (thinned) the states
        after ``burn`` and call ``monitor(E, Nf, w0)`` after every sweep if given. Returns (kept states, final
        residuals, last α, which fields are active, the initial embedding sd).

        ``keep_from`` (the overlapped final chain of :meth:`fit`): keep every state from that sweep on instead
        of thinning, record the training RMSE after every sweep (``keep["rmse"]``), and stop before sweep
        ``stop()`` (read before each sweep: the pilot chain sets it when it has chosen). The draws of a sweep do
        not depend on ``n_iter``, so a chain of t sweeps is the first t sweeps of a longer one."""
        chain = _Chain(self, idx, num, y, rng)
        stride = max(1, math.ceil((n_iter - (burn or 0)) / int(self.max_samples)))
        keep = {key: [] for key in ("E", "N", "w0", "alpha", "mu", "lam")} | (
            {"rmse": []} if keep_from is not None else {}
        )
        for it in range(n_iter):
            if stop is not None and it >= stop():
                break
            chain.sweep(it)
            if monitor is None and (
                it >= keep_from if keep_from is not None else it >= burn and (it - burn) % stride == 0
            ):
                for key, val in (
                    ("E", chain.E),
                    ("N", chain.Nf),
                    ("w0", chain.w0),
                    ("alpha", chain.alpha),
                    ("mu", chain.mu),
                    ("lam", chain.lam),
                ):
                    keep[key].append(np.array(val, dtype=np.float32 if key in ("E", "N") else np.float64))
            if keep_from is not None:
                keep["rmse"].append(float(math.sqrt(chain.e @ chain.e / chain.n)))
            if monitor is not None:
                monitor(chain.E, chain.Nf, chain.w0)
            if self.verbose and (it + 1) % 10 == 0:
                print(
                    f"sweep {it + 1}: train rmse {math.sqrt(chain.e @ chain.e / chain.n) * self.y_scale_:.5f}, "
                    f"noise sd {self.y_scale_ / math.sqrt(chain.alpha):.5f}"
                )
        return keep, chain.e, chain.alpha, chain.active, chain.init_std

    @staticmethod
    def _predict_state(E, Nf, w0, idx, num, active=(True, True, True)) -> np.ndarray:
        """ŷ of one parameter state (unclipped). E (R, k+1), Nf (D, k+1), idx (B, 3), num (B, D)."""
        return BayesianFMRegressor._state_parts(E, Nf, w0, idx, num)[0]

    @staticmethod
    def _state_parts(E, Nf, w0, idx, num) -> tuple[np.ndarray, np.ndarray]:
        """(ŷ unclipped, q) of one parameter state, q (B, k) = Σ_l v_l x_l: one gather of E serves both (the
        sampler's exact recomputation needs both; gathering twice cost a sweep's time every ``REFRESH``).
        Rows go in blocks of ``STATE_BLOCK``: each row's arithmetic is the same, and the (B, 3, k+1) gather of
        a block stays in cache — at 1 M rows 6.5x faster than one gather of them all, and 1 GB less memory."""
        if len(idx) <= STATE_BLOCK:
            return BayesianFMRegressor._state_block(E, Nf, w0, idx, num)
        parts = [
            BayesianFMRegressor._state_block(E, Nf, w0, idx[a : a + STATE_BLOCK], num[a : a + STATE_BLOCK])
            for a in range(0, len(idx), STATE_BLOCK)
        ]
        return np.concatenate([p for p, _ in parts]), np.concatenate([q for _, q in parts])

    @staticmethod
    def _state_block(E, Nf, w0, idx, num) -> tuple[np.ndarray, np.ndarray]:
        k = E.shape[1] - 1
        g = E[idx]  # (B, 3, k+1)
        lin = w0 + g[..., k].sum(1)
        s, sq = g[..., :k].sum(1), (g[..., :k] ** 2).sum((1, 2))
        if num.shape[1]:
            lin = lin + num @ Nf[:, k]
            s = s + num @ Nf[:, :k]
            sq = sq + (num * num) @ (Nf[:, :k] ** 2).sum(1)
        return lin + 0.5 * ((s * s).sum(1) - sq), s

    # ----- inference -----
    def predict_dist(self, X: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
        """(posterior predictive mean clipped to [0, 1], spread of ŷ over the samples); NaN for unknown IDs
        (unless unknown='ignore')."""
        self._require_fitted()
        idx, num = self._encode(X)
        sm = self.samples_
        tot, tot2 = np.zeros(len(X)), np.zeros(len(X))
        for i in range(len(sm["E"])):
            p = self._predict_state(sm["E"][i].astype(np.float64), sm["N"][i].astype(np.float64), sm["w0"][i], idx, num)
            tot += p
            tot2 += p * p
        S = len(sm["E"])
        mean = tot / S
        std = np.sqrt(np.maximum(tot2 / S - mean * mean, 0.0)) * self.y_scale_
        mean = self.y_mean_ + self.y_scale_ * mean
        mean = np.clip(mean, 0.0, 1.0)
        if self.unknown == "nan":
            bad = (idx[:, 0] == 0) | (idx[:, 1] == 0)
            mean[bad], std[bad] = np.nan, np.nan
        return mean, std

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        """Posterior predictive mean score in [0, 1]; NaN where the player or map is unknown."""
        return self.predict_dist(X)[0]

    # ----- fold-in of new maps -----
    def fold_in_maps(
        self, X: pd.DataFrame, y=None, n_iter: int = 20, max_epochs: int | None = None
    ) -> BayesianFMRegressor:
        """Sample embeddings for maps new to the model from their rows (typically synthetic), every other
        parameter frozen: for each stored sample, ``n_iter`` Gibbs sweeps over the new maps' parameters only,
        conditional on that sample (its α and map-group hyper-parameters). ``max_epochs`` is accepted for
        FMRegressor compatibility and ignored. Rows of known maps are ignored. Returns self."""
        self._require_fitted()
        y = (np.asarray(X["score"] if y is None else y, dtype=np.float64) - self.y_mean_) / self.y_scale_
        new_mask = ~np.isin(X["map_id"].astype(str).to_numpy(), self.maps_)
        if not new_mask.any():
            return self
        X, y = X[new_mask], y[new_mask]
        new_ids = np.array(sorted(X["map_id"].astype(str).unique()))
        R0 = self.samples_["E"].shape[1]
        self.maps_ = np.concatenate([self.maps_, new_ids])  # appended: existing rows keep their numbers
        idx, num = self._encode(X)
        lc = idx[:, 1] - R0  # local level among the new maps
        nl, k = len(new_ids), self.samples_["E"].shape[2] - 1
        rng = np.random.default_rng(int(self.seed) + 7)
        sm = self.samples_
        S = len(sm["E"])
        E_all = np.concatenate([sm["E"], np.zeros((S, nl, k + 1), np.float32)], 1)
        cnt = np.bincount(lc, minlength=nl).astype(float)
        for i in range(S):
            E = E_all[i].astype(np.float64)
            alpha, mu, lam = sm["alpha"][i], sm["mu"][i][1], sm["lam"][i][1]
            E[R0:] = mu + rng.standard_normal((nl, k + 1)) / np.sqrt(lam)
            e = y - self._predict_state(E, sm["N"][i].astype(np.float64), sm["w0"][i], idx, num)
            q = (
                E[idx[:, 0], :k]
                + E[idx[:, 1], :k]
                + E[idx[:, 2], :k]
                + (num @ sm["N"][i][:, :k] if num.shape[1] else 0.0)
            )
            for _ in range(int(n_iter)):
                for f in list(range(k)) + [k]:
                    old = E[R0:, f]
                    if f == k:
                        hh, eh = cnt, np.bincount(lc, e, nl) + old * cnt
                    else:
                        h = q[:, f] - old[lc]
                        hh = np.bincount(lc, h * h, nl)
                        eh = np.bincount(lc, e * h, nl) + old * hh
                    prec = alpha * hh + lam[f]
                    new = (alpha * eh + mu[f] * lam[f]) / prec + rng.standard_normal(nl) / np.sqrt(prec)
                    dl = (new - old)[lc]
                    if f == k:
                        e -= dl
                    else:
                        e -= dl * h
                        q[:, f] += dl
                    E[R0:, f] = new
            E_all[i] = E.astype(np.float32)
        self.samples_ = dict(sm, E=E_all)
        self.fold_in_epochs_ = int(n_iter)
        return self

    # ----- persistence -----
    def save(self, path: str | Path) -> Path:
        """Write the fitted model (config, vocabularies, stored samples) atomically with ``torch.save``."""
        self._require_fitted()
        state = saved_state(
            self,
            ("residual_var_", "n_epochs_", "fit_seconds_", "n_samples_", "train_rmse_", "y_mean_", "y_scale_"),
            kind="bayes",
            active=[bool(a) for a in self.active_],
            samples={k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in self.samples_.items()},
        )
        with atomic_path(path) as tmp:
            torch.save(state, tmp)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, device: str | None = None) -> BayesianFMRegressor:
        """Read a model written by :meth:`save` (``device`` accepted for parity; the model runs on the CPU)."""
        state = torch.load(path, map_location="cpu", weights_only=True)
        if state.get("kind") != "bayes":
            raise TableError("not a BayesianFMRegressor file", file=path, hint="load it with FMRegressor.load")
        cfg = dict(state["config"])
        cfg["features"] = tuple(cfg["features"]) if cfg.get("features") else None
        model = cls(**cfg)
        model.device_ = "cpu"
        model.players_, model.maps_ = np.array(state["players"]), np.array(state["maps"])
        model.sources_ = np.array(state["sources"])
        model.samples_ = {k: v.numpy() for k, v in state["samples"].items()}
        model.active_ = np.array(state["active"])
        model.y_mean_, model.y_scale_ = 0.0, 1.0  # files written before targets were standardised
        for k, v in state["extras"].items():
            setattr(model, k, int(v) if k in ("n_epochs_", "n_samples_") else v)
        model.val_mse_ = float("nan")
        if state["features"]:
            model.feature_mean_, model.feature_scale_ = (np.array(a) for a in state["features"])
        return model
