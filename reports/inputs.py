"""Read what a workspace holds for a report; tolerate absences and say what is missing.

Paths come from ``psp.workspace.Workspace`` (the only place that knows the layout). Every table is
optional: a missing file becomes ``None`` plus a note, a malformed one raises ``TableError`` naming the
file and the column.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import TableError, WorkspaceError
from generator.io import file_digest
from psp.physics_generate import MODES, ORIGINS
from psp.report_files import plan_rows_path, ranks_path, style_path, traces_path
from psp.splits import Split, read_split
from psp.workspace import Workspace

PRED_COLUMNS = ("player_id", "map_id", "y_true", "y_pred", "model", "seed", "embed")
SCORE_COLUMNS = ("player_id", "map_id", "score")
ORACLE_STEM = "oracle"
PAPER_SPLIT = "paper"


@dataclass
class ReportInputs:
    """Everything a report may use; absent pieces are None (or empty) and listed in ``notes``."""

    workspace: Path
    run_dir: Path
    manifest: dict = field(default_factory=dict)
    predictions: pd.DataFrame | None = None
    metrics: dict | None = None
    human: pd.DataFrame | None = None
    synthetic: dict[str, pd.DataFrame] = field(default_factory=dict)  # Robo-Saber sources (K, P), not the oracle
    oracle: pd.DataFrame | None = None  # synthetic/oracle.csv: a world-only diagnostic upper bound, never a result
    split: Split | None = None  # the paper split (splits/paper/): test = N, train = R
    maps: pd.DataFrame | None = None
    players: pd.DataFrame | None = None
    notes: list[str] = field(default_factory=list)
    files: dict[str, str] = field(default_factory=dict)  # path -> sha256 prefix (provenance)
    # the rows psp generate kept of each P plan kind (P.runs/rows-<origin>-<mode>.csv): Q5's control
    p_controls: dict[str, pd.DataFrame] = field(default_factory=dict)
    skill_ranks: pd.DataFrame | None = None  # each pair's skill quantile as its jobs had it (psp report --skill-ranks)
    fits_by_selection: dict[str, pd.DataFrame] = field(default_factory=dict)  # K's selection rule -> fit predictions
    style: dict | None = None  # the oracle player classifier's answer (psp report --style)
    traces: dict | None = None  # an elite and a novice player's hand traces on one map (psp report --traces)


def _sha(path: Path) -> str:
    return file_digest(path)


def _read_csv(path: Path, required: tuple[str, ...], what: str) -> pd.DataFrame:
    try:
        frame = pd.read_csv(path, dtype={"player_id": str, "map_id": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise TableError(f"cannot read {what}: {exc}", file=path) from None
    missing = [c for c in required if c not in frame.columns]
    if missing:
        raise TableError(f"expected columns {list(required)}, missing {missing}", file=path, field=missing[0])
    return frame


def read_predictions(path: str | Path) -> pd.DataFrame:
    """Load a predictions.csv; ``embed`` is numeric (NaN for models without an embedding)."""
    path = Path(path)
    frame = _read_csv(path, PRED_COLUMNS, "predictions")
    for col in ("y_true", "y_pred", "embed", "seed"):
        frame[col] = pd.to_numeric(frame[col], errors="coerce")
    if frame["y_true"].isna().any():
        raise TableError("y_true has missing or non-numeric values", file=path, field="y_true")
    frame["model"] = frame["model"].astype(str)
    frame["seed"] = frame["seed"].fillna(0).astype(int)
    return frame


def load_inputs(workspace: str | Path, run_dir: str | Path | None = None) -> ReportInputs:
    """Gather the report's inputs from ``workspace`` (and fit results from ``run_dir``, default WS/fit)."""
    ws = Workspace.at(workspace)
    if not ws.root.is_dir():
        raise WorkspaceError(
            "workspace folder does not exist",
            file=ws.root,
            hint="build one with `psp world --out WS` or `psp demo --out WS`",
        )
    run = Path(run_dir) if run_dir is not None else ws.fit_dir
    if run_dir is not None and not run.is_dir():
        raise WorkspaceError("run folder does not exist", file=run, hint="pass the folder `psp fit` wrote")
    marks = (ws.manifest, ws.human_csv, ws.synthetic_dir, ws.splits_dir, run / "predictions.csv")
    if not any(p.exists() for p in marks):
        raise WorkspaceError(
            "not a psp workspace: no manifest.json, scores/human.csv, synthetic/, splits/ or fit results",
            file=ws.root,
            hint="build one with `psp world --out WS` or `psp demo`",
        )
    inp = ReportInputs(workspace=ws.root, run_dir=run, manifest=ws.read_manifest())
    if ws.manifest.exists():
        inp.files[str(ws.manifest)] = _sha(ws.manifest)
    else:
        inp.notes.append("No manifest.json: the workspace's provenance is unknown.")

    def take(path: Path, loader, what: str):
        if not path.exists():
            inp.notes.append(f"No {what} ({path.relative_to(ws.root) if path.is_relative_to(ws.root) else path}).")
            return None
        inp.files[str(path)] = _sha(path)
        return loader(path)

    inp.predictions = take(run / "predictions.csv", read_predictions, "fit predictions")
    inp.metrics = take(run / "metrics.json", _read_json, "fit metrics")
    inp.human = take(ws.human_csv, lambda p: _read_csv(p, SCORE_COLUMNS, "human scores"), "human scores")
    inp.maps = take(ws.maps_csv, lambda p: _read_csv(p, ("map_id",), "map table"), "map table")
    inp.players = take(ws.players_csv, lambda p: _read_csv(p, ("player_id",), "player table"), "player table")
    syn_dir = ws.synthetic_dir
    for path in sorted(syn_dir.glob("*.csv")) if syn_dir.is_dir() else []:
        inp.files[str(path)] = _sha(path)
        frame = read_synthetic(path)
        if path.stem == ORACLE_STEM:
            inp.oracle = frame
        else:
            inp.synthetic[path.stem] = frame
    if not inp.synthetic:
        inp.notes.append("No Robo-Saber synthetic scores (synthetic/*.csv).")
    _load_analyses(ws, inp, take)
    split_dir = ws.splits_dir / PAPER_SPLIT
    if (split_dir / "split.json").exists():
        for name in ("split.json", "test.csv", "train.csv"):
            if (split_dir / name).exists():
                inp.files[str(split_dir / name)] = _sha(split_dir / name)
        try:
            inp.split = read_split(split_dir)
        except (OSError, KeyError, ValueError, pd.errors.ParserError) as exc:
            raise TableError(f"cannot read the paper split: {exc}", file=split_dir / "split.json") from None
    else:
        inp.notes.append(f"No paper split ({split_dir.relative_to(ws.root)}/split.json): N and R unknown.")
    return inp


def _load_analyses(ws: Workspace, inp: ReportInputs, take) -> None:
    """The inputs of Q5's control, the shortcut baseline, Q4 per selection rule and style recognition (each
    optional and quiet when absent: the questions say what to run)."""
    for origin in ORIGINS:
        for mode in MODES:
            path = plan_rows_path(ws, origin, mode)
            if path.exists():
                inp.files[str(path)] = _sha(path)
                inp.p_controls[f"{origin}-{mode}"] = read_synthetic(path)
    if ranks_path(ws).exists():
        inp.skill_ranks = take(
            ranks_path(ws), lambda p: _read_csv(p, ("player_id", "map_id", "rank"), "skill ranks"), "skill ranks"
        )
    if style_path(ws).exists():
        inp.style = take(style_path(ws), _read_json, "style recognition")
    if traces_path(ws).exists():
        inp.traces = take(traces_path(ws), _read_npz, "hand traces")
    syn = ((inp.metrics or {}).get("meta") or {}).get("synthetic") or {}
    k_info = syn.get("K") if isinstance(syn, dict) else None
    rule = k_info.get("selection") if isinstance(k_info, dict) else None
    if isinstance(rule, str) and inp.predictions is not None:
        inp.fits_by_selection[rule] = inp.predictions
    for other in ("best", "skill"):
        path = ws.selection_fit_dir(other) / "predictions.csv"
        if other not in inp.fits_by_selection and path.exists() and path.parent != inp.run_dir:
            inp.fits_by_selection[other] = take(path, read_predictions, f"fit predictions ({other})")


def read_synthetic(path: str | Path) -> pd.DataFrame:
    """A synthetic score table; variant columns (n_ref, n_traj numeric; selection, exemplars text) if present."""
    path = Path(path)
    frame = _read_csv(path, SCORE_COLUMNS, "synthetic scores")
    frame["score"] = pd.to_numeric(frame["score"], errors="coerce")
    if frame["score"].isna().any():
        raise TableError("score has missing or non-numeric values", file=path, field="score")
    for col in ("n_ref", "n_traj"):
        if col in frame.columns:
            frame[col] = pd.to_numeric(frame[col], errors="coerce")
    for col in ("selection", "exemplars"):
        if col in frame.columns:
            frame[col] = frame[col].astype(str).str.strip().str.lower()
    return frame


def _read_npz(path: Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise TableError(f"cannot read the arrays ({exc})", file=path) from None


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise TableError(f"not valid JSON ({exc.msg} at line {exc.lineno})", file=path) from None
