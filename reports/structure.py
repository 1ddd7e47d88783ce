"""Stage 2: turn ``Stats`` into a ``Report`` tree (sections per question, figures made here).

A figure whose inputs are missing is replaced by a ``Note`` saying why; nothing is drawn empty.
"""

from __future__ import annotations

import datetime as _dt
import math
import platform

import numpy as np
import pandas as pd

from psp import __version__ as psp_version
from reports import questions as Q
from reports.describe import Stats
from reports.figures import density, paper, raincloud, sweep, synthetic
from reports.figures.style import SCORE_UNIT
from reports.inputs import ReportInputs
from reports.leaderboard import leaderboard_section
from reports.tree import FigureBlock, Link, Note, Paragraph, Report, Section, Table, format_value

DIFF_ORDER = ["Easy", "Normal", "Hard", "Expert", "ExpertPlus"]
MAX_DENSITY_PANELS = 6
FEW_PAIRS = 30  # below this many test pairs the summary warns that its statistics are weak


def provenance(inp: ReportInputs, st: Stats, now: _dt.datetime | None = None) -> dict:
    import matplotlib
    import scipy

    now = now or _dt.datetime.now(_dt.UTC)
    man = inp.manifest or {}
    return {
        "generated (UTC)": now.strftime("%Y-%m-%d %H:%M:%S"),
        "psp version": psp_version,
        "workspace": str(inp.workspace),
        "fit results": str(inp.run_dir),
        "workspace seed": str(man.get("seed", "unknown")),
        "fit seeds": ", ".join(map(str, st.seeds)) if st.seeds else "none",
        "bootstrap": "cluster bootstrap over maps, 95 % percentile CI",
        "python / numpy / scipy / matplotlib": (
            f"{platform.python_version()} / {np.__version__} / {scipy.__version__} / {matplotlib.__version__}"
        ),
        "input files (sha256 prefix)": dict(inp.files),
        "manifest": man,
        **(
            {"fit run (metrics.json meta)": inp.metrics["meta"]}
            if isinstance((inp.metrics or {}).get("meta"), dict)
            else {}
        ),
    }


def _summary_blocks(st: Stats) -> list:
    if st.summary is None:
        return [
            Note(
                "No fit results yet: run `psp fit --workspace WS` to compare models. "
                "The sections below show what this workspace already holds."
            )
        ]
    s = st.summary
    tbl = pd.DataFrame(
        {
            "configuration": [f"{c} (diagnostic)" if Q.is_diagnostic(c) else c for c in s["config"]],
            "MSE": s["mse"],
            "± SE": s["mse_se"],
            "MSE 95% CI (maps)": [
                f"[{lo:.4g}, {hi:.4g}]" if math.isfinite(lo) and math.isfinite(hi) else "–"
                for lo, hi in zip(s["mse_lo"], s["mse_hi"])
            ],
            "r": s["r"],
            f"p vs {st.reference} (BH)": s["p_adj"],
            "effect (rank-biserial)": s["effect_rb"],
            "verdict": s["verdict"],
            "pairs": s["n_pairs"],
            "seeds": s["n_seeds"],
        }
    )
    results = s[~s["config"].map(Q.is_diagnostic)]
    best = (results if len(results) else s).iloc[0]
    words = (
        f"Lowest test MSE: {best['config']} ({format_value(best['mse'], '.4g')} ± "
        f"{format_value(best['mse_se'], '.2g')}); reference for the tests is {st.reference} ({st.reference_kind})."
    )
    if len(results) < len(s):
        words += (
            " Oracle rows are a world-only diagnostic (the world's own motion model replaying the true "
            "player: what a perfect player model would give), listed for scale, never a result."
        )
    caption = (
        "Each model at its best embedding size (chosen on these test pairs, so optimistic for FM). "
        "MSE in score fraction²: mean over seeds, ± SE over seeds (or over pairs with one seed); CI: cluster "
        "bootstrap resampling maps. r: Pearson, mean over seeds (CIs in the accuracy section). "
        "p: two-sided Wilcoxon signed-rank on paired squared errors against the reference, "
        "Benjamini–Hochberg adjusted over every configuration of the sweep; effect < 0 means smaller "
        "errors than the reference. Verdicts use α = 0.05."
    )
    blocks = [Paragraph(words)]
    n_min = int(s["n_pairs"].min())
    if n_min < FEW_PAIRS:
        blocks.append(
            Note(
                f"Only {n_min} test pairs: too few for the tests and intervals to mean much; "
                "build a larger world or use a larger test split."
            )
        )
    return blocks + [
        Table(
            caption,
            tbl,
            {
                "MSE": ".4g",
                "± SE": ".2g",
                "r": ".3f",
                f"p vs {st.reference} (BH)": ".2g",
                "effect (rank-biserial)": ".2f",
            },
            key="summary",
        )
    ]


def _accuracy_section(st: Stats, seed: int) -> Section:
    sec = Section("How accurate is each configuration?", key="accuracy")
    if st.summary is None:
        sec.blocks.append(Note("Omitted: no fit predictions (fit/predictions.csv)."))
        return sec
    names = list(st.density)[:MAX_DENSITY_PANELS]
    sec.blocks.append(
        FigureBlock(
            f"Predicted vs true score on the test pairs, one panel per model (best embedding; all seeds pooled; "
            f"{'first ' + str(MAX_DENSITY_PANELS) + ' by MSE; ' if len(st.density) > MAX_DENSITY_PANELS else ''}"
            "dashed: y = x).",
            density.density_grid({n: st.density[n] for n in names}),
            key="density",
        )
    )
    sec.blocks.append(
        FigureBlock(
            "Residuals (predicted − true) per model: half-violin density, jittered pairs (≤ 400 shown), "
            "box = quartiles.",
            raincloud.raincloud(
                st.residuals, xlabel=f"residual, predicted − true {SCORE_UNIT}", ref=0.0, seed=seed, ylabel="model"
            ),
            key="residuals",
        )
    )
    if st.per_difficulty is not None:
        pdf = st.per_difficulty
        diffs = sorted(
            pdf["difficulty"].dropna().unique(), key=lambda d: (DIFF_ORDER.index(d) if d in DIFF_ORDER else 99, str(d))
        )
        order = list(st.summary["config"])
        n = pdf.groupby("difficulty")["n"].max()
        for metric, spec, what in (("mse", ".4g", "MSE (score fraction²)"), ("r", ".3f", "Pearson r")):
            wide = pdf.pivot(index="config", columns="difficulty", values=metric).reindex(index=order, columns=diffs)
            wide.columns = [f"{d} (n={int(n[d])})" for d in diffs]
            wide = wide.reset_index()
            sec.blocks.append(
                Table(
                    f"Per-difficulty {what} of each model (best embedding, seed-averaged predictions; n = pairs).",
                    wide,
                    {c: spec for c in wide.columns if c != "config"},
                    key=f"per_difficulty_{metric}",
                )
            )
    cfg = st.summary[
        [
            "config",
            "r_pooled",
            "r_fisher_lo",
            "r_fisher_hi",
            "r_boot_lo",
            "r_boot_hi",
            "spearman",
            "mse_lo",
            "mse_hi",
            "n_maps",
        ]
    ]
    sec.blocks.append(
        Table(
            "Correlations of the seed-averaged predictions with two 95 % CIs (Fisher z; cluster "
            "bootstrap over maps), Spearman ρ, and the MSE's cluster-bootstrap CI.",
            cfg,
            {c: ".3f" for c in cfg.columns if c.startswith(("r", "spear"))} | {"mse_lo": ".4g", "mse_hi": ".4g"},
            key="correlations",
        )
    )
    return sec


def _sweep_section(st: Stats) -> Section:
    sec = Section("Does side information help across embedding sizes?", key="sweep")
    if st.per_seed is None:
        sec.blocks.append(Note("Omitted: no fit predictions."))
        return sec
    ps = st.per_seed
    if ps["embed"].notna().sum() == 0 or ps.loc[ps["embed"].notna(), "embed"].nunique() < 2:
        sec.blocks.append(Note("Sweep figure omitted: fewer than two FM embedding sizes in the predictions."))
    else:
        flat = ps[
            ps["embed"].isna()
            & ps["model"].isin(["mean", *[m for m in ps["model"].unique() if m.startswith("player_sim")]])
        ]
        sec.blocks.append(
            FigureBlock(
                "Test MSE and Pearson r against FM embedding size (paper Fig. 9): mean over seeds ± SE over seeds; "
                "dashed lines: baselines (band = SE). The inset zooms on the FM curves when they crowd.",
                sweep.sweep(pd.concat([ps[ps["embed"].notna()], flat])),
                key="sweep",
            )
        )
    c = st.configs.sort_values(["model", "embed"])
    tbl = c[["config", "mse", "mse_se", "r", "wilcoxon_W", "p", "p_adj", "effect_rb", "verdict", "n_seeds"]]
    sec.blocks.append(
        Table(
            f"Every configuration against {st.reference}: Wilcoxon W, raw p, BH-adjusted p, "
            "matched-pairs rank-biserial effect.",
            tbl,
            {
                "mse": ".4g",
                "mse_se": ".2g",
                "r": ".3f",
                "wilcoxon_W": ".0f",
                "p": ".2g",
                "p_adj": ".2g",
                "effect_rb": ".2f",
            },
            key="sweep_table",
        )
    )
    return sec


def _ranking_section(st: Stats) -> Section:
    sec = Section("How well would it rank maps for a player?", key="ranking")
    if st.ranking is None:
        sec.blocks.append(Note("Omitted: no fit predictions."))
        return sec
    lo, hi = st.ranking_band
    sec.blocks.append(
        Table(
            f"Per-player ranking of their test maps, averaged over players: Spearman ρ, NDCG@10 (gain = true "
            f"score), and hit rate in the band [{lo:.3g}, {hi:.3g}] (top-10 maps predicted inside the band whose "
            "true score lands there; players with no prediction in the band are skipped).",
            st.ranking,
            {"spearman": ".3f", "ndcg": ".4f", "hit_rate": ".3f"},
            key="ranking",
        )
    )
    return sec


def _synthetic_section(st: Stats, inp: ReportInputs, seed: int) -> Section:
    sec = Section("How do Robo-Saber's scores compare with humans?", key="synthetic")
    if st.score_groups:
        sec.blocks.append(
            FigureBlock(
                "Score distributions: humans and each Robo-Saber variant (K: own exemplars and the prediction "
                "selection — skill-matched where K has such rows, else best of 32 — per N_ref; elite: the elite "
                "player's exemplars on N maps) and the oracle, a world-only diagnostic "
                "upper bound (half-violin, points, quartile box).",
                raincloud.raincloud(st.score_groups, xlabel=SCORE_UNIT, seed=seed, ylabel="source"),
                key="scores",
            )
        )
    else:
        sec.blocks.append(Note("Score distributions omitted: no human or synthetic score tables."))
    if not inp.synthetic:
        sec.blocks.append(
            Note(
                "Robo-Saber figures omitted: no synthetic scores in this workspace "
                "(percentiles, selection vs argmax, skill calibration)."
            )
        )
    return sec


MAX_TABLE_ROWS = 40  # per-map tables longer than this show their first rows (all rows are in questions.json)
ORACLE_WORDS = (
    "The oracle is the world's own motion model replaying the true player with fresh draws: a "
    "world-only diagnostic upper bound, not a result."
)


def _notes(ans) -> list:
    return [Note(n) for n in ans.notes]


def _question_section(title: str, key: str, ans) -> Section:
    """A question's section opened with its notes and, when answered, its headline."""
    sec = Section(title, key=key)
    sec.blocks += _notes(ans)
    if ans.available and ans.headline:
        sec.blocks.append(Paragraph(ans.headline))
    return sec


def _q1_section(ans, seed: int) -> Section:
    sec = _question_section("Q1: Does elite Robo-Saber play like a strong human?", "q1", ans)
    if not ans.available:
        return sec
    paper = "paper_by_level" in ans.tables
    if paper:
        sec.blocks += _q1_paper_blocks(ans, seed)
    if "by_difficulty" not in ans.tables:
        return sec
    extra = "psp extra, an elite training player's exemplars drawn per job. " if paper else ""
    sec.blocks.append(
        FigureBlock(
            extra + "Elite Robo-Saber (conditioned on an elite player's exemplars, one row per N map): its percentile "
            "among all human scores on the same map, by map difficulty; each dot is a map, boxes are quartiles (50 % "
            "dashed: the median human). Mid-rank percentile (ties count half).",
            synthetic.percentile_by_difficulty(ans.plot["percentiles"], points=True, seed=seed),
            key="percentiles",
        )
    )
    sec.blocks.append(
        Table(
            extra + "Median percentile of elite Robo-Saber per difficulty (maps = N maps with human "
            "scores; q25/q75: quartiles over maps; share above the median human).",
            ans.tables["by_difficulty"],
            {"median_percentile": ".1f", "q25": ".1f", "q75": ".1f", "share_above_median_human": ".2f"},
            key="q1_by_difficulty",
        )
    )
    pm = ans.tables["per_map"]
    more = f" First {MAX_TABLE_ROWS} of {len(pm)} maps; all are in questions.json." if len(pm) > MAX_TABLE_ROWS else ""
    sec.blocks.append(
        Table(
            extra + "Per map: elite player, elite Robo-Saber score, median human score, humans on the "
            "map and the percentile." + more,
            pm.head(MAX_TABLE_ROWS),
            {"score": ".3f", "human_median": ".3f", "percentile": ".1f"},
            key="q1_per_map",
        )
    )
    return sec


def _q1_paper_blocks(ans, seed: int) -> list:
    """The paper's Q1 protocol: percentiles by level per N_ref (figure, table), N_ref 5 against 0, per map."""
    pct = {c: ".1f" for c in ("median_percentile", "q25", "q75", "median_nref0", "median_nref5", "percentile")}
    tests = {"W": ".0f", "p": ".2g", "p_adj": ".2g", "effect_rb": "+.2f"}
    pm = ans.tables["paper_per_map"]
    more = f" First {MAX_TABLE_ROWS} of {len(pm)} rows; all are in questions.json." if len(pm) > MAX_TABLE_ROWS else ""
    blocks = [
        FigureBlock(
            "Paper protocol: elite held-out players (the top 5 % by R score), each with one exemplar set on every "
            "map, on the most-played maps of each difficulty; the percentile of each rollout (best of N_traj) among "
            "the human scores of its map, by level, for N_ref 0, 1 and 5; each dot a rollout, boxes are quartiles "
            "(50 % dashed: the median human).",
            synthetic.percentile_by_difficulty(ans.plot["paper_percentiles"], points=True, seed=seed),
            key="q1_paper_percentiles",
        ),
        Table(
            "Paper protocol, per N_ref and level (all: every level): median percentile with quartiles, the share "
            "above the median human, and the two-sided Wilcoxon signed-rank of percentile − 50 (effect > 0: above "
            "the median human; p_adj: Benjamini–Hochberg over the table).",
            ans.tables["paper_by_level"],
            {**pct, "share_above_median_human": ".2f", **tests},
            key="q1_paper_by_level",
        ),
    ]
    if len(ans.tables["paper_nref5_vs_nref0"]):
        blocks.append(
            Table(
                "Paper protocol, N_ref 5 against N_ref 0 on the same (elite player, map): medians, mean percentile "
                "difference, two-sided Wilcoxon signed-rank (effect > 0: five exemplars rank higher; p_adj: BH "
                "over levels).",
                ans.tables["paper_nref5_vs_nref0"],
                {**pct, "diff": "+.1f", **tests},
                key="q1_paper_nref",
            )
        )
    blocks.append(
        Table(
            "Paper protocol, per map and N_ref: elite players, their mean score, the median of their percentiles, "
            "humans on the map and their median score." + more,
            pm.head(MAX_TABLE_ROWS),
            {"score": ".3f", "human_median": ".3f", "percentile": ".1f"},
            key="q1_paper_per_map",
        )
    )
    return blocks


def _q2_section(ans) -> Section:
    sec = _question_section("Q2: Does choosing among candidate trajectories help?", "q2", ans)
    if not ans.available:
        return sec
    if "paper_variants" in ans.tables:
        sec.blocks.append(
            Table(
                "Paper protocol (Q1's elite held-out players, fixed exemplars and most-played maps), per N_ref: best "
                "of N_traj against argmax on the same (player, map) pairs — means, paired mean difference, two-sided "
                "Wilcoxon signed-rank (p_adj: BH over N_ref), rank-biserial effect (> 0: best of N higher).",
                ans.tables["paper_variants"],
                {
                    "mean_best": ".4f",
                    "mean_argmax": ".4f",
                    "diff_vs_argmax": "+.4f",
                    "W": ".0f",
                    "p": ".2g",
                    "p_adj": ".2g",
                    "effect_rb": "+.2f",
                },
                key="q2_paper",
            )
        )
    if "variants" not in ans.tables:
        return sec
    tbl = ans.tables["variants"]
    n = ans.numbers["n_pairs"]
    sec.blocks.append(
        FigureBlock(
            f"Mean TorchSaber score of the rollout when each chunk keeps the best of N_traj candidates, against "
            f"argmax (the network's most likely chunk, one candidate), on the same {n} pairs (N, N_ref 5, own "
            "exemplars); bars and band: ± SE over pairs.",
            synthetic.ntraj_vs_argmax(tbl),
            key="selection",
        )
    )
    sec.blocks.append(
        Table(
            "Per variant: mean ± SE over the same pairs; difference from argmax (paired mean); two-sided Wilcoxon "
            "signed-rank of the per-pair score differences against argmax (W, p; p_adj: Benjamini–Hochberg over "
            "the N_traj comparisons); matched-pairs rank-biserial effect (> 0: the variant scores higher).",
            tbl,
            {
                "mean": ".4f",
                "se": ".2g",
                "diff_vs_argmax": "+.4f",
                "W": ".0f",
                "p": ".2g",
                "p_adj": ".2g",
                "effect_rb": "+.2f",
            },
            key="q2_variants",
        )
    )
    return sec


def _q3_section(ans, seed: int) -> Section:
    sec = _question_section("Q3: Do simulated scores track each player's skill?", "q3", ans)
    if not ans.available:
        return sec
    why = (
        "Pooled r is mostly map difficulty (a hard map lowers every player's score, human and simulated "
        "alike); within-map r subtracts each map's mean of both scores (maps with ≥ 2 pairs) and is the "
        "personal part: does the agent rank the players of one map as they rank themselves?"
    )
    sec.blocks.append(
        FigureBlock(
            "Simulated against human score per pair (N ∪ R): pooled (left) and within maps (right). "
            + why
            + " "
            + ORACLE_WORDS,
            synthetic.calibration_pairs(ans.plot["calibration"], seed=seed),
            key="calibration",
        )
    )
    sec.blocks.append(
        Table(
            "Pearson r between simulated and human score per pair, pooled (95 % Fisher CI) and within maps, for K "
            "with N_ref 0, 1, 5 exemplars (own; the paper's best of 32 first, psp's skill-matched rows marked as an "
            "extra) and the oracle; rollouts: rows per pair, averaged (one per seed of psp generate). "
            + why
            + " "
            + ORACLE_WORDS,
            ans.tables["variants"],
            {**{c: ".3f" for c in ("pooled_r", "pooled_lo", "pooled_hi", "within_r")}, "rollouts": ".1f"},
            key="q3_variants",
        )
    )
    bd = ans.numbers.get("bootstrap_nref5_vs_nref0")
    if bd:
        frame = pd.DataFrame(
            [
                {
                    "comparison": f"{bd['a']} − {bd['b']}",
                    "within r A": bd["within_r_a"],
                    "within r B": bd["within_r_b"],
                    "difference": bd["diff"],
                    "SE": bd["se"],
                    "95% CI": (f"[{bd['lo']:.3f}, {bd['hi']:.3f}]" if math.isfinite(bd["lo"]) else "–"),
                    "p (one-sided, A > B)": bd["p_one_sided"],
                    "pairs": bd["pairs"],
                    "maps": bd["maps"],
                }
            ]
        )
        sec.blocks.append(
            Table(
                f"Paired bootstrap over pairs ({bd['n_boot']} replicates, seed {bd['seed']}) of the within-map r with "
                "N_ref 5 minus that with N_ref 0, on the pairs both have: each replicate redraws the pairs with "
                "replacement and re-estimates the map means; CI: percentile; p = (1 + #replicates ≤ 0) / "
                "(1 + replicates).",
                frame,
                {
                    "within r A": ".3f",
                    "within r B": ".3f",
                    "difference": "+.3f",
                    "SE": ".3f",
                    "p (one-sided, A > B)": ".2g",
                },
                key="q3_bootstrap",
            )
        )
    sec.blocks += _q3_panels(ans, seed)
    return sec


def _q3_panels(ans, seed: int) -> list:
    """The paper's Q3 panels: density of K against human scores per N_ref, and the raincloud of differences."""
    frames = {n: f for n, f in ans.plot.get("calibration", {}).items() if len(f)}
    if not frames:
        return []
    return [
        FigureBlock(
            "Density of simulated (K) against human score per pair, one panel per N_ref and rule (N ∪ R; dashed: "
            "y = x; MSE and r of K as a predictor of the human score).",
            density.density_grid(
                {n: (f["human"].to_numpy(), f["sim"].to_numpy()) for n, f in frames.items()},
                xlabel=f"human {SCORE_UNIT}",
                ylabel=f"simulated {SCORE_UNIT}",
            ),
            key="q3_density",
        ),
        FigureBlock(
            "Score difference simulated − human per pair and variant (N ∪ R): half-violin density, jittered pairs "
            "(≤ 400 shown), box = quartiles; 0 dashed.",
            raincloud.raincloud(
                {n: (f["sim"] - f["human"]).to_numpy() for n, f in frames.items()},
                xlabel="simulated − human score (fraction of max)",
                ref=0.0,
                seed=seed,
                ylabel="variant",
            ),
            key="q3_differences",
        ),
    ]


def _q4_section(ans, seed: int) -> Section:
    sec = _question_section("Q4: Do synthetic scores improve predictions on unplayed maps?", "q4", ans)
    if not ans.available:
        return sec
    share = ans.numbers.get("gain_share")
    if share is not None and math.isfinite(share):
        m = ans.numbers["mse"]
        sec.blocks.append(
            Paragraph(
                f"Share of the oracle's MSE gain that K captures: (MSE fm:none − MSE fm:K) / (MSE fm:none − MSE "
                f"fm:oracle) = ({m['fm:none']:.4g} − {m['fm:K']:.4g}) / ({m['fm:none']:.4g} − {m['fm:oracle']:.4g}) "
                f"= {share:.2f}. {ORACLE_WORDS}"
            )
        )
    sec.blocks.append(
        Table(
            "Test pairs N: each model at its best embedding size (chosen on N, optimistic for FM alike). MSE in score "
            "fraction², ± SE over seeds (over pairs with one seed; se_over); r: Pearson, mean over seeds. W, p: "
            "two-sided Wilcoxon signed-rank on per-pair squared errors of fm:K against the model (seed-averaged "
            "predictions), p_adj: Benjamini–Hochberg over these comparisons; effect: matched-pairs rank-biserial, "
            "< 0 means fm:K's errors are smaller. Player Sim predicts the synthetic score itself. " + ORACLE_WORDS,
            ans.tables["models"],
            {"mse": ".4g", "mse_se": ".2g", "r": ".3f", "W": ".0f", "p": ".2g", "p_adj": ".2g", "effect_rb": "+.2f"},
            key="q4_models",
        )
    )
    if ans.plot.get("density"):
        sec.blocks.append(
            FigureBlock(
                "Predicted against true score on N per model (best embedding, all seeds pooled; dashed: y = x); "
                "models marked diagnostic use the oracle.",
                density.density_grid(ans.plot["density"]),
                key="q4_density",
            )
        )
    if ans.plot.get("abs_errors"):
        sec.blocks.append(
            FigureBlock(
                "Absolute error |predicted − true| per pair and model on N: half-violin density, jittered pairs "
                "(≤ 400 shown), box = quartiles.",
                raincloud.raincloud(
                    ans.plot["abs_errors"], xlabel="|predicted − true| (fraction of max)", seed=seed, ylabel="model"
                ),
                key="q4_errors",
            )
        )
    return sec


def _q3_rules_section(ans) -> Section:
    sec = _question_section("Q3 by selection rule: where does the personal signal come from?", "q3_rules", ans)
    if not ans.available:
        return sec
    sec.blocks.append(
        Paragraph(
            "The paper keeps the best of N_traj candidates. psp's skill-matched rule (an extra) keeps the candidate at "
            "the player's skill quantile, read from the exemplar plays' scores: a shortcut that feeds the player's "
            "score percentile into K whatever the motion carries. N_ref 0's skill rows also get another quantile "
            "(0.5), so only the best-of-N comparison of N_ref 5 against 0 isolates the exemplars' motion."
        )
    )
    calib = ans.tables.get("calibration")
    if calib is not None:
        sec.blocks.append(
            FigureBlock(
                "Within-map r of K with the human score per N_ref and selection rule (N ∪ R pairs); right, where run: "
                "the shortcut baseline (the agent panel's K scores on the map read at the player's skill quantile, no "
                "rollout of the player) and the partial within-map r of each rule's own rows beyond it (N pairs).",
                paper.within_r_by_rule(calib, ans.tables.get("shortcut")),
                key="q3_rules",
            )
        )
        sec.blocks.append(
            Table(
                "Per rule, N_ref and pair set: mean K score, pooled and within-map r with the human score.",
                calib,
                {"mean_k": ".3f", "pooled_r": ".3f", "within_r": ".3f"},
                key="q3_rules_calibration",
            )
        )
    if "bootstrap" in ans.tables:
        sec.blocks.append(
            Table(
                "Paired bootstrap over pairs of within-map r, N_ref 5 − N_ref 0 at the same rule (N ∪ R); p one-sided "
                "(N_ref 5 > 0).",
                ans.tables["bootstrap"],
                {c: ".3f" for c in ("within_r_5", "within_r_0", "diff", "se", "lo", "hi")} | {"p_one_sided": ".2g"},
                key="q3_rules_bootstrap",
            )
        )
    if "shortcut" in ans.tables:
        sec.blocks.append(
            Table(
                "The shortcut baseline on N: within-map and pooled r with the human score; for each rule's own K rows, "
                "the partial within-map r beyond the baseline (map means removed from all three, the baseline "
                "regressed out; p: t test with pairs − maps − 2 df).",
                ans.tables["shortcut"],
                {"within_r": ".3f", "pooled_r": ".3f", "partial_within_r": ".3f", "p": ".2g"},
                key="q3_shortcut",
            )
        )
    if "q4_by_rule" in ans.tables:
        sec.blocks.append(
            Table(
                "Q4 per rule: fm:K against fm:none on N (each at its best embedding size; Wilcoxon signed-rank on "
                "per-pair squared errors, effect < 0: fm:K's errors are smaller).",
                ans.tables["q4_by_rule"],
                {"mse_fm_K": ".4g", "mse_fm_none": ".4g", "p": ".2g", "effect_rb": "+.2f"},
                key="q4_by_rule",
            )
        )
    return sec


def _q3_style_section(ans) -> Section:
    sec = _question_section("Q3, style: does a rollout move like its player?", "q3_style", ans)
    if not ans.available:
        return sec
    tbl = ans.tables["topk"]
    sec.blocks.append(
        FigureBlock(
            f"Top-k accuracy of the oracle player classifier (a Transformer over 15 Hz motion segments "
            f"with an MLP head "
            f"over {ans.numbers['players']} held-out players, trained on their real segments on maps not held out), "
            "per trajectory (mean log-probability over its segments): real plays on the held-out maps and K rollouts "
            "generated there with N_ref 0, 1, 5; dotted: the training plays; dashed: chance.",
            paper.topk_curves(tbl),
            key="q3_style",
        )
    )
    wide = tbl[tbl["k"].isin((1, 5, 10))].pivot_table(
        index="set", columns="k", values=["acc_segment", "acc_trajectory"], sort=False
    )
    wide.columns = [f"{'segment' if a == 'acc_segment' else 'trajectory'} top-{k}" for a, k in wide.columns]
    sec.blocks.append(
        Table(
            "Top-1, 5, 10 accuracy per segment and per trajectory.",
            wide.reset_index(),
            {c: ".3f" for c in wide.columns},
            key="q3_style_topk",
        )
    )
    if "nref_tests" in ans.tables:
        sec.blocks.append(
            Table(
                "N_ref 5 against N_ref 0 at the same rule: per-trajectory top-k accuracy, Fisher's "
                "exact test (one-sided, N_ref 5 better).",
                ans.tables["nref_tests"],
                {"acc_nref5": ".3f", "acc_nref0": ".3f", "odds_ratio": ".2f", "p_one_sided": ".2g"},
                key="q3_style_tests",
            )
        )
    return sec


def _viewer_blocks(viewer: dict | None) -> list:
    """The link to Q3's qualitative viewer page beside the report (``side`` / ``overlay``: its two views)."""
    if not viewer or "side" not in viewer:
        return []
    page = viewer["side"].split("#")[0]
    side = "the elite's and the novice's rollouts side by side"
    over = "the elite's rollout (K) overlaid with the physics body tracking it (P)"
    text = (
        f"Watch them play in {page} beside this report, an offline 3D replay viewer with TorchSaber's verdict "
        f"on every note: {side} ({viewer['side']})"
    )
    links = [(page, page), (side, viewer["side"])]
    if "overlay" in viewer:
        text += f"; or {over} ({viewer['overlay']})"
        links.append((over, viewer["overlay"]))
    text += ". Its play menu also holds the players' real plays where they exist."
    return [Link(text, links=links, embed=viewer["side"])]


def _q3_traces_section(ans, viewer: dict | None = None) -> Section:
    sec = _question_section("Q3, qualitative: an elite and a novice player's exemplars on one map", "q3_traces", ans)
    if not ans.available:
        return sec
    n = ans.numbers
    sec.blocks.append(
        FigureBlock(
            f"Held-out map {n['map_id']}: Robo-Saber with the exemplars of an elite player ({n['elite']}, mean human "
            f"score {n['skill']['elite']:.2f} on the maps not held out) and of a novice ({n['novice']}, "
            f"{n['skill']['novice']:.2f}), each with its own exemplars (N_ref 5; best of N where K has it): "
            f"hand height "
            "and speed over time, generated (solid), the player's real play of the map (dotted, where it exists) and, "
            "for the elite, the physics body tracking the rollout (dashed: what P scores).",
            paper.hand_traces(ans.plot["traces"]),
            key="q3_traces",
        )
    )
    sec.blocks.extend(_viewer_blocks(viewer))
    sec.blocks.append(
        Table(
            "Per trace: mean and 95th-percentile hand speed (m/s, both hands) and hand travel (m, both hands).",
            ans.tables["traces"],
            {"seconds": ".1f", "mean_speed": ".2f", "p95_speed": ".2f", "travel_m": ".1f"},
            key="q3_traces_table",
        )
    )
    return sec


def _q5_section(ans, seed: int) -> Section:
    sec = _question_section("Q5: How performant is physics tracking?", "q5", ans)
    if not ans.available:
        return sec
    if "percentiles" in ans.plot:
        sec.blocks.append(
            FigureBlock(
                f"Percentile among the human scores of the same map, by difficulty: {ans.numbers.get('tracked', 'K')} "
                "scored as generated (K) and after the physics body tracked them (P); each dot a rollout, boxes are "
                "quartiles, 50 % dashed.",
                synthetic.percentile_by_difficulty(ans.plot["percentiles"], points=True, seed=seed),
                key="q5_percentiles",
            )
        )
    if "by_level" in ans.tables:
        sec.blocks.append(
            FigureBlock(
                "Tracking error of the hands and the share of the original's good cuts the tracked motion keeps, by "
                "level (K rollouts; the world's own plays as the control where tracked).",
                paper.tracking_by_level(ans.tables["by_level"], ans.tables.get("control_by_level")),
                key="q5_tracking",
            )
        )
    fmt = (
        {c: ".1f" for c in ("K_median_pct", "world_median_pct", "P_median_pct", "hand_cm", "head_cm", "blade_deg")}
        | {
            c: ".3f"
            for c in ("K_score", "world_score", "P_score", "drop", "saturated", "good_cuts_kept", "P_share_above_40")
        }
        | {"p": ".2g", "p_adj": ".2g", "effect_rb": "+.2f"}
    )
    words = (
        "Per level: median percentiles, mean scores and drop, the paired Wilcoxon signed-rank of the P − {a} "
        "percentile (p_adj: BH over levels; effect < 0: P lower), the share of P above the 40th percentile, "
        "mean hand / head error (cm), blade error (deg), saturated share, good cuts kept."
    )
    if "by_level" in ans.tables:
        sec.blocks.append(Table(words.format(a="K"), ans.tables["by_level"], fmt, key="q5_by_level"))
    if "control_by_level" in ans.tables:
        sec.blocks.append(
            Table(
                "Control, the world's own plays tracked. " + words.format(a="world play"),
                ans.tables["control_by_level"],
                fmt,
                key="q5_control",
            )
        )
    return sec


def _q6_section(ans) -> Section:
    sec = _question_section("Q6: Does physics help PSP?", "q6", ans)
    if not ans.available:
        return sec
    sec.blocks.append(
        FigureBlock(
            "Test MSE and Pearson r on N against the FM embedding size for none, K, P and KP (mean over seeds ± SE "
            "over seeds); dashed: Mean (band = SE).",
            sweep.sweep(ans.plot["sweep"]),
            key="q6_sweep",
        )
    )
    sec.blocks.append(
        Table(
            "Each configuration at each embedding size: MSE, r, their SE over seeds.",
            ans.tables["sweep"],
            {"mse": ".4g", "mse_se": ".2g", "r": ".3f", "r_se": ".2g"},
            key="q6_table",
        )
    )
    if len(ans.tables["tests"]):
        sec.blocks.append(
            Table(
                "At each configuration's best size: mean per-pair squared-error difference A − B, two-sided Wilcoxon "
                "signed-rank (p_adj: BH over these comparisons), rank-biserial (< 0: A's errors smaller). KP − K "
                "isolates tracking when KP is the experts' P rows plus the same experts' K rows.",
                ans.tables["tests"],
                {"mse_diff": "+.3g", "W": ".0f", "p": ".2g", "p_adj": ".2g", "effect_rb": "+.2f"},
                key="q6_tests",
            )
        )
    return sec


def _question_sections(st: Stats, seed: int, viewer: dict | None = None) -> list[Section]:
    q = st.questions
    if q is None:
        return []
    out = [_q1_section(q.q1, seed), _q2_section(q.q2), _q3_section(q.q3, seed)]
    if q.q3_rules is not None:
        out.append(_q3_rules_section(q.q3_rules))
    if q.q3_style is not None:
        out.append(_q3_style_section(q.q3_style))
    if q.q3_traces is not None:
        out.append(_q3_traces_section(q.q3_traces, viewer))
    out.append(_q4_section(q.q4, seed))
    if q.q5 is not None:
        out.append(_q5_section(q.q5, seed))
    if q.q6 is not None:
        out.append(_q6_section(q.q6))
    return out


def _headline_blocks(st: Stats) -> list:
    if st.questions is None:
        return []
    lines = [a.headline for a in st.questions if a.headline]
    return [Paragraph(h) for h in lines]


def _data_section(st: Stats, inp: ReportInputs) -> Section:
    sec = Section("What does this workspace hold?", key="data")
    if st.data_counts is not None:
        sec.blocks.append(
            Table(
                "Score tables (scores as fraction of max).",
                st.data_counts,
                {c: ".3f" for c in st.data_counts.columns if c.startswith("score")},
                key="counts",
            )
        )
    for note in inp.notes + st.notes:
        sec.blocks.append(Note(note))
    if st.fit_metrics is not None:
        sec.blocks.append(
            Table(
                "Metrics as reported by `psp fit` (metrics.json).",
                st.fit_metrics,
                {"mse": ".4g", "mse_se": ".2g", "r": ".3f"},
                key="fit_metrics",
            )
        )
    return sec


def structure(st: Stats, inp: ReportInputs, seed: int = 0, now=None, viewer: dict | None = None) -> Report:
    """The report tree; ``viewer``: the addresses of Q3's qualitative viewer page beside the report (``side``, and
    ``overlay`` where P exists: reports.viewer.qualitative.qualitative_links), linked from Q3's traces section."""
    sections = [
        *_question_sections(st, seed, viewer),
        _accuracy_section(st, seed),
        _sweep_section(st),
        _ranking_section(st),
        _synthetic_section(st, inp, seed),
        _data_section(st, inp),
    ]
    if st.leaderboard is not None:  # a leaderboard's held-out maps first: the question its user asks
        sections.insert(0, leaderboard_section(st.leaderboard))
    return Report(
        "psp evaluation report",
        f"workspace {inp.workspace.name}",
        _summary_blocks(st) + _headline_blocks(st),
        sections,
        provenance(inp, st, now),
    )
