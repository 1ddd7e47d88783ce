"""Figure functions: return Figures, never touch pyplot's global state, label their axes, draw what they claim."""

from __future__ import annotations

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from reports.figures import density, paper, raincloud, sweep, synthetic
from reports.figures.style import PALETTE, export_png, export_svg, new_figure, report_style


def _sweep_frame(crowded: bool) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = []
    for i, m in enumerate(["fm:none", "fm:K", "fm:P", "fm:KP"]):
        for k in (2, 4, 8, 16):
            for s in range(3):
                mse = 0.01 - 0.0005 * i + rng.normal(0, 1e-4) if crowded else 0.01 + 0.01 * i
                rows.append((m, k, s, mse, 0.9 - 0.01 * i))
    for s in range(3):
        rows.append(("mean", np.nan, s, 0.05 + rng.normal(0, 1e-3), 0.0))
    return pd.DataFrame(rows, columns=["model", "embed", "seed", "mse", "r"])


def _labelled(fig: Figure):
    for ax in fig.axes:
        if not ax.get_visible() or ax.get_label() == "<colorbar>":
            continue
        if ax.get_subplotspec() is None:  # insets carry no labels of their own
            continue
        assert ax.get_xlabel() and ax.get_ylabel(), f"unlabelled axes {ax}"


def test_figures_return_figures_without_pyplot_state():
    plt.close("all")
    rng = np.random.default_rng(1)
    t = rng.uniform(0.2, 1, 500)
    figs = [
        density.density(t, t + rng.normal(0, 0.05, t.size)),
        density.density_grid({"a": (t, t), "b": (t, t * 0.9)}),
        raincloud.raincloud({"a": rng.normal(0, 1, 100), "b": rng.normal(1, 1, 30)}, xlabel="residual (score)"),
        sweep.sweep(_sweep_frame(True)),
        synthetic.percentile_by_difficulty(
            pd.DataFrame(
                {
                    "difficulty": ["Hard", "Easy"] * 20,
                    "variant": ["K"] * 20 + ["P"] * 20,
                    "percentile": rng.uniform(0, 100, 40),
                }
            )
        ),
        synthetic.selection_vs_argmax(
            pd.DataFrame(
                {
                    "n_traj": [1, 4, 16, 64] * 10,
                    "score": rng.uniform(0, 1, 40),
                    "selection": ["argmax", "torchsaber"] * 20,
                }
            )
        ),
        synthetic.calibration_scatter(pd.DataFrame({"human": t[:30], "synthetic": t[:30] + 0.02, "source": "K"})),
    ]
    for fig in figs:
        assert isinstance(fig, Figure)
        _labelled(fig)
    assert plt.get_fignums() == []  # nothing registered with pyplot


def test_figure_draws_into_given_axes():
    fig, ax = new_figure()
    out = density.density([0.1, 0.5, 0.9], [0.2, 0.5, 0.8], ax=ax, gridsize=5)
    assert out is fig
    assert ax.get_xlabel().startswith("true score")


def test_style_context_restores_rcparams():
    before = matplotlib.rcParams["font.size"], list(matplotlib.rcParams["axes.prop_cycle"])
    with report_style():
        assert matplotlib.rcParams["axes.prop_cycle"].by_key()["color"] == PALETTE
    assert (matplotlib.rcParams["font.size"], list(matplotlib.rcParams["axes.prop_cycle"])) == before


def test_sweep_has_se_bars_and_inset_only_when_crowded():
    fig = sweep.sweep(_sweep_frame(True))
    mse_ax = fig.axes[0]
    assert len(mse_ax.containers) == 4  # one errorbar container per FM config
    se = mse_ax.containers[0].lines[2][0].get_segments()
    assert all(seg[1][1] > seg[0][1] for seg in se)  # non-zero SE bars over seeds
    assert len(mse_ax.child_axes) == 1  # inset zoom, FM curves crowd under the Mean line
    far = sweep.sweep(_sweep_frame(False))
    assert len(far.axes[0].child_axes) == 0
    legend_texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"fm:none", "fm:K", "fm:P", "fm:KP", "mean"} <= set(legend_texts)


def test_raincloud_one_row_per_nonempty_group():
    fig = raincloud.raincloud({"x": [1.0, 2.0, 3.0], "empty": [np.nan], "y": [2.0, 2.5, 4.0]}, xlabel="v")
    labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert labels == ["x", "y"]


def test_exports_are_deterministic_images():
    fig = raincloud.raincloud({"x": [1.0, 2.0, 3.0]}, xlabel="v", seed=3)
    png = export_png(fig)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png == export_png(fig)
    assert export_svg(fig).lstrip().startswith(b"<?xml")


@pytest.mark.parametrize("bad", [{}, {"only_nan": [np.nan]}])
def test_raincloud_with_nothing_to_draw_still_returns_a_labelled_figure(bad):
    fig = raincloud.raincloud(bad, xlabel="v")
    assert fig.axes[0].get_xlabel() == "v"


def test_paper_question_figures_are_labelled_and_draw_their_bars():
    by = pd.DataFrame(
        {"difficulty": ["Easy", "Hard", "all"], "hand_cm": [1.0, 3.0, 2.0], "good_cuts_kept": [0.98, 0.9, 0.94]}
    )
    fig = paper.tracking_by_level(by, by.assign(hand_cm=by["hand_cm"] * 2))
    _labelled(fig)
    heights = sorted(round(p.get_height(), 6) for p in fig.axes[0].patches)
    assert heights == [1.0, 2.0, 3.0, 6.0]  # the two levels of both sets, "all" left out
    calib = pd.DataFrame(
        {
            "rule": ["best", "best", "skill", "skill"],
            "n_ref": [0, 5, 0, 5],
            "variant": [
                "K N_ref=0 (paper: best of 32)",
                "K N_ref=5 (paper: best of 32)",
                "K N_ref=0 (psp extra: skill-matched)",
                "K N_ref=5 (psp extra: skill-matched)",
            ],
            "pairs_set": "N ∪ R",
            "within_r": [0.05, 0.2, 0.1, 0.6],
        }
    )
    short = pd.DataFrame(
        {
            "predictor": [
                "skill quantile on the agents' scores (no rollout of the player)",
                "K N_ref=5 (paper: best of 32)",
            ],
            "within_r": [0.5, 0.2],
            "partial_within_r": [np.nan, 0.1],
        }
    )
    fig = paper.within_r_by_rule(calib, short)
    _labelled(fig)
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
        "paper: best of 32",
        "psp extra: skill-matched",
    ]
    tbl = pd.DataFrame(
        [
            {"set": s, "kind": kind, "k": k, "acc_trajectory": min(1, a * k), "chance": k / 10}
            for s, kind, a in (("real", "real", 0.3), ("K N_ref=5", "generated", 0.15))
            for k in range(1, 11)
        ]
    )
    _labelled(paper.topk_curves(tbl))
    tr = {
        "elite": np.array("p1"),
        "novice": np.array("p2"),
        "elite_generated_pos": np.zeros((60, 2, 3)),
        "elite_generated_speed": np.ones((60, 2)),
        "novice_generated_pos": np.zeros((60, 2, 3)),
        "novice_generated_speed": np.ones((60, 2)),
    }
    _labelled(paper.hand_traces(tr))
