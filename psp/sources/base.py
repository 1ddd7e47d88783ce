"""What every source of synthetic rows shares: the request, the grid, the protocol and the fit-side shapes.

A :class:`Source` is one kind of synthetic rows (K rollouts, P tracked plays, the oracle, the agent and expert
panels, or a new one) with the same life: it plans the jobs of a grid (:attr:`Source.plan`), runs them and
writes its rows with their variant columns (:attr:`Source.generate`: local or Ray, resumable, in
``WS/synthetic/<table>.runs/``), chooses the rows a fit uses (:attr:`Source.load`, by
:func:`psp.tables.select_synthetic`) and names the fit configurations it enables (:attr:`Source.configs`).
``psp.sources.registry`` holds the sources by name; psp generate and psp fit ask it, never a source by name.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import TableError, WorkspaceError
from generator.executor import Backend
from generator.rollout.grid import shard_path
from psp.splits import split_fingerprint
from psp.tables import ScoreTable, read_table, select_synthetic, synthetic_meta
from psp.workspace import Workspace

GRIDS = ("N", "R")
EXEMPLAR_CHOICES = ("random", "similar")  # how a pair's own exemplar plays are chosen (generator.rollout.grid)


@dataclass(frozen=True)
class GenerateRequest:
    """Everything ``psp generate`` is asked to do (the command's flags; ``source`` names a registered source)."""

    source: str = "K"  # a registered source: K, P or oracle (psp.sources.registry)
    grid: tuple[str, ...] = GRIDS
    n_ref: tuple[int, ...] = (5,)
    n_traj: tuple[int, ...] = (32,)
    selection: tuple[str, ...] = ("skill",)  # how each chunk's candidate is kept (generator.rollout.selection)
    argmax: bool = False  # also the argmax variant (per n_ref)
    elite: bool = False  # also one elite-exemplar job per N map (psp's extra Q1: elite training players)
    elite_paper: bool = False  # also the paper's Q1 protocol (psp.elite: elite held-out players, fixed
    # exemplars, the most-played maps of each level, N_ref 0, 1, 5, best and argmax)
    seed: int = 0
    device: str = "cpu"
    shard_size: int = 48
    trajectories: bool = True  # keep the chosen keyframes of every job in its shard
    preset: str | None = None  # the checkpoint's preset must be this one, when given
    max_jobs: int | None = None  # stop after this many jobs of the plan (a partial run; resumable)
    agents_per_map: int = 0  # also a panel of this many population agents on every grid map
    top_agents: int = 0  # the panel's last strata are the population's this many strongest (psp.agents)
    experts: int = 0  # also this many expert reference players on every grid map (the
    # paper's P plan: psp generate --synthetic P --from K tracks them)
    backend: str = "local"  # generator.executor: local processes or a Ray cluster
    workers: int | None = None  # local processes (None: the source's default), or the local Ray instance's CPUs
    address: str | None = None  # a running Ray cluster (host:port, ray://host:port or auto)
    generator: str | None = None  # a donor workspace whose player model and panel play this one's
    # maps (psp.donor; default: the manifest's link, else this one)
    origin: str | None = None  # P: whose motion is tracked (K or human; None: K when WS has K rows)
    physics: str = "paper"  # P: the plan (paper: the expert panel on every grid map; pairs: each grid pair)
    exemplar_choice: str = "random"  # K: the pairs' own exemplar plays drawn at random (rows exemplars own), or
    # those on the maps most like the target (similar: rows exemplars similar, never taken for own rows)

    def executor(self, default_workers: int = 1):
        """The executor Backend (one GPU per Ray task when the rollouts run on CUDA)."""
        backend = Backend(self.backend, workers=self.workers or default_workers, address=self.address)
        return backend.on_device(self.device.startswith("cuda"))

    def check(self) -> None:
        """Refuse flags no source takes (before anything is read)."""
        if self.shard_size < 1:
            raise TableError(f"expected --shard-size >= 1, got {self.shard_size}", field="--shard-size")
        if self.workers is not None and self.workers < 1:
            raise TableError(f"expected --workers >= 1, got {self.workers}", field="--workers")
        if self.top_agents and not self.agents_per_map:
            raise TableError(
                "--top-agents places strongest players in the agent panel: give --agents-per-map A",
                field="--top-agents",
            )
        if self.exemplar_choice not in EXEMPLAR_CHOICES:
            raise TableError(
                f"expected --exemplar-choice random or similar, got {self.exemplar_choice!r}", field="--exemplar-choice"
            )
        if self.exemplar_choice != "random" and (self.source != "K" or self.generator is not None):
            raise TableError(
                "--exemplar-choice chooses the exemplars of K's own-pair rollouts (this workspace's own model)",
                field="--exemplar-choice",
            )


def grid_pairs(split, grid: tuple[str, ...]) -> pd.DataFrame:
    """The pairs of the grid's parts (N: the split's test pairs, R: its train pairs), each pair once."""
    parts = {"N": split.test, "R": split.train}
    bad = [g for g in grid if g not in parts]
    if bad or not grid:
        raise TableError(f"unknown grid {','.join(bad) or '(empty)'}; expected N, R or N,R", field="--grid")
    pairs = pd.concat([parts[g][["player_id", "map_id"]].assign(grid=g) for g in grid], ignore_index=True)
    return pairs.drop_duplicates(["player_id", "map_id"]).reset_index(drop=True)


def check_k_split(ws: Workspace, split, source: str = "K") -> None:
    """Refuse K (or P) rows generated for another paper split than ``split`` (their N and R are other pairs,
    their panels may hold this split's held-out players, and the model behind them may have trained on this
    split's test maps)."""
    meta_path = ws.synthetic_meta(source)
    if not meta_path.exists():
        return
    made_for = json.loads(meta_path.read_text()).get("split")
    if made_for is not None and made_for != split_fingerprint(split):
        raise TableError(
            f"{source}.csv was generated for another paper split (fingerprint {made_for}, this split "
            f"{split_fingerprint(split)})",
            file=ws.synthetic_csv(source),
            field="split",
            hint="fit with the split's original arguments, or retrain and regenerate for this split",
        )


@dataclass(frozen=True)
class FitConfig:
    """A fit configuration (``fm:<name>``): R + the rows of ``sources``. ``agents``: R + a panel's rows of its
    one source alone, no own-player row (``rows`` reads that panel); ``references``: the sources whose
    reference-panel rows (the paper's P plan, psp.agents.agent_training_rows) it takes; ``default``: fitted when
    ``--synthetic`` is not given and its sources have rows (an agents configuration: when its source's own
    configuration is fitted and the panel has rows)."""

    name: str
    sources: tuple[str, ...]
    agents: bool = False
    references: tuple[str, ...] = ()
    default: bool = False
    rows: Callable[[Workspace, int, str | None], pd.DataFrame | None] | None = None  # agents: the panel's rows


@dataclass(frozen=True)
class FitLoad:
    """What a source's loader is given: its table, the fit's n_ref and selection, whether a configuration
    named it, the notes to add to, and the rows the sources before it loaded (name → FitRows)."""

    ws: Workspace
    path: Path
    n_ref: int
    selection: str | None
    named: bool
    notes: list
    loaded: dict


@dataclass(frozen=True)
class FitRows:
    """A source's rows as a fit uses them: ``pairs`` join on the pairs of N ∪ R (each pair's own player);
    ``references`` are a reference panel's rows (the maps of N ∪ R, never a test pair itself); ``meta`` is what
    metrics.json records (None: nothing); ``recommend``: the references join the recommender too."""

    pairs: pd.DataFrame | None = None
    references: pd.DataFrame | None = None
    meta: dict | None = None
    recommend: bool = True


def own_rows(load: FitLoad, source: str) -> FitRows:
    """The rule for a table of own-pair rows: its prediction rows (psp.tables.select_synthetic: exemplars own,
    the default selection, n_ref, the largest n_traj), validated (every row of ``source``; repeats averaged)."""
    frame = select_synthetic(read_table(load.path), n_ref=load.n_ref, file=load.path, selection=load.selection)
    table = ScoreTable.from_frame(frame, file=load.path, sources=(source,))
    return FitRows(pairs=table.frame, meta=synthetic_meta(table))


def _takes_every_flag(req: GenerateRequest) -> None:
    """The default flag check: a source that takes every flag of the request."""


@dataclass(frozen=True)
class Source:
    """One source of synthetic rows (see the module docstring). ``table``: the synthetic table its rows are
    written to (default its name; the agent and expert panels write K.csv); ``panel_of``: a panel whose jobs
    join that source's plan and whose record (``record(ws, table, split, req)``) that source's JSON keeps;
    ``diagnostic``: never a prediction (fitted alone and only when named, never in the recommender);
    ``hint``: what to run when a named source's table is missing."""

    name: str
    plan: Callable | None = None  # (ws, req, split, cache=None) -> the job table
    generate: Callable[..., dict] | None = None  # (ws, req, progress, panels) -> result: plan, run, write rows
    refuse: Callable[[GenerateRequest], None] = _takes_every_flag  # a TableError for a flag it does not take
    load: Callable[[FitLoad], FitRows | None] | None = None  # the rows a fit uses
    configs: tuple[FitConfig, ...] = ()
    table: str | None = None
    panel_of: str | None = None
    record: Callable | None = None  # (ws, table, split, req): a panel's entry in the table's JSON
    diagnostic: bool = False
    hint: str = "generate synthetic scores first (Robo-Saber generator)"

    @property
    def table_name(self) -> str:
        return self.table or self.name

    def csv(self, ws: Workspace) -> Path:
        """The source's rows: WS/synthetic/<table>.csv."""
        return ws.synthetic_csv(self.table_name)

    def meta(self, ws: Workspace) -> Path:
        """What made the rows: WS/synthetic/<table>.json."""
        return ws.synthetic_meta(self.table_name)

    def runs(self, ws: Workspace) -> Path:
        """The run folders of its plans: WS/synthetic/<table>.runs/."""
        return ws.synthetic_runs(self.table_name)


def read_score_shards(run_dir: Path, lengths: list[int], source: str) -> np.ndarray:
    """The scores of a run's shards (``shard_path(run_dir, k)``, key ``score``) in shard order; a shard whose
    length is not its plan's (``lengths[k]``) is a WorkspaceError naming it."""
    out = []
    for k, n in enumerate(lengths):
        path = shard_path(run_dir, k)
        with np.load(path) as z:
            got = z["score"]
        if len(got) != n:
            raise WorkspaceError(
                f"{source} shard holds {len(got)} scores, its plan {n}",
                file=path,
                hint=f"delete the shard and rerun psp generate --synthetic {source}",
            )
        out.append(got)
    return np.concatenate(out) if out else np.zeros(0)
