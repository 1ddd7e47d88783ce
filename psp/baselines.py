"""Baselines with the same estimator API as the FM: Mean, player+map biases (regularised ALS), Player Sim.

All take a DataFrame of rows (``player_id``, ``map_id``, ``score`` [, ``source``]); they learn from the human
rows only (Mean and Biases) or look up synthetic rows (Player Sim). Unknown IDs give NaN unless
``unknown="ignore"`` (their bias then counts as 0).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator, RegressorMixin

from generator.errors import TableError
from psp.fm import NotFittedError
from psp.tables import HUMAN


def _human(X: pd.DataFrame, y=None) -> tuple[pd.DataFrame, np.ndarray]:
    y = np.asarray(X["score"] if y is None else y, dtype=float)
    if "source" in X.columns:
        keep = (X["source"] == HUMAN).to_numpy()
        X, y = X[keep], y[keep]
    if len(X) == 0:
        raise TableError("no human rows to fit on", field="source")
    return X, y


def ridge_biases(players: np.ndarray, maps: np.ndarray, y: np.ndarray, reg: float = 5.0,
                 n_iter: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Player and map biases of centred targets ``y`` by alternating ridge updates: each update is the exact
    minimiser of Σ(y − b_p − b_m)² + reg·(Σb_p² + Σb_m²) in one block given the other, so the loss falls
    monotonically. ``players``/``maps`` are integer levels (0 … n−1) of each row."""
    n_p, n_m = int(players.max()) + 1, int(maps.max()) + 1
    bp, bm = np.zeros(n_p), np.zeros(n_m)
    cnt_p = np.bincount(players, minlength=n_p) + reg
    cnt_m = np.bincount(maps, minlength=n_m) + reg
    for _ in range(int(n_iter)):
        bp = np.bincount(players, y - bm[maps], minlength=n_p) / cnt_p
        bm = np.bincount(maps, y - bp[players], minlength=n_m) / cnt_m
    return bp, bm


class _Base(BaseEstimator, RegressorMixin):
    def is_fitted(self) -> bool:
        return hasattr(self, "mean_")

    def _require_fitted(self):
        if not self.is_fitted():
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet; call fit(X) first")


class MeanBaseline(_Base):
    """Predicts the mean human score of the training rows (the paper's "Mean of R")."""

    def fit(self, X: pd.DataFrame, y=None) -> "MeanBaseline":
        _, y = _human(X, y)
        self.mean_ = float(np.mean(y))
        return self

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        self._require_fitted()
        return np.full(len(X), self.mean_)


class BiasesBaseline(_Base):
    """ŷ = μ + b_player + b_map, fitted by alternating ridge updates (:func:`ridge_biases`) with penalty ``reg``;
    ``n_iter`` sweeps suffice on score tables (converges fast)."""

    def __init__(self, reg: float = 5.0, n_iter: int = 20, unknown: str = "nan"):
        self.reg = reg
        self.n_iter = n_iter
        self.unknown = unknown

    def fit(self, X: pd.DataFrame, y=None) -> "BiasesBaseline":
        X, y = _human(X, y)
        pc, pi = np.unique(X["player_id"].astype(str).to_numpy(), return_inverse=True)
        mc, mi = np.unique(X["map_id"].astype(str).to_numpy(), return_inverse=True)
        mu = float(np.mean(y))
        bp, bm = ridge_biases(pi, mi, y - mu, self.reg, self.n_iter)
        self.mean_, self.players_, self.maps_ = mu, pc, mc
        self.player_bias_, self.map_bias_ = bp, bm
        return self

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        self._require_fitted()
        bp, kp = _gather(self.players_, self.player_bias_, X["player_id"].astype(str).to_numpy())
        bm, km = _gather(self.maps_, self.map_bias_, X["map_id"].astype(str).to_numpy())
        out = np.clip(self.mean_ + bp + bm, 0, 1)
        if self.unknown == "nan":
            out[~(kp & km)] = np.nan
        return out


class PlayerSim(_Base):
    """Uses the synthetic score of the same (player, map) pair from ``source`` directly as the prediction.

    ``fit`` takes the synthetic rows (any table; rows of other sources are ignored). Pairs without a
    synthetic row predict NaN.
    """

    def __init__(self, source: str = "K"):
        self.source = source

    def fit(self, X: pd.DataFrame, y=None) -> "PlayerSim":
        rows = X[X["source"] == self.source] if "source" in X.columns else X
        s = rows.groupby(["player_id", "map_id"])["score"].mean()
        self.lookup_ = s
        self.mean_ = float(s.mean()) if len(s) else float("nan")
        return self

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        self._require_fitted()
        key = pd.MultiIndex.from_arrays([X["player_id"].astype(str), X["map_id"].astype(str)])
        return self.lookup_.reindex(key).to_numpy(dtype=float)


def _gather(vocab: np.ndarray, values: np.ndarray, ids: np.ndarray):
    pos = np.clip(np.searchsorted(vocab, ids), 0, max(len(vocab) - 1, 0))
    known = (vocab[pos] == ids) if len(vocab) else np.zeros(len(ids), bool)
    return np.where(known, values[pos] if len(vocab) else 0.0, 0.0), known
