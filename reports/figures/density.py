"""2-D density of predicted vs true scores with the y = x line (the paper's density panels)."""

from __future__ import annotations

import warnings

import numpy as np
from matplotlib.ticker import FuncFormatter, LogLocator

from reports.figures.style import SCORE_UNIT, ensure_ax, new_figure, styled
from reports.metrics import DegenerateWarning, mse_se, pearson_r
from reports.tree import format_value

SCATTER_BELOW = 60  # pairs; fewer are drawn as points


@styled
def density(
    y_true,
    y_pred,
    ax=None,
    title: str | None = None,
    gridsize: int = 40,
    extent=None,
    xlabel: str | None = None,
    ylabel: str | None = None,
):
    """Hexbin density (log counts) of ``y_pred`` against ``y_true`` on one axes (points when few)."""
    ax = ensure_ax(ax, 4.2, 3.8)
    t = np.asarray(y_true, float)
    p = np.asarray(y_pred, float)
    keep = np.isfinite(t) & np.isfinite(p)  # a model may have no prediction for some pairs
    t, p = t[keep], p[keep]
    if extent is None:
        both = np.concatenate([t, p])
        lo, hi = (float(both.min()), float(both.max())) if both.size else (0.0, 1.0)
        pad = 0.02 * (hi - lo or 1.0)
        extent = (lo - pad, hi + pad)
    lo, hi = extent
    hb = None
    if t.size < SCATTER_BELOW:  # too few pairs for a density: show the points themselves
        ax.scatter(t, p, s=16, color="#0072B2", alpha=0.8, lw=0, label="pairs")
    else:
        hb = ax.hexbin(
            t, p, gridsize=gridsize, extent=(lo, hi, lo, hi), bins="log", mincnt=1, cmap="viridis", linewidths=0
        )
    ax.plot([lo, hi], [lo, hi], color="#D55E00", lw=1.2, ls="--", label="y = x")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal")
    ax.grid(False)
    ax.set_xlabel(xlabel or f"true {SCORE_UNIT}")
    ax.set_ylabel(ylabel or f"predicted {SCORE_UNIT}")
    with warnings.catch_warnings():  # tiny panels (one player) may have no r: show a dash
        warnings.simplefilter("ignore", DegenerateWarning)
        m, r = mse_se(t, p), pearson_r(t, p)
    ax.text(
        0.03,
        0.97,
        f"MSE {m.value:.4g}\nr {format_value(r, '.3f')}\nn {m.n}",
        transform=ax.transAxes,
        va="top",
        ha="left",
        fontsize=8,
        bbox=dict(boxstyle="round", fc="white", ec="none", alpha=0.8),
    )
    if title:
        ax.set_title(title)
    if hb is not None:
        cb = ax.figure.colorbar(hb, ax=ax, label="pairs per cell", shrink=0.8, pad=0.02)
        cb.locator = LogLocator(subs=(1.0, 2.0, 5.0))
        cb.formatter = FuncFormatter(lambda v, _: f"{v:g}")
        cb.minorticks_off()
        cb.update_ticks()
    return ax.figure


@styled
def density_grid(
    panels: dict[str, tuple[np.ndarray, np.ndarray]],
    ncols: int = 3,
    xlabel: str | None = None,
    ylabel: str | None = None,
):
    """One density panel per model (name -> (y_true, y_pred)), sharing one score range (axis labels: true and
    predicted score unless given)."""
    names = list(panels)
    ncols = min(ncols, len(names))
    nrows = int(np.ceil(len(names) / ncols))
    fig, axes = new_figure(3.4 * ncols, 3.1 * nrows, nrows, ncols)
    axes = np.atleast_1d(axes).ravel()
    allv = np.concatenate([np.concatenate([np.asarray(t, float), np.asarray(p, float)]) for t, p in panels.values()])
    allv = allv[np.isfinite(allv)]
    lo, hi = (float(allv.min()), float(allv.max())) if allv.size else (0.0, 1.0)
    pad = 0.02 * (hi - lo or 1.0)
    for ax, name in zip(axes, names):
        density(*panels[name], ax=ax, title=name, extent=(lo - pad, hi + pad), xlabel=xlabel, ylabel=ylabel)
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    return fig
