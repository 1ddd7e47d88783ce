"""The sources of synthetic rows by name: what psp generate plans and runs, what psp fit loads and which fit
configurations exist. The built-in sources are registered here in a fixed order (K, P, oracle, then the
panels that ride on K's runs: agents, experts, then the shortcut baseline read from K's rows); that order is
the order of their rows, configurations and baselines. A new source is one module with a
:class:`psp.sources.base.Source` and one line below (or a :func:`register` call): nothing else branches on a
source's name."""

from __future__ import annotations

from contextlib import contextmanager

from generator.errors import TableError
from psp.sources import agents, experts, k, oracle, p, shortcut
from psp.sources.base import FitConfig, Source

NONE = FitConfig("none", ())  # R alone: the configuration every fit has
_SOURCES: dict[str, Source] = {}


def register(source: Source, replace: bool = False) -> Source:
    """Add ``source`` (a TableError when its name or one of its configurations' names is taken, unless
    ``replace``)."""
    if not replace:
        if source.name in _SOURCES:
            raise TableError(f"a synthetic source {source.name!r} is registered already", field="source")
        taken = set(fit_configs()) & {c.name for c in source.configs}
        if taken:
            raise TableError(f"fit configuration {sorted(taken)[0]!r} is registered already", field="source")
    _SOURCES[source.name] = source
    return source


def unregister(name: str) -> None:
    """Remove the source of that name (nothing when there is none)."""
    _SOURCES.pop(name, None)


@contextmanager
def registered(source: Source):
    """``source`` registered for the block, removed after it."""
    register(source)
    try:
        yield source
    finally:
        unregister(source.name)


def sources() -> tuple[Source, ...]:
    """Every registered source, in registration order."""
    return tuple(_SOURCES.values())


def get(name: str) -> Source:
    """The source of that name; a TableError naming the ones psp generate can run when there is none."""
    if name not in _SOURCES:
        raise TableError(
            f"unknown synthetic source {name!r}; expected one of {', '.join(generated())}", field="--synthetic"
        )
    return _SOURCES[name]


def generated() -> tuple[str, ...]:
    """The sources ``psp generate --synthetic`` runs (those with a run of their own)."""
    return tuple(s.name for s in _SOURCES.values() if s.generate is not None)


def tables() -> tuple[str, ...]:
    """The sources that write a table of their own (WS/synthetic/<name>.csv): the names fit configurations use."""
    return tuple(s.name for s in _SOURCES.values() if s.table_name == s.name)


def panels_of(name: str) -> tuple[Source, ...]:
    """The panels whose jobs join ``name``'s plan (and whose records its JSON keeps), in registration order."""
    return tuple(s for s in _SOURCES.values() if s.panel_of == name)


def diagnostic() -> tuple[str, ...]:
    """The diagnostic sources: never a prediction, fitted alone and only when named, never in the recommender."""
    return tuple(s.name for s in _SOURCES.values() if s.diagnostic)


def fit_configs() -> dict[str, FitConfig]:
    """Every fit configuration by name: ``none`` first, then each source's, in registration order."""
    out = {NONE.name: NONE}
    for s in _SOURCES.values():
        out.update({c.name: c for c in s.configs})
    return out


for _source in (k.SOURCE, p.SOURCE, oracle.SOURCE, agents.SOURCE, experts.SOURCE, shortcut.SOURCE):
    register(_source)
