"""Recommend maps: rank the maps a player has not played by the chance of scoring in a band (or by predicted
score), with uncertainty.

A recommender is an ensemble of FMs fitted on all rows (human + synthetic) with different seeds
(:func:`fit_recommender` writes it to a folder), either SGD FMs (``model="sgd"``) or Bayesian FMs
(``model="bayes"``, :mod:`psp.fm_bayes`). For a (player, map) the prediction is the ensemble mean and
``y_std`` the spread over the ensemble; for Bayesian FMs the spread also includes each model's posterior
spread over its Gibbs samples (total variance = variance of the model means + mean posterior variance), so a
single Bayesian model already gives an uncertainty. ``band=(lo, hi)`` adds ``p_band``: the probability that the player's
score lands in [lo, hi] under a Gaussian with the ensemble mean and variance ``y_std² + residual variance``
(the residual variance is the models' mean squared error on their human validation rows), so the band
probability reflects both model disagreement and the noise of a single play. A band edge at 0 or 1 counts as
open (scores are clipped there).

Cold start: a brand-new map has no rows; :func:`fold_in` learns its embedding from its synthetic rows (the
generator's agents on it) with the rest of every model frozen. Without any rows it cannot be predicted and
:func:`map_status` says it needs simulation.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from generator.errors import TableError, WorkspaceError
from psp.fm_kinds import fm_class, kind_of
from psp.tables import HUMAN

__all__ = ["Ensemble", "fit_recommender", "recommend", "check_player", "fold_in", "map_status", "band_probability"]


@dataclass
class Ensemble:
    """FMs of one configuration fitted with different seeds, plus the human pairs they saw (``played``)."""

    models: list
    played: pd.DataFrame  # player_id, map_id of human rows
    features: pd.DataFrame | None = None  # numeric map features indexed by map_id (if the models use them)

    @property
    def players(self) -> np.ndarray:
        return self.models[0].players_

    @property
    def maps(self) -> np.ndarray:
        return self.models[0].maps_

    def predict(self, X: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, float]:
        """(mean, std over models, mean residual variance) for human rows X."""
        if self.features is not None:
            X = X.merge(self.features, left_on="map_id", right_index=True, how="left")
        dists = [m.predict_dist(X) if hasattr(m, "predict_dist") else (m.predict(X), None) for m in self.models]
        preds = np.stack([d[0] for d in dists])  # (models, rows)
        var = preds.var(0)
        within = [d[1] for d in dists if d[1] is not None]
        if within:  # Bayesian: posterior spread too
            var = var + np.mean(np.stack(within) ** 2, 0)
        resid = float(np.nanmean([getattr(m, "residual_var_", np.nan) for m in self.models]))
        return preds.mean(0), np.sqrt(var), resid

    def save(self, directory: str | Path) -> Path:
        """Write models, played pairs and features into ``directory`` (replaced as a whole, atomically)."""
        directory = Path(directory)
        directory.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
        try:
            for i, m in enumerate(self.models):
                m.save(tmp / f"model_{i}.pt")
            self.played.to_csv(tmp / "played.csv", index=False)
            if self.features is not None:
                self.features.to_csv(tmp / "features.csv")
            kind = kind_of(self.models[0])
            (tmp / "ensemble.json").write_text(
                json.dumps(dict(n_models=len(self.models), model=kind, seeds=[int(m.seed) for m in self.models])) + "\n"
            )
            old = directory.with_name(f".{directory.name}.old")
            if directory.exists():
                os.replace(directory, old)
            os.replace(tmp, directory)
            if old.exists():
                shutil.rmtree(old)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
        return directory

    @classmethod
    def load(cls, directory: str | Path, device: str | None = None) -> Ensemble:
        directory = Path(directory)
        info = directory / "ensemble.json"
        if not info.exists():
            raise WorkspaceError(
                "no recommender model here",
                file=directory,
                hint="run `psp fit --workspace WS` first (it fits WS/fit/recommender/)",
            )
        meta = json.loads(info.read_text())
        fm_cls = fm_class(meta.get("model", "sgd"))
        models = [fm_cls.load(directory / f"model_{i}.pt", device=device) for i in range(meta["n_models"])]
        played = pd.read_csv(directory / "played.csv", dtype={"player_id": str, "map_id": str})
        feats = directory / "features.csv"
        features = pd.read_csv(feats, dtype={"map_id": str}).set_index("map_id") if feats.exists() else None
        return cls(models, played, features)


def fit_recommender(
    rows: pd.DataFrame,
    seeds: Iterable[int] = (0, 1, 2),
    fm_params: dict | None = None,
    features: pd.DataFrame | None = None,
    device: str | None = None,
    progress: bool = False,
    model: str = "sgd",
) -> Ensemble:
    """Fit one FM per seed on all ``rows`` (human + synthetic, flagged by ``source``); ``model`` is ``sgd``
    (:class:`FMRegressor`) or ``bayes`` (:class:`BayesianFMRegressor`)."""
    cls = fm_class(model)
    params = dict(fm_params or {})
    params.pop("seed", None)
    device = params.pop("device", None) if device is None else device
    params.pop("device", None)
    X = rows if features is None else rows.merge(features, left_on="map_id", right_index=True, how="left")
    feat = tuple(features.columns) if features is not None else None
    models = [
        cls(**params, seed=int(s), features=feat, device=device).fit(X)
        for s in tqdm(list(seeds), desc="recommender", unit="model", disable=not progress)
    ]
    human = rows[rows["source"] == HUMAN] if "source" in rows.columns else rows
    return Ensemble(models, human[["player_id", "map_id"]].drop_duplicates().reset_index(drop=True), features)


def band_probability(mean: np.ndarray, var: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """P(lo ≤ score ≤ hi) for Gaussian(mean, var); an edge at 0 or 1 is open (clipped scores pile up there)."""
    sd = np.sqrt(np.maximum(var, 1e-12))
    cdf = lambda z: 0.5 * (1 + np.vectorize(math.erf)(z / math.sqrt(2)))  # noqa: E731
    upper = np.ones_like(mean) if hi >= 1 else cdf((hi - mean) / sd)
    lower = np.zeros_like(mean) if lo <= 0 else cdf((lo - mean) / sd)
    return np.clip(upper - lower, 0, 1)


def _check_band(band) -> tuple[float, float] | None:
    if band is None:
        return None
    lo, hi = (float(b) for b in band)
    if not (0 <= lo < hi <= 1):
        raise TableError(f"expected a band 0 <= LO < HI <= 1, got {lo},{hi}", field="band")
    return lo, hi


def check_player(ens: Ensemble, player_id, field: str = "player_id") -> str:
    """``player_id`` as a string; a TableError with examples of known ids when the ensemble has no rows for it."""
    player_id = str(player_id)
    if player_id not in set(ens.players):
        examples = ", ".join(list(ens.players[:3]))
        raise TableError(
            f"unknown player {player_id!r}: the model has no rows for this player",
            field=field,
            hint=f"known players look like {examples} ({len(ens.players)} in all)",
        )
    return player_id


def recommend(
    model_or_dir,
    player_id: str,
    top: int | None = 10,
    band: tuple[float, float] | None = None,
    maps: Iterable[str] | None = None,
    include_played: bool = False,
    by: str | None = None,
) -> pd.DataFrame:
    """Rank maps for ``player_id``: by ``p_band`` (the probability of scoring in ``band``) when a band is given,
    else by predicted score.

    Ranking by predicted score alone puts the easiest maps first; a band is the target that makes a ranking
    personal (maps where this player should land in it), so with a band the predicted score only breaks ties.
    ``model_or_dir``: an :class:`Ensemble` or a folder written by :meth:`Ensemble.save` (e.g. ``WS/fit/recommender``).
    ``maps``: candidate map IDs (default: every map the models know); maps the player has played are left out
    unless ``include_played``. ``by``: ``"band"`` or ``"score"`` overrides the order (default: band when a band is
    given). Returns a DataFrame with columns ``map_id, y_pred, y_std, p_band`` (``p_band`` is
    NaN without ``band``), sorted best first, at most ``top`` rows.
    Raises TableError for an unknown player or map (fold unknown maps in first, see :func:`fold_in`).
    """
    ens = model_or_dir if isinstance(model_or_dir, Ensemble) else Ensemble.load(model_or_dir)
    band = _check_band(band)
    by = by or ("band" if band is not None else "score")
    if by not in ("band", "score") or (by == "band" and band is None):
        raise TableError(
            f"cannot rank by {by!r}{' without a band' if by == 'band' else ''}",
            field="by",
            hint="by='score', or by='band' with band=(lo, hi)",
        )
    player_id = check_player(ens, player_id)
    cands = np.array(ens.maps if maps is None else [str(m) for m in maps])
    unknown = cands[~np.isin(cands, ens.maps)]
    if len(unknown):
        raise TableError(
            f"unknown map {str(unknown[0])!r}: no rows for it in the model",
            field="map_id",
            hint="simulate agents on it and fold it in (psp recommend --maps DIR)",
        )
    if not include_played:
        played = ens.played.loc[ens.played["player_id"] == player_id, "map_id"].to_numpy()
        cands = cands[~np.isin(cands, played)]
    X = pd.DataFrame({"player_id": player_id, "map_id": cands, "source": HUMAN})
    mean, std, resid = ens.predict(X) if len(X) else (np.zeros(0), np.zeros(0), np.nan)
    out = pd.DataFrame({"map_id": cands, "y_pred": mean, "y_std": std, "p_band": np.nan})
    if band is not None and len(out):
        out["p_band"] = band_probability(mean, std**2 + (0 if np.isnan(resid) else resid), *band)
    keys = ["p_band", "y_pred", "map_id"] if by == "band" else ["y_pred", "map_id"]
    out = out.sort_values(keys, ascending=[False] * (len(keys) - 1) + [True], kind="stable").reset_index(drop=True)
    return out if top is None else out.head(int(top))


def map_status(ens: Ensemble, map_ids: Iterable[str], synthetic: pd.DataFrame | None) -> pd.DataFrame:
    """For each map: ``known`` (in the model), ``fold_in`` (new, but has synthetic rows) or
    ``needs_simulation`` (no rows at all: the generator must simulate agents on it first)."""
    map_ids = [str(m) for m in map_ids]
    have = set(synthetic["map_id"].astype(str)) if synthetic is not None and len(synthetic) else set()
    known = set(ens.maps)
    status = ["known" if m in known else "fold_in" if m in have else "needs_simulation" for m in map_ids]
    return pd.DataFrame({"map_id": map_ids, "status": status})


def fold_in(ens: Ensemble, rows: pd.DataFrame, max_epochs: int = 100) -> Ensemble:
    """Learn embeddings of new maps in ``rows`` (synthetic rows of agents on them), rest frozen, in every
    model of the ensemble. Returns the same ensemble (models updated in place)."""
    if ens.features is not None:
        rows = rows.merge(ens.features, left_on="map_id", right_index=True, how="left")
    for m in ens.models:
        m.fold_in_maps(rows, max_epochs=max_epochs)
    return ens
