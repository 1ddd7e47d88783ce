"""A second-order factorization machine (PyTorch) over one-hot fields + numeric map features.

Fields: ``player``, ``map`` and the ``source`` flag (human, K, P) are one-hot; optional numeric map features
(difficulty, n_notes, nps, ...) are standardised and enter as real-valued features. The prediction is the
general second-order FM

    ŷ = w0 + Σ_i w_i x_i + Σ_{i<j} <v_i, v_j> x_i x_j

so the flag shifts scores (``w_flag``) and interacts with players and maps (``<v_flag, v_player>``); the
paper's ``z_player·z_map + w0 + w_player + w_map`` is the special case. Human predictions use flag = human.

Training (paper defaults): embedding 16, batch 512, dropout 0.5 on the gathered embeddings and linear
weights, Adam with decoupled weight decay (lr 3e-4, wd 0.1), squared error, early stopping on a random
validation slice of the training rows (the best epoch's weights are kept), predictions clipped to [0, 1].

Weight decay is *lazy*: only the player/map/flag rows present in a batch are updated and decayed (their Adam
moments too, with per-row bias correction). Dense AdamW would shrink the embedding of every absent row on
every step, so a rarely-seen map would be decayed towards zero ~n_batches times per epoch while receiving a
gradient only once; ``lazy=False`` gives the dense behaviour (``benchmarks/fm_speed.py`` times both; a unit
test shows the shrinkage). Options beyond the paper (off by default): ``dropout_linear`` (a separate rate for
the linear weights), ``l2``/``l2_linear`` (per-occurrence L2 on the gathered rows), ``lr_decays``
(reduce-on-plateau cuts before stopping); ``psp.experiment.PRESETS["tuned"]`` uses them.

Implementation: all one-hot rows live in one table ``E`` (rows: unknown | players | sources | maps), each
row = embedding (k) + linear weight (1); a step gathers the batch's unique rows, computes closed-form
gradients (:func:`fm_grad`) and updates only those rows. CPU fits use one thread (``n_threads``): the
batches are too small for more to help.

``FMRegressor`` follows the scikit-learn estimator contract: hyper-parameters in ``__init__`` (stored, not
used), ``fit`` returns ``self``, learned state ends in ``_``, predicting before ``fit`` raises
:class:`NotFittedError`, unknown player/map IDs give NaN (or, with ``unknown="ignore"``, contribute nothing).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import NotFittedError as _SkNotFitted

from generator.errors import PspError, TableError
from generator.io import atomic_path
from psp.errors import NotFittedError as _PspNotFitted
from psp.tables import HUMAN, SOURCES


class NotFittedError(_PspNotFitted, _SkNotFitted):
    """Raised when an estimator is used before ``fit`` (both a PspError and sklearn's NotFittedError)."""


def default_device(device: str | None = None) -> torch.device:
    """``device`` if given, else CUDA when available, else CPU."""
    if device:
        try:
            dev = torch.device(device)
        except RuntimeError:
            raise PspError(f"unknown device {device!r}; expected cpu, cuda or cuda:N", field="device") from None
        if dev.type == "cuda" and not torch.cuda.is_available():
            raise PspError("CUDA was requested but is not available here", field="device", hint="use --device cpu")
        return dev
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


class _LazyAdam:
    """Adam with decoupled weight decay applied only to the rows that a batch touched.

    ``step(param, rows, grad)`` updates ``param[rows]`` from ``grad`` (same rows), keeping per-row moments and
    per-row step counts for bias correction. Dense parameters pass ``rows=None``.
    """

    def __init__(
        self, params: dict[str, torch.Tensor], lr: float, weight_decay: float, no_decay=(), betas=(0.9, 0.999), eps=1e-8
    ):
        self.lr, self.wd, self.b1, self.b2, self.eps = lr, weight_decay, betas[0], betas[1], eps
        self.no_decay = set(no_decay)
        self.m = {k: torch.zeros_like(v) for k, v in params.items()}
        self.v = {k: torch.zeros_like(v) for k, v in params.items()}
        self.t = {k: torch.zeros(max(1, v.shape[0]) if v.dim() else 1, device=v.device) for k, v in params.items()}

    @torch.no_grad()
    def step(self, name: str, param: torch.Tensor, grad: torch.Tensor, rows: torch.Tensor | None = None):
        m, v, t = self.m[name], self.v[name], self.t[name]
        if rows is None:  # dense parameter: one step counter
            t += 1
            m.mul_(self.b1).add_(grad, alpha=1 - self.b1)
            v.mul_(self.b2).addcmul_(grad, grad, value=1 - self.b2)
            mhat, vhat = m / (1 - self.b1 ** t[0]), v / (1 - self.b2 ** t[0])
            if name not in self.no_decay:
                param.mul_(1 - self.lr * self.wd)
            param.sub_(self.lr * mhat / (vhat.sqrt() + self.eps))
            return
        tr = t[rows] + 1  # (U,)
        t[rows] = tr
        mr = m[rows].mul_(self.b1).add_(grad, alpha=1 - self.b1)  # (U, ...) copies
        vr = v[rows].mul_(self.b2).addcmul_(grad, grad, value=1 - self.b2)
        m[rows], v[rows] = mr, vr
        shape = (-1,) + (1,) * (param.dim() - 1)
        mhat = mr / (1 - self.b1**tr).view(shape)
        vhat = vr / (1 - self.b2**tr).view(shape)
        p = param[rows]
        if name not in self.no_decay:
            p = p * (1 - self.lr * self.wd)
        param[rows] = p - self.lr * mhat / (vhat.sqrt() + self.eps)


@contextlib.contextmanager
def _threads(n: int | None):
    """Run with ``n`` torch CPU threads (restored after). FM batches are tiny (512 × 3 × k): extra threads
    only add synchronisation, which on a loaded 2-core machine made steps ~10× slower (measured)."""
    if not n:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(old)


def fm_forward(
    e: torch.Tensor,
    lin: torch.Tensor,
    num: torch.Tensor | None,
    w0: torch.Tensor,
    w_num: torch.Tensor | None,
    v_num: torch.Tensor | None,
) -> torch.Tensor:
    """Pure FM maths. e (B, F, k) gathered one-hot embeddings, lin (B, F) their linear weights,
    num (B, D) numeric features with weights w_num (D,) and embeddings v_num (D, k). Returns (B,)."""
    if num is not None and num.shape[1]:
        e = torch.cat([e, num[:, :, None] * v_num[None]], 1)  # (B, F+D, k)
        lin_sum = lin.sum(1) + num @ w_num  # (B,)
    else:
        lin_sum = lin.sum(1)
    s = e.sum(1)  # (B, k)
    pair = 0.5 * (s * s - (e * e).sum(1)).sum(1)  # (B,)
    return w0 + lin_sum + pair


def fm_grad(
    rows: torch.Tensor,
    inv: torch.Tensor,
    scale: torch.Tensor | None,
    num: torch.Tensor | None,
    w0: torch.Tensor,
    N: torch.Tensor,
    y: torch.Tensor,
    l2: float = 0.0,
    l2_linear: float = 0.0,
):
    """Closed-form gradients of one batch's loss (no autograd: ~2x fewer kernel launches per step).

    rows (U, k+1): the table rows the batch touches (embedding | linear weight); inv (B, F) which row each
    field of each example uses; scale (B, F, k+1) dropout mask already divided by the keep rate (or None);
    num (B, D) numeric features with their table N (D, k+1); y (B,).
    loss = mean (ŷ − y)² + l2 · mean Σ_f ‖v_f‖² + l2_linear · mean Σ_f w_f²  (over the dropped-out values).
    Uses ∂ŷ/∂v_f = s − v_f (s = Σ_f v_f) and ∂ŷ/∂w_f = 1. Returns (d rows, d w0, d N).
    """
    B, F = inv.shape
    k = rows.shape[1] - 1
    g = rows[inv]  # (B, F, k+1)
    if scale is not None:
        g = g * scale
    e, lin = g[..., :k], g[..., k]  # (B, F, k), (B, F)
    s = e.sum(1)  # (B, k)
    sq = (e * e).sum((1, 2))  # (B,)
    pred = w0 + lin.sum(1)
    if num is not None:
        Vn, wn = N[:, :k], N[:, k]  # (D, k), (D,)
        en = num @ Vn  # (B, k)
        s = s + en
        sq = sq + (num * num) @ (Vn * Vn).sum(1)
        pred = pred + num @ wn
    pred = pred + 0.5 * ((s * s).sum(1) - sq)  # (B,)
    d = 2.0 * (pred - y) / B  # (B,)
    dg = torch.empty_like(g)
    dg[..., :k] = d[:, None, None] * (s[:, None, :] - e)
    dg[..., k] = d[:, None]
    if l2 > 0:
        dg[..., :k] += (2.0 * l2 / B) * e
    if l2_linear > 0:
        dg[..., k] += (2.0 * l2_linear / B) * lin
    if scale is not None:
        dg = dg * scale
    d_rows = torch.zeros_like(rows).index_add_(0, inv.reshape(-1), dg.reshape(B * F, k + 1))  # (U, k+1)
    dN = None
    if num is not None:
        dnum = num * d[:, None]  # (B, D)
        dV = dnum.T @ s - ((num * dnum).sum(0))[:, None] * Vn  # (D, k)
        dN = torch.cat([dV, dnum.sum(0)[:, None]], 1)  # (D, k+1)
    return d_rows, d.sum(), dN


@dataclass
class _Step:
    """What every mini-batch step of one training run shares: the tensors, the optimiser, the trainable rows
    and the dropout draw."""

    idx: torch.Tensor  # (n, 3) table rows of player, source, map
    num: torch.Tensor | None  # (n, F) numeric features, None without any
    y: torch.Tensor  # (n,)
    opt: _LazyAdam
    first_row: int  # rows below it stay frozen
    all_rows: torch.Tensor  # the trainable rows (dense AdamW)
    dense_names: list[str]  # the dense parameters that train: w0, N
    rate: torch.Tensor  # (k+1,) dropout rate per column
    keep_scale: torch.Tensor  # (k+1,) 1 / (1 - rate)
    drop: bool
    dgen: torch.Generator  # the dropout draws


class FMRegressor(BaseEstimator, RegressorMixin):
    """Factorization machine over (player, map, source flag [, numeric features]) → score in [0, 1].

    ``fit(X, y=None)``: X a DataFrame with ``player_id``, ``map_id``, optional ``source`` (default human) and
    the ``features`` columns; y defaults to ``X["score"]``. ``predict(X)`` uses X's ``source`` if present,
    else human. See the module docstring for the model and the training rule.

    >>> import pandas as pd
    >>> X = pd.DataFrame({"player_id": ["a", "a", "b"], "map_id": ["m", "n", "m"], "score": [.9, .5, .8]})
    >>> fm = FMRegressor(embed_dim=2, max_epochs=2, device="cpu").fit(X)
    >>> fm.predict(X).shape, bool(((fm.predict(X) >= 0) & (fm.predict(X) <= 1)).all())
    ((3,), True)
    >>> fm.predict(pd.DataFrame({"player_id": ["zz"], "map_id": ["m"]}))   # unknown player
    array([nan])
    """

    def __init__(
        self,
        embed_dim: int = 16,
        batch_size: int = 512,
        dropout: float = 0.5,
        lr: float = 3e-4,
        weight_decay: float = 0.1,
        dropout_linear: float | None = None,
        max_epochs: int = 200,
        patience: int = 10,
        val_fraction: float = 0.1,
        init_std: float = 0.01,
        l2: float = 0.0,
        l2_linear: float = 0.0,
        lr_decays: int = 0,
        lr_decay_factor: float = 0.3,
        features: tuple | None = None,
        lazy: bool = True,
        unknown: str = "nan",
        seed: int = 0,
        device: str | None = None,
        n_threads: int | None = 1,
        verbose: bool = False,
    ):
        self.embed_dim = embed_dim
        self.batch_size = batch_size
        self.dropout = dropout
        self.lr = lr
        self.weight_decay = weight_decay
        self.dropout_linear = dropout_linear
        self.max_epochs = max_epochs
        self.patience = patience
        self.val_fraction = val_fraction
        self.init_std = init_std
        self.l2 = l2
        self.l2_linear = l2_linear
        self.lr_decays = lr_decays
        self.lr_decay_factor = lr_decay_factor
        self.features = features
        self.lazy = lazy
        self.unknown = unknown
        self.seed = seed
        self.device = device
        self.n_threads = n_threads
        self.verbose = verbose

    # ----- bookkeeping: IDs <-> rows of one table E = [unknown | players | sources | maps (| folded-in maps)] -----
    def _check_params(self):
        if int(self.embed_dim) < 1:
            raise ValueError(f"embed_dim: expected >= 1, got {self.embed_dim}")
        for name in ("dropout", "val_fraction"):
            if not (0 <= getattr(self, name) < 1):
                raise ValueError(f"{name}: expected in [0, 1), got {getattr(self, name)}")
        if self.unknown not in ("nan", "ignore"):
            raise ValueError(f"unknown: expected 'nan' or 'ignore', got {self.unknown!r}")

    def _p_linear(self) -> float:
        return self.dropout if self.dropout_linear is None else self.dropout_linear

    def is_fitted(self) -> bool:
        return hasattr(self, "params_")

    def _require_fitted(self):
        if not self.is_fitted():
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet; call fit(X) first")

    def rows_of(self, field: str, ids) -> np.ndarray:
        """Row numbers in the parameter table ``params_["E"]`` of the given IDs (0 = unknown, all-zero row).

        Each row holds the embedding (first ``embed_dim`` columns) and the linear weight (last column)."""
        ids = np.asarray(ids, dtype=str)
        P, S = len(self.players_), len(self.sources_)
        if field == "player_id":
            return _lookup(self.players_, ids)
        if field == "source":
            pos = _lookup(self.sources_, ids)
            return np.where(pos > 0, P + pos, 0)
        if field == "map_id":
            pos = _lookup(self.maps_, ids)
            return np.where(pos > 0, P + S + pos, 0)
        raise ValueError(f"field: expected player_id, map_id or source, got {field!r}")

    def _encode(self, X: pd.DataFrame, fit: bool = False):
        """(B, 3) table rows of (player, map, source) + (B, D) standardised numeric features."""
        for col in ("player_id", "map_id"):
            if col not in X.columns:
                raise TableError(f"missing column {col}", field=col)
        if fit:
            self.players_ = np.array(sorted(X["player_id"].astype(str).unique()))
            self.maps_ = np.array(sorted(X["map_id"].astype(str).unique()))
        src = X["source"].astype(str).to_numpy() if "source" in X.columns else np.full(len(X), HUMAN)
        if fit:  # any other source (oracle, a registered psp.sources one) gets a flag only when trained on, so
            # other fits stay unchanged; the tables' loaders have checked each source's name
            self.sources_ = np.array(SOURCES + tuple(sorted(set(src) - set(SOURCES))))
        si = self.rows_of("source", src)
        if (si == 0).any():
            raise TableError(f"unknown source {src[si == 0][0]!r}; allowed: {', '.join(self.sources_)}", field="source")
        idx = np.stack(
            [
                self.rows_of("player_id", X["player_id"].astype(str).to_numpy()),
                self.rows_of("map_id", X["map_id"].astype(str).to_numpy()),
                si,
            ],
            1,
        )
        feats = list(self.features or ())
        if not feats:
            return idx, np.zeros((len(X), 0))
        missing = [c for c in feats if c not in X.columns]
        if missing:
            raise TableError(f"missing feature column {missing[0]}", field=missing[0])
        num = X[feats].to_numpy(float)
        if fit:
            self.feature_mean_ = np.nan_to_num(np.nanmean(num, 0)) if len(num) else np.zeros(len(feats))
            sd = np.nan_to_num(np.nanstd(num, 0)) if len(num) else np.ones(len(feats))
            self.feature_scale_ = np.where(sd > 0, sd, 1.0)
        return idx, np.nan_to_num((num - self.feature_mean_) / self.feature_scale_)

    # ----- training -----
    def fit(self, X: pd.DataFrame, y=None) -> FMRegressor:
        """Learn from rows X (see class docstring). Returns self."""
        self._check_params()
        t0 = time.perf_counter()
        y = np.asarray(X["score"] if y is None else y, dtype=np.float32)
        if len(y) != len(X) or len(X) == 0:
            raise TableError(f"expected {len(X)} > 0 targets, got {len(y)}", field="score")
        dev = default_device(self.device)
        self.device_ = str(dev)
        idx, num = self._encode(X, fit=True)
        k = int(self.embed_dim)
        gen = torch.Generator().manual_seed(int(self.seed))
        n_rows = 1 + len(self.players_) + len(self.sources_) + len(self.maps_)
        E = torch.cat([torch.randn(n_rows, k, generator=gen) * self.init_std, torch.zeros(n_rows, 1)], 1)
        E[0] = 0  # the unknown row stays zero
        N = torch.cat([torch.randn(num.shape[1], k, generator=gen) * self.init_std, torch.zeros(num.shape[1], 1)], 1)
        self.params_ = {"E": E.to(dev), "N": N.to(dev), "w0": torch.tensor(float(np.mean(y)), device=dev)}
        with _threads(self.n_threads):
            self._train(idx, num, y, first_row=1, dense=True, gen=gen)
        self.fit_seconds_ = time.perf_counter() - t0
        return self

    def _train(self, idx, num, y, first_row: int, dense: bool, gen: torch.Generator, max_epochs: int | None = None):
        """Mini-batch training with lazy AdamW and early stopping on a validation slice.

        Only table rows >= ``first_row`` train (1: all but the unknown row; fold-in: the new maps); ``dense``
        says whether w0 and the numeric-feature weights train too.
        """
        dev = torch.device(self.device_)
        p = self.params_
        n = len(y)
        perm = torch.randperm(n, generator=gen).numpy()
        n_val = int(round(self.val_fraction * n)) if n >= 10 else 0
        val, tr = perm[:n_val], perm[n_val:]
        T = lambda a, dt: torch.as_tensor(a, dtype=dt, device=dev)  # noqa: E731
        idx_t, num_t, y_t = T(idx, torch.long), T(num, torch.float32), T(y, torch.float32)
        tr_t, val_t = T(tr, torch.long), T(val, torch.long)
        has_num = num.shape[1] > 0
        dense_names = [q for q in ("w0", "N") if dense and (q == "w0" or has_num)]
        opt = _LazyAdam(p, self.lr, self.weight_decay, no_decay=("w0",))
        k = p["E"].shape[1] - 1
        # per-column dropout rate: embeddings, then the linear weight
        rate = torch.tensor([float(self.dropout)] * k + [self._p_linear()], device=dev)  # (k+1,)
        step = _Step(
            idx_t,
            num_t if has_num else None,
            y_t,
            opt,
            first_row,
            torch.arange(first_row, p["E"].shape[0], device=dev),
            dense_names,
            rate,
            1 / (1 - rate),
            self.dropout > 0 or self._p_linear() > 0,
            torch.Generator(device=dev).manual_seed(int(self.seed) + 1),
        )
        best, best_state, bad_epochs, history, n_decays = math.inf, None, 0, [], 0
        epoch = -1
        for epoch in range(int(self.max_epochs if max_epochs is None else max_epochs)):
            order = tr_t[torch.randperm(len(tr_t), generator=gen).to(dev)]
            self._epoch(order, step)
            if n_val:
                vm = float(((self._predict_idx(idx_t[val_t], num_t[val_t]) - y_t[val_t]) ** 2).mean())
                history.append(vm)
                if vm < best - 1e-7:
                    best, bad_epochs = vm, 0
                    best_state = {q: v.clone() for q, v in p.items()}
                else:
                    bad_epochs += 1
                    if bad_epochs >= self.patience:
                        if n_decays >= self.lr_decays:
                            break
                        # reduce-on-plateau: resume from the best weights with a smaller step
                        n_decays, bad_epochs = n_decays + 1, 0
                        opt.lr *= self.lr_decay_factor
                        p.update({q: v.clone() for q, v in best_state.items()})
            if self.verbose:
                print(f"epoch {epoch + 1}: val mse {history[-1] if history else float('nan'):.5f}")
        if best_state is not None:
            p.update(best_state)
        self.n_epochs_ = epoch + 1
        self.history_ = history
        self.val_mse_ = best if n_val else float("nan")
        if n_val:
            self._residual_var(idx_t, num_t, y_t, val_t)
        elif not hasattr(self, "residual_var_"):
            self.residual_var_ = float("nan")

    def _residual_var(self, idx_t, num_t, y_t, val_t) -> None:
        """Residual variance on the human validation rows (all validation rows when none are human)."""
        human = idx_t[val_t][:, 2] == int(self.rows_of("source", [HUMAN])[0])
        sel = val_t[human] if bool(human.any()) else val_t
        r = self._predict_idx(idx_t[sel], num_t[sel]) - y_t[sel]
        self.residual_var_ = float((r**2).mean())

    def _epoch(self, order: torch.Tensor, st: _Step) -> None:
        """One pass over the training rows in ``order``, a mini-batch at a time: FM gradients with dropout on the
        batch's unique rows, lazy (or dense) AdamW steps on the trainable rows, then w0 and N."""
        p, bs = self.params_, int(self.batch_size)
        k = p["E"].shape[1] - 1
        for b0 in range(0, len(order), bs):
            bi = order[b0 : b0 + bs]
            uniq, inv = torch.unique(st.idx[bi], return_inverse=True)  # (U,), (B, 3)
            scale = None
            if st.drop:
                scale = (
                    torch.rand((len(bi), 3, k + 1), generator=st.dgen, device=bi.device) >= st.rate
                ) * st.keep_scale
            gE, gw0, gN = fm_grad(
                p["E"][uniq],
                inv,
                scale,
                st.num[bi] if st.num is not None else None,
                p["w0"],
                p["N"],
                st.y[bi],
                self.l2,
                self.l2_linear,
            )
            grads = {"w0": gw0, "N": gN}
            if self.lazy:
                keep = uniq >= st.first_row
                if not bool(keep.all()):
                    uniq, gE = uniq[keep], gE[keep]
                if len(uniq):
                    st.opt.step("E", p["E"], gE, uniq)
            else:  # dense AdamW: every trainable row's moments and decay move on every step
                full = torch.zeros((len(st.all_rows), k + 1), device=bi.device)
                keep = uniq >= st.first_row
                full[uniq[keep] - st.first_row] = gE[keep]
                st.opt.step("E", p["E"], full, st.all_rows)
            for q in st.dense_names:
                st.opt.step(q, p[q], grads[q])

    @torch.no_grad()
    def _predict_idx(self, idx: torch.Tensor, num: torch.Tensor) -> torch.Tensor:
        p = self.params_
        k = p["E"].shape[1] - 1
        g = p["E"][idx]  # (B, 3, k+1)
        return fm_forward(
            g[..., :k], g[..., k], num if num.shape[1] else None, p["w0"], p["N"][:, k], p["N"][:, :k]
        ).clamp(0, 1)

    # ----- inference -----
    def predict(self, X: pd.DataFrame) -> np.ndarray:
        """Predicted scores in [0, 1]; NaN where the player or map is unknown (unless unknown='ignore')."""
        self._require_fitted()
        idx, num = self._encode(X)
        dev = torch.device(self.device_)
        out = np.empty(len(X), dtype=np.float64)
        with _threads(self.n_threads):
            for b0 in range(0, len(X), 65536):
                sl = slice(b0, b0 + 65536)
                out[sl] = (
                    self._predict_idx(
                        torch.as_tensor(idx[sl], device=dev), torch.as_tensor(num[sl], dtype=torch.float32, device=dev)
                    )
                    .cpu()
                    .numpy()
                )
        if self.unknown == "nan":
            out[(idx[:, 0] == 0) | (idx[:, 1] == 0)] = np.nan
        return out

    def knows(self, player_ids: Iterable[str] = (), map_ids: Iterable[str] = ()) -> tuple[np.ndarray, np.ndarray]:
        """Boolean arrays: which of the given player and map IDs the model has embeddings for."""
        self._require_fitted()
        return self.rows_of("player_id", list(player_ids)) > 0, self.rows_of("map_id", list(map_ids)) > 0

    # ----- fold-in of new maps -----
    def fold_in_maps(self, X: pd.DataFrame, y=None, max_epochs: int = 100) -> FMRegressor:
        """Learn embeddings for maps that are new to the model from their rows (typically synthetic), with
        every other parameter frozen. Rows of already-known maps in X are ignored. Returns self."""
        self._require_fitted()
        y = np.asarray(X["score"] if y is None else y, dtype=np.float32)
        new = ~np.isin(X["map_id"].astype(str).to_numpy(), self.maps_)
        if not new.any():
            return self
        X, y = X[new], y[new]
        new_ids = np.array(sorted(X["map_id"].astype(str).unique()))
        first = self.params_["E"].shape[0]
        self.maps_ = np.concatenate([self.maps_, new_ids])  # appended: existing rows keep their numbers
        dev = torch.device(self.device_)
        gen = torch.Generator().manual_seed(int(self.seed) + 7)
        k = self.params_["E"].shape[1] - 1
        rows = torch.cat([torch.randn(len(new_ids), k, generator=gen) * self.init_std, torch.zeros(len(new_ids), 1)], 1)
        self.params_["E"] = torch.cat([self.params_["E"], rows.to(dev)])
        idx, num = self._encode(X)
        kept = {a: getattr(self, a) for a in ("residual_var_", "val_mse_", "n_epochs_", "history_") if hasattr(self, a)}
        with _threads(self.n_threads):
            self._train(idx, num, y, first_row=first, dense=False, gen=gen, max_epochs=max_epochs)
        self.fold_in_epochs_ = self.n_epochs_
        self.__dict__.update(kept)
        return self

    # ----- persistence -----
    def save(self, path: str | Path) -> Path:
        """Write the fitted model (config, vocabularies, tensors) atomically with ``torch.save``."""
        self._require_fitted()
        state = saved_state(
            self,
            ("val_mse_", "residual_var_", "n_epochs_", "fit_seconds_"),
            params={k: v.detach().cpu() for k, v in self.params_.items()},
        )
        with atomic_path(path) as tmp:
            torch.save(state, tmp)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, device: str | None = None) -> FMRegressor:
        """Read a model written by :meth:`save` (onto ``device``, default CUDA when available)."""
        state = torch.load(path, map_location="cpu", weights_only=True)
        cfg = dict(state["config"])
        cfg["features"] = tuple(cfg["features"]) if cfg.get("features") else None
        model = cls(**cfg)
        dev = default_device(device or None)
        model.device_ = str(dev)
        model.players_ = np.array(state["players"])
        model.maps_ = np.array(state["maps"])
        model.sources_ = np.array(state["sources"])
        model.params_ = {k: v.to(dev) for k, v in state["params"].items()}
        for k, v in state["extras"].items():
            setattr(model, k, int(v) if k == "n_epochs_" else v)
        if state["features"]:
            model.feature_mean_, model.feature_scale_ = (np.array(a) for a in state["features"])
        return model


def saved_state(model, extras: tuple[str, ...], **fields) -> dict:
    """What a fitted FM's file holds in common — hyper-parameters, vocabularies, fitted figures named by
    ``extras``, feature scaling — plus the model's own ``fields`` (its weights or samples)."""
    cfg = {k: (list(v) if isinstance(v, tuple) else v) for k, v in model.get_params().items()}
    return dict(
        config=cfg,
        players=[str(x) for x in model.players_],
        maps=[str(x) for x in model.maps_],
        sources=[str(x) for x in model.sources_],
        extras={k: float(getattr(model, k)) for k in extras if hasattr(model, k)},
        features=([float(x) for x in model.feature_mean_], [float(x) for x in model.feature_scale_])
        if model.features
        else None,
        **fields,
    )


def _lookup(vocab: np.ndarray, values: np.ndarray) -> np.ndarray:
    """1-based positions of ``values`` in ``vocab`` (0 where absent). vocab need not be sorted."""
    if len(vocab) == 0:
        return np.zeros(len(values), dtype=np.int64)
    order = np.argsort(vocab, kind="stable")
    sv = vocab[order]
    pos = np.searchsorted(sv, values)
    pos = np.clip(pos, 0, len(sv) - 1)
    found = sv[pos] == values
    return np.where(found, order[pos] + 1, 0).astype(np.int64)
