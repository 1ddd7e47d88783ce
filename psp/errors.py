"""psp's error family (shared with the generator so the CLI maps all of them alike)."""

from generator.errors import (  # noqa: F401  (re-exported)
    MapError,
    PspError,
    ReplayError,
    SimulationError,
    TableError,
    WorkspaceError,
    WorldError,
)


class NotFittedError(PspError):
    """An estimator was used before ``fit``."""


class TooFewToSplit(TableError):
    """A table too small for the paper split: no held-out player played a held-out map, so N would be empty."""
