"""Baselines with the same estimator API as the FM: Mean, player+map biases (regularised ALS), Player Sim, and
the two a leaderboard user would try first on maps nobody has scored (issue 24): player bias only, and player
bias + a regressor on the map file's features.

All take a DataFrame of rows (``player_id``, ``map_id``, ``score`` [, ``source``]); they learn from the human
rows only (Mean, Biases, PlayerBias, MapFeatures) or look up synthetic rows (Player Sim). In Biases, unknown IDs
give NaN unless ``unknown="ignore"`` (their bias then counts as 0); PlayerBias and MapFeatures are made for new
maps, so an unknown player counts as bias 0 unless ``unknown="nan"``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.ensemble import HistGradientBoostingRegressor
from sklearn.impute import SimpleImputer
from sklearn.linear_model import Ridge
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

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


def ridge_biases(
    players: np.ndarray, maps: np.ndarray, y: np.ndarray, reg: float = 5.0, n_iter: int = 20
) -> tuple[np.ndarray, np.ndarray]:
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

    def fit(self, X: pd.DataFrame, y=None) -> MeanBaseline:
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

    def fit(self, X: pd.DataFrame, y=None) -> BiasesBaseline:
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

    def fit(self, X: pd.DataFrame, y=None) -> PlayerSim:
        rows = X[X["source"] == self.source] if "source" in X.columns else X
        s = rows.groupby(["player_id", "map_id"])["score"].mean()
        self.lookup_ = s
        self.mean_ = float(s.mean()) if len(s) else float("nan")
        return self

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        self._require_fitted()
        key = pd.MultiIndex.from_arrays([X["player_id"].astype(str), X["map_id"].astype(str)])
        return self.lookup_.reindex(key).to_numpy(dtype=float)


class PlayerBiasBaseline(BiasesBaseline):
    """ŷ = μ + b_player: what a leaderboard says about a player, nothing about the map (a new map has no bias).

    The player biases are fitted jointly with map biases (:meth:`BiasesBaseline.fit`), so a player who plays hard
    maps is not read as a weak one; prediction then leaves the map bias out, for every map, known or new (the map
    biases stay for MapFeaturesBaseline and diagnostics). An unknown player predicts μ (``unknown="nan"``: NaN)."""

    def __init__(self, reg: float = 5.0, n_iter: int = 20, unknown: str = "ignore"):
        super().__init__(reg, n_iter, unknown)

    def _player_part(self, X: pd.DataFrame) -> np.ndarray:
        bp, known = _gather(self.players_, self.player_bias_, X["player_id"].astype(str).to_numpy())
        if self.unknown == "nan":
            bp = np.where(known, bp, np.nan)
        return bp

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        self._require_fitted()
        return np.clip(self.mean_ + self._player_part(X), 0, 1)


REGRESSORS = ("ridge", "hgb")


def _regressor(kind: str, seed: int):
    """``ridge``: median-imputed, standardised ridge (alpha 1); ``hgb``: scikit-learn's histogram gradient
    boosting, shallow and slow-learning for tables of tens to thousands of maps (NaN handled natively).

    Neither is tuned: alpha 1 on standardised features is scikit-learn's default scale, and the boosting settings
    (200 rounds at 0.05, depth 3, ≥ 5 maps a leaf) keep a few hundred maps from being memorised. Ridge is the
    default because it scored lower held-out-map MSE than boosting on 9 of 10 seeds over a 4 201-play world and
    its top-10 cut (benchmarks/leaderboard_baselines.py), at a hundredth of the time."""
    if kind == "ridge":
        return make_pipeline(SimpleImputer(strategy="median"), StandardScaler(), Ridge(alpha=1.0))
    if kind == "hgb":
        return HistGradientBoostingRegressor(
            max_iter=200,
            learning_rate=0.05,
            max_depth=3,
            min_samples_leaf=5,
            l2_regularization=1.0,
            early_stopping=False,
            random_state=int(seed),
        )
    raise TableError(f"unknown regressor {kind!r}; expected one of {', '.join(REGRESSORS)}", field="regressor")


class MapFeaturesBaseline(PlayerBiasBaseline):
    """ŷ = μ + b_player + g(features of the map): player bias plus a scikit-learn regressor on what the map file
    says (``psp.mapfeatures``), so a map nobody has scored gets a difficulty from its notes.

    Fitting: μ, player and map biases as in :class:`PlayerBiasBaseline`; each training map's target is its mean
    residual after μ and the player biases (the map's own difficulty, unshrunk), and ``g`` is fitted to those
    targets weighted by the map's number of plays. ``g`` predicts every map, known or new — the map's identity
    is not a feature. ``features``: a frame indexed by map_id (numeric columns; NaN allowed) holding every map
    fitted or predicted; a map without a row is a TableError naming it. ``regressor``: ``ridge`` or ``hgb``
    (:func:`_regressor`); ``seed`` seeds the regressor."""

    def __init__(
        self,
        features: pd.DataFrame | None = None,
        regressor: str = "ridge",
        reg: float = 5.0,
        n_iter: int = 20,
        unknown: str = "ignore",
        seed: int = 0,
    ):
        super().__init__(reg=reg, n_iter=n_iter, unknown=unknown)
        self.features = features
        self.regressor = regressor
        self.seed = seed

    def _rows(self, map_ids: np.ndarray) -> np.ndarray:
        f = self.features
        if f is None:
            raise TableError("MapFeaturesBaseline needs map features (a frame indexed by map_id)", field="features")
        missing = [str(m) for m in pd.unique(map_ids) if m not in f.index]
        if missing:
            raise TableError(
                f"no map features for map {missing[0]!r} ({len(missing)} map(s) without a row)",
                field="map_id",
                hint="compute them with psp.mapfeatures.workspace_map_features",
            )
        return f.loc[map_ids].to_numpy(dtype=float)

    def fit(self, X: pd.DataFrame, y=None) -> MapFeaturesBaseline:
        super().fit(X, y)
        Xh, yh = _human(X, y)
        resid = yh - self.mean_ - self._player_part(Xh)
        per_map = pd.DataFrame({"map_id": Xh["map_id"].astype(str).to_numpy(), "r": resid}).groupby("map_id")["r"]
        target, weight = per_map.mean(), per_map.size()
        self.columns_ = list(self.features.columns) if self.features is not None else []
        self.model_ = _regressor(self.regressor, self.seed).fit(
            self._rows(target.index.to_numpy()), target.to_numpy(), **_weight_kw(self.regressor, weight.to_numpy())
        )
        return self

    def map_effect(self, map_ids) -> np.ndarray:
        """g(features) of each map: its predicted difficulty offset."""
        self._require_fitted()
        return self.model_.predict(self._rows(np.asarray(map_ids, dtype=str)))

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        self._require_fitted()
        return np.clip(self.mean_ + self._player_part(X) + self.map_effect(X["map_id"].astype(str).to_numpy()), 0, 1)


def _weight_kw(kind: str, weight: np.ndarray) -> dict:
    """sample_weight in the form each regressor's fit takes it (a pipeline routes it to its last step)."""
    return {"ridge__sample_weight": weight} if kind == "ridge" else {"sample_weight": weight}


def _gather(vocab: np.ndarray, values: np.ndarray, ids: np.ndarray):
    pos = np.clip(np.searchsorted(vocab, ids), 0, max(len(vocab) - 1, 0))
    known = (vocab[pos] == ids) if len(vocab) else np.zeros(len(ids), bool)
    return np.where(known, values[pos] if len(vocab) else 0.0, 0.0), known
