"""Robo-Saber against humans: percentile by difficulty, selection vs argmax, skill calibration, and the
paper's questions (``ntraj_vs_argmax`` for Q2, ``calibration_pairs`` for Q3).

Inputs are tidy frames computed by ``reports.metrics`` (this module only draws).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from reports.figures.style import PALETTE, SCORE_UNIT, ensure_ax, new_figure, styled
from reports.metrics import pearson_r


def _order_difficulty(values) -> list:
    known = ["Easy", "Normal", "Hard", "Expert", "ExpertPlus"]
    vals = list(dict.fromkeys(values))
    return sorted(vals, key=lambda v: (known.index(v) if v in known else len(known), str(v)))


@styled
def percentile_by_difficulty(
    frame: pd.DataFrame, ax=None, variant: str = "variant", points: bool = False, seed: int = 0
):
    """Box per (difficulty, variant) of Robo-Saber's percentile among humans on the same map.

    ``points`` also draws each row (one map) as a jittered dot over its box.
    """
    ax = ensure_ax(ax, 8.0, 3.8)
    diffs = _order_difficulty(frame["difficulty"])
    variants = list(dict.fromkeys(frame[variant]))
    width = 0.8 / len(variants)
    for j, v in enumerate(variants):
        data = [
            frame.loc[(frame["difficulty"] == d) & (frame[variant] == v), "percentile"].dropna().to_numpy()
            for d in diffs
        ]
        pos = [i - 0.4 + width * (j + 0.5) for i in range(len(diffs))]
        keep = [(p, x) for p, x in zip(pos, data) if x.size]
        if not keep:
            continue
        bp = ax.boxplot(
            [x for _, x in keep],
            positions=[p for p, _ in keep],
            widths=width * 0.85,
            patch_artist=True,
            showfliers=False,
            medianprops=dict(color="black"),
        )
        for patch in bp["boxes"]:
            patch.set(facecolor=PALETTE[j % len(PALETTE)], alpha=0.75 if not points else 0.35)
        if points:
            rng = np.random.default_rng(seed)
            for p, x in keep:
                ax.scatter(
                    p + rng.uniform(-0.3, 0.3, x.size) * width,
                    x,
                    s=10,
                    color=PALETTE[j % len(PALETTE)],
                    edgecolor="black",
                    linewidth=0.3,
                    zorder=3,
                )
        ax.plot([], [], color=PALETTE[j % len(PALETTE)], lw=6, alpha=0.75, label=str(v))
    ax.axhline(50, color="#777777", ls="--", lw=0.8)
    ax.set_xticks(range(len(diffs)), [str(d) for d in diffs])
    ax.set_xlim(-0.6, len(diffs) - 0.4)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("map difficulty")
    ax.set_ylabel("percentile among humans on the map (%)")
    ax.legend(title=variant, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return ax.figure


@styled
def selection_vs_argmax(frame: pd.DataFrame, ax=None, x: str = "n_traj", y: str = "score", hue: str = "selection"):
    """Mean score (± SE) against the number of sampled trajectories, one line per selection rule."""
    ax = ensure_ax(ax, 6.0, 3.8)
    groups = frame.groupby(hue, sort=True) if hue in frame else [("all", frame)]
    for i, (name, g) in enumerate(groups):
        agg = g.groupby(x)[y].agg(["mean", "std", "count"]).reset_index()
        se = agg["std"].fillna(0) / np.sqrt(agg["count"])
        if pd.api.types.is_numeric_dtype(agg[x]):
            ax.errorbar(
                agg[x],
                agg["mean"],
                yerr=se,
                marker="o",
                ms=4,
                capsize=2.5,
                label=str(name),
                color=PALETTE[i % len(PALETTE)],
            )
        else:
            ax.errorbar(
                np.arange(len(agg)) + 0.1 * i,
                agg["mean"],
                yerr=se,
                fmt="o",
                capsize=2.5,
                label=str(name),
                color=PALETTE[i % len(PALETTE)],
            )
            ax.set_xticks(range(len(agg)), agg[x].astype(str))
    xs = pd.to_numeric(frame[x], errors="coerce").dropna() if x in frame else pd.Series(dtype=float)
    if len(xs) and xs.min() > 0 and xs.max() / xs.min() >= 8:
        ax.set_xscale("log", base=2)
        ticks = np.sort(xs.unique())
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()
    ax.set_xlabel(
        "candidate trajectories N_traj (count)"
        if x == "n_traj"
        else "trajectory selection rule"
        if x == "selection"
        else x
    )
    ax.set_ylabel(f"mean {SCORE_UNIT}")
    ax.legend(title=hue)
    return ax.figure


@styled
def calibration_scatter(frame: pd.DataFrame, ax=None, hue: str = "source"):
    """Per-player mean synthetic score against mean human score, with y = x."""
    ax = ensure_ax(ax, 7.6, 4.2)
    groups = frame.groupby(hue, sort=True) if hue in frame else [("synthetic", frame)]
    allv = np.concatenate([frame["human"].to_numpy(float), frame["synthetic"].to_numpy(float)])
    lo, hi = float(np.nanmin(allv)), float(np.nanmax(allv))
    pad = 0.03 * (hi - lo or 1)
    for i, (name, g) in enumerate(groups):
        r = pearson_r(g["human"], g["synthetic"]) if len(g) >= 3 else float("nan")
        ax.scatter(
            g["human"],
            g["synthetic"],
            s=14,
            alpha=0.7,
            color=PALETTE[i % len(PALETTE)],
            label=f"{name} (r = {r:.2f}, {len(g)} players)",
            lw=0,
        )
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], ls="--", color="#777777", lw=1, label="y = x")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_aspect("equal")
    ax.set_xlabel(f"player's mean human {SCORE_UNIT}")
    ax.set_ylabel(f"player's mean Robo-Saber {SCORE_UNIT}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0))
    return ax.figure


@styled
def ntraj_vs_argmax(table: pd.DataFrame, ax=None):
    """Q2: mean score (± SE) of best-of-N_traj against N_traj, argmax as a dashed line with its SE band.

    ``table`` has columns selection ("best" / "argmax"), n_traj, mean, se, pairs (``questions.q2_selection``).
    """
    ax = ensure_ax(ax, 6.0, 3.8)
    best = table[table["selection"] == "best"].sort_values("n_traj")
    arg = table[table["selection"] == "argmax"]
    if len(best):
        ax.errorbar(
            best["n_traj"],
            best["mean"],
            yerr=best["se"].fillna(0),
            marker="o",
            ms=4,
            capsize=2.5,
            color=PALETTE[0],
            label="best of N_traj (TorchSaber)",
        )
    if len(arg):
        m, se = float(arg["mean"].iloc[0]), float(np.nan_to_num(arg["se"].iloc[0]))
        ax.axhline(m, color=PALETTE[3], ls="--", lw=1.2, label="argmax (most likely chunk)")
        ax.axhspan(m - se, m + se, color=PALETTE[3], alpha=0.15, lw=0)
    xs = best["n_traj"].to_numpy(float) if len(best) else np.array([1.0])
    ax.set_xscale("log", base=2)
    ax.set_xticks(xs, [f"{t:g}" for t in xs])
    ax.minorticks_off()
    ax.set_xlabel("candidate trajectories per chunk N_traj (count)")
    ax.set_ylabel(f"mean {SCORE_UNIT}")
    ax.legend(loc="lower right")
    return ax.figure


MAX_SCATTER = 1500  # points drawn per variant and panel (seeded subsample)


@styled
def calibration_pairs(frames: dict[str, pd.DataFrame], seed: int = 0):
    """Q3: simulated against human score per pair, one column per variant: pooled (top row) and within maps
    (bottom row, each map's means removed); r in each panel.

    Each frame has columns human, sim, human_w, sim_w (``questions.q3_calibration``).
    """
    names = list(frames)
    ncols = max(1, len(names))
    fig, axes = new_figure(2.7 * ncols + 0.6, 5.6, 2, ncols)
    axes = np.asarray(axes).reshape(2, ncols)
    rng = np.random.default_rng(seed)
    for row, (xc, yc, what) in enumerate((("human", "sim", "pooled"), ("human_w", "sim_w", "within maps"))):
        vals = (
            np.concatenate([frames[n][[xc, yc]].to_numpy(float).ravel() for n in names])
            if names
            else np.array([0.0, 1.0])
        )
        vals = vals[np.isfinite(vals)]
        lo, hi = (float(vals.min()), float(vals.max())) if vals.size else (0.0, 1.0)
        pad = 0.03 * (hi - lo or 1)
        for i, name in enumerate(names):
            ax = axes[row, i]
            g = frames[name][[xc, yc]].dropna()
            r = pearson_r(g[xc], g[yc]) if len(g) >= 3 else float("nan")
            pts = g if len(g) <= MAX_SCATTER else g.iloc[rng.choice(len(g), MAX_SCATTER, replace=False)]
            ax.scatter(pts[xc], pts[yc], s=7, alpha=0.5, lw=0, color=PALETTE[i % len(PALETTE)])
            ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], ls="--", color="#777777", lw=1)
            ax.set_xlim(lo - pad, hi + pad)
            ax.set_ylim(lo - pad, hi + pad)
            ax.set_aspect("equal")
            ax.set_title(f"{name}\n{what}: r = {r:.2f}, {len(g)} pairs", fontsize=8)
            unit = "score" if row == 0 else "score − map mean"
            ax.set_xlabel(f"human {unit}")
            ax.set_ylabel(f"simulated {unit}")
    return fig
