"""The FM kinds by name: the one place where ``psp fit``, experiments and the recommender turn a kind
(``"sgd"``, ``"bayes"``) into a class and a fitted model back into its kind."""

from __future__ import annotations

from generator.errors import TableError
from psp.fm import FMRegressor
from psp.fm_bayes import BayesianFMRegressor

FM_KINDS = {"sgd": FMRegressor, "bayes": BayesianFMRegressor}


def fm_class(kind: str):
    """The estimator class of ``kind``; a TableError naming the known kinds otherwise."""
    try:
        return FM_KINDS[kind]
    except KeyError:
        raise TableError(f"unknown FM model {kind!r}; expected one of {', '.join(FM_KINDS)}", field="model") from None


def kind_of(model) -> str:
    """The kind name of a fitted FM."""
    for kind, cls in FM_KINDS.items():
        if type(model) is cls:
            return kind
    raise TypeError(f"not an FM of a known kind: {type(model).__name__}")
