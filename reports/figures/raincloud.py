"""Raincloud plots: half-violin (cloud) + jittered points (rain) + box, one row per group.

Built from matplotlib and scipy's Gaussian KDE (no raincloud package): groups are stacked
horizontally so long model names stay readable.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import gaussian_kde

from reports.figures.style import PALETTE, ensure_ax, styled

MAX_POINTS = 400  # rain points drawn per group (a seeded subsample keeps big groups legible)


@styled
def raincloud(
    groups: dict[str, np.ndarray],
    ax=None,
    xlabel: str = "value",
    title: str | None = None,
    seed: int = 0,
    ref: float | None = None,
    ylabel: str = "group",
):
    """Draw one raincloud per ``groups`` entry (name -> values); returns the Figure.

    ``ref`` draws a vertical reference line (e.g. 0 for residuals).
    """
    names = [k for k, v in groups.items() if np.isfinite(np.asarray(v, float)).sum() > 0]
    ax = ensure_ax(ax, 6.4, 0.9 + 0.75 * max(1, len(names)))
    rng = np.random.default_rng(seed)
    for i, name in enumerate(names):
        v = np.asarray(groups[name], float)
        v = v[np.isfinite(v)]
        c = PALETTE[i % len(PALETTE)]
        y0 = -float(i)  # first group on top
        if v.size >= 2 and np.ptp(v) > 0:
            grid = np.linspace(v.min(), v.max(), 200)
            dens = gaussian_kde(v)(grid)
            dens = 0.38 * dens / dens.max()
            ax.fill_between(grid, y0 + 0.08, y0 + 0.08 + dens, color=c, alpha=0.55, lw=0)
        pts = v if v.size <= MAX_POINTS else rng.choice(v, MAX_POINTS, replace=False)
        ax.scatter(pts, y0 - 0.22 + rng.uniform(-0.09, 0.09, pts.size), s=4, color=c, alpha=0.5, lw=0)
        ax.boxplot(
            [v],
            positions=[y0],
            orientation="horizontal",
            widths=0.12,
            showfliers=False,
            patch_artist=True,
            boxprops=dict(facecolor="white", edgecolor="black", lw=0.8),
            medianprops=dict(color="black", lw=1.2),
            whiskerprops=dict(lw=0.8),
            capprops=dict(lw=0.8),
        )
    ax.set_yticks([-float(i) for i in range(len(names))], names)
    ax.set_ylim(-len(names) + 0.5, 0.6)
    ax.grid(axis="y", visible=False)
    if ref is not None:
        ax.axvline(ref, color="#777777", lw=0.8, ls="--")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    return ax.figure
