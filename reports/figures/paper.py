"""Figures of the paper's remaining questions: Q5's tracking by level, Q3's within-map r per selection rule and
N_ref, and Q3's style recognition (top-k accuracy against k). Inputs are the answers' tables (this module only
draws)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from reports.figures.style import GREY, PALETTE, new_figure, styled


@styled
def tracking_by_level(by_level: pd.DataFrame, control: pd.DataFrame | None = None):
    """Per difficulty level: hand tracking error (cm) and the share of the original's good cuts kept (%), for the
    tracked K rollouts and, where given, the world's own plays tracked (the control)."""
    fig, axes = new_figure(9.0, 3.4, 1, 2)
    sets = [("K rollouts → P", by_level)] + ([("world plays → P (control)", control)] if control is not None else [])
    levels = [d for d in by_level["difficulty"] if d != "all"]
    if control is not None:
        levels += [d for d in control["difficulty"] if d != "all" and d not in levels]
    x = np.arange(len(levels))
    width = 0.8 / len(sets)
    for ax, col, scale, label in (
        (axes[0], "hand_cm", 1.0, "hand tracking error (cm)"),
        (axes[1], "good_cuts_kept", 100.0, "good cuts kept by the body (%)"),
    ):
        for j, (name, tbl) in enumerate(sets):
            t = tbl.set_index("difficulty").reindex(levels)
            ax.bar(
                x - 0.4 + width * (j + 0.5),
                scale * t[col].to_numpy(float),
                width * 0.9,
                color=PALETTE[j % len(PALETTE)],
                label=name,
            )
        ax.set_xticks(x, levels)
        ax.set_xlabel("map difficulty")
        ax.set_ylabel(label)
    axes[1].set_ylim(0, 105)
    axes[0].legend(loc="upper left")
    return fig


@styled
def within_r_by_rule(calib: pd.DataFrame, shortcut: pd.DataFrame | None = None):
    """Within-map r of K with the human score per N_ref, one group of bars per selection rule (N ∪ R pairs); and,
    where given, the shortcut baseline's within-map r and the partial r of each rule's rows beyond it (N)."""
    ncols = 2 if shortcut is not None and len(shortcut) else 1
    fig, axes = new_figure(5.0 * ncols, 3.6, 1, ncols)
    axes = np.atleast_1d(axes)
    c = calib[calib["pairs_set"] == "N ∪ R"]
    rules = list(dict.fromkeys(c["rule"]))
    n_refs = sorted(c["n_ref"].unique())
    width = 0.8 / max(1, len(rules))
    for j, rule in enumerate(rules):
        g = c[c["rule"] == rule].set_index("n_ref").reindex(n_refs)
        axes[0].bar(
            np.arange(len(n_refs)) - 0.4 + width * (j + 0.5),
            g["within_r"].to_numpy(float),
            width * 0.9,
            color=PALETTE[j % len(PALETTE)],
            label=str(g["variant"].dropna().iloc[0]).split("(", 1)[-1][:-1],
        )
    axes[0].axhline(0, color=GREY, lw=0.8)
    axes[0].set_xticks(range(len(n_refs)), [f"N_ref {int(n)}" for n in n_refs])
    axes[0].set_xlabel("exemplars (N_ref)")
    axes[0].set_ylabel("within-map r (K, human)")
    axes[0].legend(loc="upper left")
    if ncols == 2:
        s = shortcut.reset_index(drop=True)
        vals = np.r_[s["within_r"].iloc[0], s["partial_within_r"].iloc[1:].to_numpy(float)]
        names = ["quantile alone\n(within r)"] + [
            f"{p.split(' (')[0].removeprefix('K ')}\n{'paper' if 'paper' in p else 'psp extra'}\n(partial r)"
            for p in s["predictor"].iloc[1:]
        ]
        colours = [GREY] + [PALETTE[i % len(PALETTE)] for i in range(len(vals) - 1)]
        axes[1].bar(range(len(vals)), vals, 0.7, color=colours)
        axes[1].axhline(0, color=GREY, lw=0.8)
        axes[1].set_xticks(range(len(vals)), names, fontsize=7)
        axes[1].set_xlabel("predictor (N pairs)")
        axes[1].set_ylabel("within-map r with the human score")
    return fig


@styled
def topk_curves(tbl: pd.DataFrame, per: str = "acc_trajectory"):
    """Top-k accuracy against k per set (real segments, each N_ref's generated ones), chance dashed."""
    fig, ax = new_figure(6.0, 3.8)
    for j, (name, g) in enumerate(tbl.groupby("set", sort=False)):
        g = g.sort_values("k")
        ls = ":" if (g["kind"] == "train").all() else "-"
        ax.plot(g["k"], 100 * g[per], marker="o", ms=3.5, ls=ls, color=PALETTE[j % len(PALETTE)], label=name)
    ch = tbl.drop_duplicates("k").sort_values("k")
    ax.plot(ch["k"], 100 * ch["chance"], ls="--", color=GREY, label="chance (k / players)")
    ax.set_xticks(range(1, 11))
    ax.set_ylim(0, 102)
    ax.set_xlabel("k (the player among the classifier's top k)")
    ax.set_ylabel(f"top-k accuracy per {'trajectory' if per == 'acc_trajectory' else 'segment'} (%)")
    ax.legend(loc="lower right", fontsize=7)
    return fig


@styled
def hand_traces(tr: dict):
    """An elite and a novice player on one map (columns): hand height (top) and hand speed (bottom) over time, left
    and right hand, generated (solid), the player's real play (dotted, where present) and the physics body tracking
    the rollout (dashed, where present)."""
    fig, axes = new_figure(10.0, 5.6, 2, 2, sharex=True)
    for col, who in enumerate(("elite", "novice")):
        for kind, ls, alpha in (("generated", "-", 1.0), ("real", ":", 0.8), ("tracked", "--", 0.8)):
            key = f"{who}_{kind}"
            if f"{key}_pos" not in tr:
                continue
            pos, speed = np.asarray(tr[f"{key}_pos"], float), np.asarray(tr[f"{key}_speed"], float)
            t = np.arange(len(pos)) / 60.0
            for h, hand in enumerate(("left", "right")):
                c = PALETTE[h]
                axes[0, col].plot(t, pos[:, h, 1], ls=ls, lw=1.0, color=c, alpha=alpha, label=f"{hand}, {kind}")
                axes[1, col].plot(t, speed[:, h], ls=ls, lw=0.8, color=c, alpha=alpha, label=f"{hand}, {kind}")
        axes[0, col].set_title(f"{who} ({tr[who]})")
        axes[0, col].set_ylabel("hand height (m)")
        axes[1, col].set_ylabel("hand speed (m/s)")
        axes[0, col].set_xlabel("song time (s)")
        axes[1, col].set_xlabel("song time (s)")
    axes[0, 0].legend(loc="upper right", fontsize=7)
    return fig
