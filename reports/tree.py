"""Stage 2 of a report: a tree of Section / Paragraph / Link / Note / Table / FigureBlock (with its Areas) nodes,
no markup.

Both renderers (HTML and PDF) walk the same tree, so the two formats hold the same content.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd
from matplotlib.figure import Figure

from reports.figures.style import export_png


@dataclass
class Paragraph:
    text: str


@dataclass
class Note:
    """Something the reader should know is absent or caveated (e.g. an omitted figure)."""

    text: str


@dataclass
class Table:
    caption: str
    frame: pd.DataFrame
    formats: dict[str, str] = field(default_factory=dict)  # column -> format spec, e.g. ".4f", ".2e"
    key: str = ""  # stable id for tests and anchors


FIGURE_DPI = 130  # one raster for both formats: sharp in the PDF, modest in the HTML


@dataclass(frozen=True)
class Area:
    """A clickable rectangle of a figure (HTML only; the PDF has none): ``box`` is (left, top, right, bottom) in
    fractions of the figure's PNG, top-left origin (``reports.figures.style.figure_box``); ``href`` an address
    relative to the report, as in ``Link``; ``title`` the tooltip naming where it goes."""

    box: tuple[float, float, float, float]
    href: str
    title: str = ""


@dataclass
class FigureBlock:
    caption: str
    figure: Figure
    key: str = ""
    areas: list[Area] = field(default_factory=list)
    _png: dict = field(default_factory=dict, repr=False, compare=False)

    def png(self, dpi: int = FIGURE_DPI) -> bytes:
        """The figure as PNG bytes, rendered once per dpi (HTML and PDF share it). A figure with areas is exported
        whole, not cropped to its contents, so that the areas' fractions are fractions of this image."""
        if dpi not in self._png:
            self._png[dpi] = export_png(self.figure, dpi=dpi, tight=not self.areas)
        return self._png[dpi]


@dataclass
class Link(Paragraph):
    """A paragraph with links in it: each ``(label, href)`` of ``links`` makes the next occurrence of ``label`` in
    ``text`` (in order) an anchor to ``href``, an address relative to the report (a file beside it, with an
    optional ``#fragment``). The PDF prints ``text`` as it is, so the text itself should name the file.
    ``embed``, when set, is such an address shown inline under the paragraph in HTML (a sandboxed frame: the
    page runs its own scripts, isolated from the report's); the PDF has no frame, only the text."""

    links: list[tuple[str, str]] = field(default_factory=list)
    embed: str = ""

    def parts(self) -> list[tuple[str, str | None]]:
        """``text`` cut into (piece, href or None) in order; raises ValueError when a label is not found."""
        out, pos = [], 0
        for label, href in self.links:
            i = self.text.find(label, pos) if label else -1
            if i < 0:
                raise ValueError(f"link label {label!r} is not in the paragraph's text after position {pos}")
            out += [(self.text[pos:i], None), (label, href)]
            pos = i + len(label)
        return [p for p in out + [(self.text[pos:], None)] if p[0]]


Block = Paragraph | Note | Table | FigureBlock | Link


@dataclass
class Section:
    title: str
    blocks: list[Block] = field(default_factory=list)
    key: str = ""


@dataclass
class Report:
    title: str
    subtitle: str
    summary: list[Block]
    sections: list[Section]
    provenance: dict  # name -> value (str or dict); rendered as a table plus the raw manifest
    summary_title: str = "Summary: does each configuration beat the reference?"
    page_per_section: bool = True  # PDF: start each section on a new page


def format_value(value, spec: str | None = None) -> str:
    """One rule for numbers in both formats: NaN shows as an en dash, floats use ``spec`` or 4 s.f."""
    if value is None:
        return "–"
    if isinstance(value, float):
        if value != value:  # NaN
            return "–"
        return format(value, spec) if spec else f"{value:.4g}"
    return str(value)
