"""Render a ``Report`` tree as a paginated PDF with matplotlib's PdfPages (A4 landscape).

Only matplotlib's bundled DejaVu fonts are used (embedded as TrueType), so no system fonts are
assumed. A small flow layout places headings, wrapped text, tables (split across pages) and figures
(rasterised at ``dpi`` so their look matches the HTML) from top to bottom, opening pages as needed.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import textwrap
from pathlib import Path

import matplotlib as mpl
import matplotlib.image as mpimg
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from reports.figures.style import report_style
from reports.tree import FIGURE_DPI, FigureBlock, Note, Paragraph, Report, Table, format_value

PAGE_W, PAGE_H = 11.69, 8.27  # inches, A4 landscape
MARGIN = 0.55
ROW_H = 0.2  # inches per table row at 7 pt
ROWS_PER_CHUNK = 28


class _Flow:
    def __init__(self, pdf: PdfPages, footer: str):
        self.pdf, self.footer, self.page_no = pdf, footer, 0
        self.fig: Figure | None = None
        self.y = 0.0  # inches from the top already used

    # -- pages
    def new_page(self):
        self.flush()
        self.fig = Figure(figsize=(PAGE_W, PAGE_H))
        self.page_no += 1
        self.y = MARGIN
        self.fig.text(
            0.5,
            0.25 / PAGE_H,
            f"{self.footer} — page {self.page_no}",
            ha="center",
            va="bottom",
            fontsize=7,
            color="#666666",
            parse_math=False,
        )

    def flush(self):
        if self.fig is not None:
            with mpl.rc_context({"savefig.bbox": "standard"}):  # whole A4 pages, never cropped to content
                self.pdf.savefig(self.fig)
            self.fig = None

    def room(self, h: float):
        if self.fig is None or self.y + h > PAGE_H - MARGIN:
            self.new_page()

    def _fy(self, y_in: float) -> float:
        return 1 - y_in / PAGE_H

    # -- blocks
    def text(
        self,
        s: str,
        size: float = 9,
        weight: str = "normal",
        color: str = "#1b1b1b",
        width: int = 150,
        box: str | None = None,
        mono: bool = False,
    ):
        if mono:
            lines = [ln[: int(width * 9 / size)] for ln in s.splitlines()] or [""]
        else:
            lines = textwrap.wrap(s, width=int(width * 9 / size)) or [""]
        h = len(lines) * size * 1.45 / 72 + 0.08
        self.room(h)
        kw = dict(bbox=dict(boxstyle="round,pad=0.3", fc=box, ec="none")) if box else {}
        if mono:
            kw["family"] = "DejaVu Sans Mono"
        self.fig.text(
            MARGIN / PAGE_W,
            self._fy(self.y),
            "\n".join(lines),
            fontsize=size,
            weight=weight,
            color=color,
            va="top",
            ha="left",
            linespacing=1.3,
            parse_math=False,
            **kw,
        )
        self.y += h + 0.06

    def heading(self, s: str, size: float = 13):
        self.room(1.4)  # never strand a heading at the bottom of a page
        self.text(s, size=size, weight="bold")

    def table(self, t: Table):
        cols = [str(c) for c in t.frame.columns]
        cells = [
            [format_value(v.item() if hasattr(v, "item") else v, t.formats.get(c)) for c, v in zip(cols, rec)]
            for rec in t.frame.itertuples(index=False)
        ]
        chunks = [cells[i : i + ROWS_PER_CHUNK] for i in range(0, max(1, len(cells)), ROWS_PER_CHUNK)]
        for i, chunk in enumerate(chunks):
            h = (len(chunk) + 1) * ROW_H
            self.room(h + 0.6)
            self.text(t.caption if i == 0 else f"{t.caption} (continued)", size=7.5, color="#444444")
            top = self._fy(self.y)
            ax = self.fig.add_axes((MARGIN / PAGE_W, top - h / PAGE_H, 1 - 2 * MARGIN / PAGE_W, h / PAGE_H))
            ax.axis("off")
            if chunk:
                tab = ax.table(cellText=chunk, colLabels=cols, loc="upper left", cellLoc="left")
                tab.auto_set_font_size(False)
                tab.set_fontsize(6.5)
                tab.auto_set_column_width(list(range(len(cols))))
                for (r, _), cell in tab.get_celld().items():
                    cell.get_text().set_parse_math(False)  # user strings: `$...$` is text, not mathtext
                    cell.set_height(1 / (len(chunk) + 1))
                    cell.set_linewidth(0.3)
                    if r == 0:
                        cell.set_facecolor("#f2f5f8")
                        cell.set_text_props(weight="bold")
            self.y += h + 0.25

    def figure(self, b: FigureBlock, dpi: int):
        img = mpimg.imread(io.BytesIO(b.png(dpi)), format="png")
        ih, iw = img.shape[0] / dpi, img.shape[1] / dpi
        max_w, max_h = PAGE_W - 2 * MARGIN, PAGE_H - 2 * MARGIN - 0.9
        scale = min(1.0, max_w / iw, max_h / ih)
        w, h = iw * scale, ih * scale
        self.room(h + 0.5)
        top = self._fy(self.y)
        ax = self.fig.add_axes(((PAGE_W - w) / 2 / PAGE_W, top - h / PAGE_H, w / PAGE_W, h / PAGE_H))
        ax.imshow(img, interpolation="antialiased")
        ax.axis("off")
        self.y += h + 0.1
        self.text(b.caption, size=7.5, color="#444444")

    def block(self, b, dpi: int):
        if isinstance(b, Table):
            self.table(b)
        elif isinstance(b, FigureBlock):
            self.figure(b, dpi)
        elif isinstance(b, Note):
            self.text("Note: " + b.text, size=8.5, box="#fff7e0")
        elif isinstance(b, Paragraph):
            self.text(b.text, size=10)
        else:
            raise TypeError(f"expected a report block, got {type(b).__name__}")


def render_pdf(report: Report, path: str | Path, dpi: int = FIGURE_DPI) -> int:
    """Write the report to ``path`` (not atomic by itself: callers pass a temp path); returns pages."""
    with report_style():
        date = str(report.provenance.get("generated (UTC)", ""))
        with PdfPages(
            path,
            metadata={
                "Title": f"{report.title} — {report.subtitle}",
                "Creator": "psp reports",
                "CreationDate": _creation_date(date),
            },
        ) as pdf:
            flow = _Flow(pdf, f"{report.title} · {report.subtitle} · {date} UTC")
            flow.new_page()
            flow.text(report.title, size=18, weight="bold")
            flow.text(report.subtitle, size=10, color="#555555")
            prov = report.provenance
            flow.text(
                " · ".join(
                    f"{k}: {prov[k]}"
                    for k in ("generated (UTC)", "psp version", "workspace seed", "fit seeds")
                    if k in prov
                ),
                size=8,
                color="#555555",
            )
            flow.heading(report.summary_title)
            for b in report.summary:
                flow.block(b, dpi)
            for s in report.sections:
                if report.page_per_section:
                    flow.new_page()
                flow.heading(s.title)
                for b in s.blocks:
                    flow.block(b, dpi)
            flow.new_page()
            flow.heading("Provenance")
            for k, v in report.provenance.items():
                if isinstance(v, dict):
                    flow.text(f"{k}:", size=8.5, weight="bold")
                    lines = json.dumps(v, indent=2, sort_keys=True, default=str).splitlines()
                    for i in range(0, len(lines), 40):  # one text block per 40 lines, paging as needed
                        flow.text("\n".join(lines[i : i + 40]), size=6.5, width=190, mono=True)
                else:
                    flow.text(f"{k}: {v}", size=8.5)
            flow.flush()
            return flow.page_no


def _creation_date(text: str):
    try:
        return _dt.datetime.strptime(text, "%Y-%m-%d %H:%M:%S").replace(tzinfo=_dt.UTC)
    except ValueError:
        return None
