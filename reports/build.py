"""The report pipeline end to end: inputs → ``describe`` → ``structure`` → HTML / PDF, written atomically.

``write_report`` is what ``psp report`` calls; ``write_player_report`` answers one player's question.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from generator.errors import WorkspaceError
from generator.io import atomic_path, write_json_atomic
from psp.workspace import Workspace
from reports.describe import describe
from reports.inputs import ReportInputs, load_inputs
from reports.player import player_report
from reports.render import render_html, render_pdf
from reports.structure import structure
from reports.tree import Report

FORMATS = ("html", "pdf")
QUESTIONS_JSON = "questions.json"


def parse_formats(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    items = [f.strip().lower() for f in (text.split(",") if isinstance(text, str) else text) if f.strip()]
    bad = [f for f in items if f not in FORMATS]
    if bad or not items:
        raise WorkspaceError(f"expected formats from {list(FORMATS)}, got {items}", field="--format")
    return tuple(dict.fromkeys(items))


def output_paths(report_dir: Path, formats, out: str | Path | None, stem: str = "report") -> dict[str, Path]:
    """Where each format goes: ``--out`` may be a file (its suffix is replaced per format) or a folder."""
    if out is None:
        base = report_dir / stem
    else:
        out = Path(out)
        base = out / stem if (out.is_dir() or not out.suffix) else out.with_suffix("")
    return {f: base.with_suffix(f".{f}") for f in formats}


def write_tree(report: Report, paths: dict[str, Path]) -> dict[str, Path]:
    """Render ``report`` into each requested format; each file appears whole or not at all."""
    if "html" in paths:
        html = render_html(report)
        with atomic_path(paths["html"]) as tmp:
            tmp.write_text(html, encoding="utf-8")
            tmp.chmod(0o644)  # a report is for reading: not the temp file's private mode
    if "pdf" in paths:
        with atomic_path(paths["pdf"]) as tmp:
            render_pdf(report, tmp)
            tmp.chmod(0o644)
    return paths


def write_report(
    workspace: str | Path,
    run_dir: str | Path | None = None,
    formats=FORMATS,
    out: str | Path | None = None,
    n_boot: int = 500,
    seed: int = 0,
    band: tuple[float, float] | None = None,
    now: _dt.datetime | None = None,
) -> dict[str, Path]:
    """Build the evaluation report for ``workspace`` and write it; returns format -> path, plus "questions" ->
    the ``questions.json`` written beside the first format's file (Q1–Q4 numbers for scripts)."""
    inp = load_inputs(workspace, run_dir)
    st = describe(inp, n_boot=n_boot, seed=seed, band=band)
    report = structure(st, inp, seed=seed, now=now)
    paths = write_tree(report, output_paths(Workspace.at(inp.workspace).report_dir, parse_formats(formats), out))
    paths["questions"] = write_questions(st, inp, next(iter(paths.values())).parent)
    return paths


def write_questions(st, inp: ReportInputs, folder: Path) -> Path:
    """``questions.json`` beside the report: the answers to Q1–Q4 (``reports.questions``), NaN as null."""
    path = Path(folder) / QUESTIONS_JSON
    doc = st.questions.to_json() if st.questions is not None else {}
    doc["workspace"] = str(inp.workspace)
    doc["run"] = str(inp.run_dir)
    write_json_atomic(path, doc)
    return path


def write_player_report(
    workspace: str | Path,
    player_id: str,
    run_dir: str | Path | None = None,
    formats=FORMATS,
    out: str | Path | None = None,
    band: tuple[float, float] | None = None,
    top: int = 10,
    recommendations=None,
    now: _dt.datetime | None = None,
) -> dict[str, Path]:
    """Build the one-player report (``player-<ID>.html/.pdf``); ``recommendations`` overrides psp.recommend."""
    inp: ReportInputs = load_inputs(workspace, run_dir)
    report = player_report(inp, player_id, band=band, top=top, recommendations=recommendations, now=now)
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in player_id)
    return write_tree(
        report, output_paths(Workspace.at(inp.workspace).report_dir, parse_formats(formats), out, stem=f"player-{safe}")
    )
