"""``psp report``'s workspace report with Q3's qualitative viewer page beside it.

The steps of ``reports.build.write_report`` (inputs → numbers → tree → HTML / PDF, ``questions.json``), with
``viewer-qualitative.html`` (reports.viewer.qualitative: the elite's and the novice's rollouts, the physics body
tracking the elite's) written between the numbers and the tree, so the tree can link it. The page is written when
asked (``psp report --traces`` or ``--viewer``); a page already beside the report is linked when it is at least
as new as the traces it shows. Lives in psp/cli because it ties psp (the traces' map) to reports (the page).
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from generator.errors import WorkspaceError
from psp.report_files import traces_path
from psp.traces import traces_beatmap
from psp.workspace import Workspace
from reports.build import FORMATS, output_paths, parse_formats, write_player_report, write_questions, write_tree
from reports.describe import describe
from reports.inputs import ReportInputs, load_inputs
from reports.structure import structure
from reports.viewer.qualitative import qualitative_links, viewer_path, write_qualitative_viewer

__all__ = ["qualitative_viewer", "write_player_report", "write_workspace_report"]


def qualitative_viewer(inp: ReportInputs, where: dict[str, Path], write: bool) -> tuple[dict | None, Path | None]:
    """(the page's addresses for the report, or None; the page's path when written now, else None)."""
    ws = Workspace.at(inp.workspace)
    page = viewer_path(where)
    if write:
        if not inp.traces:
            raise WorkspaceError(
                "no traces to show in the viewer",
                file=traces_path(ws),
                hint="psp report --workspace WS --traces (needs K runs with trajectories)",
            )
        written = write_qualitative_viewer(inp.traces, lambda tr: traces_beatmap(ws, tr), where)
        return qualitative_links(inp.traces, page.name), written
    fresh = (
        inp.traces
        and page.exists()
        and traces_path(ws).exists()
        and page.stat().st_mtime >= traces_path(ws).stat().st_mtime
    )
    return (qualitative_links(inp.traces, page.name) if fresh else None), None


def write_workspace_report(
    workspace: str | Path,
    run_dir: str | Path | None = None,
    formats=FORMATS,
    out: str | Path | None = None,
    n_boot: int = 500,
    seed: int = 0,
    band: tuple[float, float] | None = None,
    viewer: bool = False,
    now: _dt.datetime | None = None,
) -> dict[str, Path]:
    """``reports.build.write_report`` with the viewer page (``viewer``: write it now); returns format -> path,
    "questions" -> questions.json and, when the page was written now, "viewer" -> its path."""
    inp = load_inputs(workspace, run_dir)
    st = describe(inp, n_boot=n_boot, seed=seed, band=band)
    where = output_paths(Workspace.at(inp.workspace).report_dir, parse_formats(formats), out)
    links, written = qualitative_viewer(inp, where, viewer)
    paths = write_tree(structure(st, inp, seed=seed, now=now, viewer=links), where)
    paths["questions"] = write_questions(st, inp, next(iter(paths.values())).parent)
    if written is not None:
        paths["viewer"] = written
    return paths
