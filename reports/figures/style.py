"""One look for every figure: a colour-blind-safe palette, readable sizes, and exporters.

``report_style()`` is a context manager (``matplotlib.rc_context``) so rcParams are restored afterwards.
The palette is Okabe & Ito (2008), distinguishable under the common colour-vision deficiencies.
"""

from __future__ import annotations

import base64
import contextlib
import io
from collections.abc import Iterator

import matplotlib as mpl
from matplotlib.figure import Figure  # figures are made directly: no pyplot, no backend switching

PALETTE = ["#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000"]
GREY = "#777777"

SCORE_UNIT = "score (fraction of max)"
RC = {
    "font.family": "DejaVu Sans",  # ships with matplotlib: no system fonts assumed
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.prop_cycle": mpl.cycler(color=PALETTE),
    "legend.frameon": False,
    "legend.fontsize": 8,
    "figure.dpi": 100,
    "savefig.bbox": "tight",
    "svg.hashsalt": "psp-report",  # stable ids: the same figure gives the same SVG
    "svg.fonttype": "path",
    "pdf.fonttype": 42,
}


@contextlib.contextmanager
def report_style() -> Iterator[None]:
    with mpl.rc_context(RC):
        yield


def new_figure(width: float = 6.4, height: float = 4.0, nrows: int = 1, ncols: int = 1, **kw):
    """A Figure (not registered with pyplot) and its axes, using the report style."""
    with report_style():
        fig = Figure(figsize=(width, height), layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=True, **kw)
    return fig, axes


def color_for(name: str, names: list[str]) -> str:
    """The palette colour of ``name`` by its position in ``names`` (stable across figures)."""
    return PALETTE[names.index(name) % len(PALETTE)] if name in names else GREY


def export_png(fig: Figure, dpi: int = 110, tight: bool = True) -> bytes:
    """The figure as PNG bytes, cropped to its contents (``tight``) or the whole canvas: a figure with clickable
    areas (``figure_box``) is exported whole, so that its figure fractions are the image's fractions."""
    with report_style(), mpl.rc_context({"savefig.bbox": "tight" if tight else "standard"}):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def figure_box(ax, x0: float, x1: float) -> tuple[float, float, float, float]:
    """(left, top, right, bottom) figure fractions, top-left origin, of data x ``x0``..``x1`` over ``ax``'s full
    height: where that span lies on the whole-canvas PNG (``export_png(tight=False)``). Call it once the figure is
    laid out (``fig.canvas.draw()``) and its layout frozen, or a later draw may move the axes."""
    to_fig = ax.transData + ax.get_figure(root=True).transFigure.inverted()
    y = ax.get_ylim()[0]  # any y: the x of a point does not depend on it
    (left, _), (right, _) = to_fig.transform([(x0, y), (x1, y)])
    bottom, top = ax.get_position().y0, ax.get_position().y1
    return (float(left), float(1.0 - top), float(right), float(1.0 - bottom))


def export_svg(fig: Figure) -> bytes:
    with report_style():
        buf = io.BytesIO()
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


def data_uri(fig: Figure, fmt: str = "png") -> str:
    """An inline ``data:`` URI of the figure, for self-contained HTML."""
    if fmt == "svg":
        return "data:image/svg+xml;base64," + base64.b64encode(export_svg(fig)).decode("ascii")
    return "data:image/png;base64," + base64.b64encode(export_png(fig)).decode("ascii")


def styled(func):
    """Run a figure function inside ``report_style`` (rcParams are read when artists are made)."""
    import functools

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with report_style():
            return func(*args, **kwargs)

    return wrapper


def ensure_ax(ax, width: float = 6.4, height: float = 4.0):
    """``ax`` itself, or a fresh single-axes Figure's axes."""
    if ax is not None:
        return ax
    _, ax = new_figure(width, height)
    return ax
