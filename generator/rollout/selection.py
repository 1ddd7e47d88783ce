"""Selection rules: which of a chunk's candidates a rollout keeps, and whose rows count as predictions.

``best`` keeps the candidate of the highest TorchSaber window reward (the paper's rule); ``argmax`` draws one
candidate, the codes' most likely (a diagnostic); ``skill`` keeps the candidate at the player's skill quantile
among the candidates ordered by reward — the quantile being the mean percentile of the exemplar plays' scores
on their maps (``grid.JobMaker.skill``), so a weak player's rollout keeps weaker candidates and a strong
player's the best. Best-of-n plays every player near the ceiling; skill-matched rows keep the spread between
players (benchmarks/RESULTS.md, "Skill-matched selection"). Kept free of torch so score tables can read it.
"""

from __future__ import annotations

from collections.abc import Iterable

SELECTIONS = ("best", "argmax", "skill")
# What psp generate keeps by default, and what a panel plays with where no K rows name a selection: a panel's
# purpose is to span the population's skill, and best-of-n plays every agent near the ceiling.
DEFAULT_SELECTION = "skill"
# The selection whose rows are a source's predictions, in order of preference: the first one present.
PREDICTION_SELECTIONS = ("skill", "best")


def prediction_selection(present: Iterable[str]) -> str | None:
    """The selection whose rows count as predictions among the ``present`` ones, or None when neither is."""
    have = {str(v).strip().lower() for v in present}
    return next((s for s in PREDICTION_SELECTIONS if s in have), None)


SELECTION_WORDS = {
    "best": "best of {n}",
    "skill": "skill-matched of {n}",
    "argmax": "argmax (the most likely candidate)",
}


def selection_words(selection: str, n_traj: int) -> str:
    """How a label names the candidate a rule keeps among ``n_traj``: "best of 32", "skill-matched of 32"."""
    rule = str(selection).strip().lower()
    return SELECTION_WORDS.get(rule, rule + " of {n}").format(n=int(n_traj))
