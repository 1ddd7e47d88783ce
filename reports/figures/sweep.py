"""MSE and Pearson r against FM embedding size, one curve per side-information config (paper Fig. 9).

Input is a tidy frame with one row per (model, embed, seed): columns ``model, embed, seed, mse, r``.
Curves show the mean over seeds with SE bars (sd / sqrt(seeds)); baselines without an embedding
(Mean, Player Sim, ...) are horizontal lines with an SE band. When the baselines stretch the y-axis so
far that the FM curves crowd together, an inset zooms on the FM curves.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from reports.figures.style import GREY, PALETTE, new_figure, styled

CROWD_FRACTION = 0.25  # inset when the FM curves span less than this share of the axis range


def _agg(frame: pd.DataFrame, metric: str) -> pd.DataFrame:
    g = frame.groupby(["model", "embed"], sort=True)[metric]
    out = g.agg(["mean", "std", "count"]).reset_index()
    out["se"] = out["std"].fillna(0.0) / np.sqrt(out["count"])
    return out


def _draw(ax, curves: pd.DataFrame, flat: pd.DataFrame, metric: str, colors: dict, with_labels=True):
    for name, g in curves.groupby("model", sort=False):
        g = g.sort_values("embed")
        ax.errorbar(
            g["embed"],
            g["mean"],
            yerr=g["se"],
            marker="o",
            ms=3.5,
            lw=1.4,
            capsize=2.5,
            color=colors[name],
            label=name if with_labels else None,
        )
    for name, g in flat.groupby("model", sort=False):
        m, se = float(g["mean"].iloc[0]), float(g["se"].iloc[0])
        ax.axhline(m, color=colors[name], ls="--", lw=1.2, label=name if with_labels else None)
        if se > 0:
            ax.axhspan(m - se, m + se, color=colors[name], alpha=0.15, lw=0)


@styled
def sweep(frame: pd.DataFrame, metrics=("mse", "r"), labels=None):
    """Figure with one panel per metric against embedding size; returns the Figure."""
    labels = labels or {"mse": "test MSE (score fraction²)", "r": "Pearson r (unitless)"}
    has_embed = frame["embed"].notna() & (frame["model"].str.startswith("fm"))
    curves_src, flat_src = frame[has_embed], frame[~has_embed]
    names = list(dict.fromkeys([*sorted(curves_src["model"].unique()), *sorted(flat_src["model"].unique())]))
    colors = {
        n: (
            PALETTE[i % len(PALETTE)]
            if n in set(curves_src["model"])
            else [GREY, "#000000", "#8C564B", "#BCBD22"][(i - curves_src["model"].nunique()) % 4]
        )
        for i, n in enumerate(names)
    }
    fig, axes = new_figure(5.2 * len(metrics), 4.2, 1, len(metrics))
    axes = np.atleast_1d(axes)
    embeds = np.sort(curves_src["embed"].dropna().unique())
    for ax, metric in zip(axes, metrics):
        curves = _agg(curves_src, metric)
        flat = _agg(flat_src.assign(embed=0), metric) if len(flat_src) else flat_src.iloc[0:0].assign(mean=[], se=[])
        _draw(ax, curves, flat, metric, colors)
        if embeds.size and embeds.min() > 0 and embeds.max() / embeds.min() >= 8:
            ax.set_xscale("log", base=2)
            ax.set_xticks(embeds, [f"{int(e)}" for e in embeds])
            ax.minorticks_off()
        ax.set_xlabel("FM embedding size k (dimensions)")
        ax.set_ylabel(labels.get(metric, metric))
        if len(curves) and len(flat):
            lo = float((curves["mean"] - curves["se"]).min())
            hi = float((curves["mean"] + curves["se"]).max())
            y0, y1 = ax.get_ylim()
            if hi - lo < CROWD_FRACTION * (y1 - y0):
                pad = 0.15 * (hi - lo or abs(hi) * 0.01 or 1e-3)
                mid = (lo + hi) / 2
                upper = (mid - y0) / (y1 - y0) < 0.5  # curves sit low: put the inset in the upper half
                ins = ax.inset_axes([0.5, 0.5, 0.47, 0.38] if upper else [0.5, 0.1, 0.47, 0.38])
                _draw(ins, curves, flat.iloc[0:0], metric, colors, with_labels=False)
                ins.set_ylim(lo - pad, hi + pad)
                if ax.get_xscale() == "log":
                    ins.set_xscale("log", base=2)
                    ins.set_xticks(embeds, [f"{int(e)}" for e in embeds])
                    ins.minorticks_off()
                ins.tick_params(labelsize=7)
                ins.set_title("zoom on FM curves", fontsize=7)
                ax.indicate_inset_zoom(ins, edgecolor="#444444")
    handles, labs = axes[0].get_legend_handles_labels()
    fig.legend(handles, labs, loc="outside lower center", ncols=min(len(labs), 6))
    return fig
