"""Stage 2: turn ``Stats`` into a ``Report`` tree (sections per question, figures made here).

A figure whose inputs are missing is replaced by a ``Note`` saying why; nothing is drawn empty.
"""

from __future__ import annotations

import datetime as _dt
import math
import platform

import numpy as np
import pandas as pd

from reports import questions as Q
from reports.describe import Stats
from reports.figures import density, raincloud, sweep, synthetic
from reports.figures.style import SCORE_UNIT
from reports.inputs import ReportInputs
from reports.tree import FigureBlock, Note, Paragraph, Report, Section, Table, format_value

DIFF_ORDER = ["Easy", "Normal", "Hard", "Expert", "ExpertPlus"]
MAX_DENSITY_PANELS = 6
FEW_PAIRS = 30  # below this many test pairs the summary warns that its statistics are weak


def provenance(inp: ReportInputs, st: Stats, now: _dt.datetime | None = None) -> dict:
    import matplotlib
    import scipy

    from psp import __version__ as psp_version
    now = now or _dt.datetime.now(_dt.timezone.utc)
    man = inp.manifest or {}
    return {
        "generated (UTC)": now.strftime("%Y-%m-%d %H:%M:%S"),
        "psp version": psp_version,
        "workspace": str(inp.workspace),
        "fit results": str(inp.run_dir),
        "workspace seed": str(man.get("seed", "unknown")),
        "fit seeds": ", ".join(map(str, st.seeds)) if st.seeds else "none",
        "bootstrap": "cluster bootstrap over maps, 95 % percentile CI",
        "python / numpy / scipy / matplotlib": (f"{platform.python_version()} / {np.__version__} / "
                                                f"{scipy.__version__} / {matplotlib.__version__}"),
        "input files (sha256 prefix)": dict(inp.files),
        "manifest": man,
        **({"fit run (metrics.json meta)": inp.metrics["meta"]}
           if isinstance((inp.metrics or {}).get("meta"), dict) else {}),
    }


def _summary_blocks(st: Stats) -> list:
    if st.summary is None:
        return [Note("No fit results yet: run `psp fit --workspace WS` to compare models. "
                     "The sections below show what this workspace already holds.")]
    s = st.summary
    tbl = pd.DataFrame({
        "configuration": [f"{c} (diagnostic)" if Q.is_diagnostic(c) else c for c in s["config"]],
        "MSE": s["mse"], "± SE": s["mse_se"],
        "MSE 95% CI (maps)": [f"[{lo:.4g}, {hi:.4g}]" if math.isfinite(lo) and math.isfinite(hi) else "–"
                              for lo, hi in zip(s["mse_lo"], s["mse_hi"])],
        "r": s["r"],
        f"p vs {st.reference} (BH)": s["p_adj"], "effect (rank-biserial)": s["effect_rb"],
        "verdict": s["verdict"], "pairs": s["n_pairs"], "seeds": s["n_seeds"],
    })
    results = s[~s["config"].map(Q.is_diagnostic)]
    best = (results if len(results) else s).iloc[0]
    words = (f"Lowest test MSE: {best['config']} ({format_value(best['mse'], '.4g')} ± "
             f"{format_value(best['mse_se'], '.2g')}); reference for the tests is {st.reference} ({st.reference_kind}).")
    if len(results) < len(s):
        words += (" Oracle rows are a world-only diagnostic (the world's own motion model replaying the true "
                  "player: what a perfect player model would give), listed for scale, never a result.")
    caption = ("Each model at its best embedding size (chosen on these test pairs, so optimistic for FM). "
               "MSE in score fraction²: mean over seeds, ± SE over seeds (or over pairs with one seed); CI: cluster "
               "bootstrap resampling maps. r: Pearson, mean over seeds (CIs in the accuracy section). "
               "p: two-sided Wilcoxon signed-rank on paired squared errors against the reference, "
               "Benjamini–Hochberg adjusted over every configuration of the sweep; effect < 0 means smaller "
               "errors than the reference. Verdicts use α = 0.05.")
    blocks = [Paragraph(words)]
    n_min = int(s["n_pairs"].min())
    if n_min < FEW_PAIRS:
        blocks.append(Note(f"Only {n_min} test pairs: too few for the tests and intervals to mean much; "
                           "build a larger world or use a larger test split."))
    return blocks + [Table(caption, tbl, {"MSE": ".4g", "± SE": ".2g", "r": ".3f",
                                                   f"p vs {st.reference} (BH)": ".2g",
                                                   "effect (rank-biserial)": ".2f"}, key="summary")]


def _accuracy_section(st: Stats, seed: int) -> Section:
    sec = Section("How accurate is each configuration?", key="accuracy")
    if st.summary is None:
        sec.blocks.append(Note("Omitted: no fit predictions (fit/predictions.csv)."))
        return sec
    names = list(st.density)[:MAX_DENSITY_PANELS]
    sec.blocks.append(FigureBlock(
        f"Predicted vs true score on the test pairs, one panel per model (best embedding; all seeds pooled; "
        f"{'first ' + str(MAX_DENSITY_PANELS) + ' by MSE; ' if len(st.density) > MAX_DENSITY_PANELS else ''}"
        "dashed: y = x).", density.density_grid({n: st.density[n] for n in names}), key="density"))
    sec.blocks.append(FigureBlock(
        "Residuals (predicted − true) per model: half-violin density, jittered pairs (≤ 400 shown), box = quartiles.",
        raincloud.raincloud(st.residuals, xlabel=f"residual, predicted − true {SCORE_UNIT}", ref=0.0, seed=seed,
                            ylabel="model"),
        key="residuals"))
    if st.per_difficulty is not None:
        pdf = st.per_difficulty
        diffs = sorted(pdf["difficulty"].dropna().unique(),
                       key=lambda d: (DIFF_ORDER.index(d) if d in DIFF_ORDER else 99, str(d)))
        order = list(st.summary["config"])
        n = pdf.groupby("difficulty")["n"].max()
        for metric, spec, what in (("mse", ".4g", "MSE (score fraction²)"), ("r", ".3f", "Pearson r")):
            wide = pdf.pivot(index="config", columns="difficulty", values=metric).reindex(index=order, columns=diffs)
            wide.columns = [f"{d} (n={int(n[d])})" for d in diffs]
            wide = wide.reset_index()
            sec.blocks.append(Table(f"Per-difficulty {what} of each model (best embedding, seed-averaged "
                                    "predictions; n = pairs).", wide,
                                    {c: spec for c in wide.columns if c != "config"}, key=f"per_difficulty_{metric}"))
    cfg = st.summary[["config", "r_pooled", "r_fisher_lo", "r_fisher_hi", "r_boot_lo", "r_boot_hi", "spearman",
                      "mse_lo", "mse_hi", "n_maps"]]
    sec.blocks.append(Table("Correlations of the seed-averaged predictions with two 95 % CIs (Fisher z; cluster "
                            "bootstrap over maps), Spearman ρ, and the MSE's cluster-bootstrap CI.",
                            cfg, {c: ".3f" for c in cfg.columns if c.startswith(("r", "spear"))}
                            | {"mse_lo": ".4g", "mse_hi": ".4g"}, key="correlations"))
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
        flat = ps[ps["embed"].isna() & ps["model"].isin(["mean", *[m for m in ps["model"].unique()
                                                                 if m.startswith("player_sim")]])]
        sec.blocks.append(FigureBlock(
            "Test MSE and Pearson r against FM embedding size (paper Fig. 9): mean over seeds ± SE over seeds; "
            "dashed lines: baselines (band = SE). The inset zooms on the FM curves when they crowd.",
            sweep.sweep(pd.concat([ps[ps["embed"].notna()], flat])), key="sweep"))
    c = st.configs.sort_values(["model", "embed"])
    tbl = c[["config", "mse", "mse_se", "r", "wilcoxon_W", "p", "p_adj", "effect_rb", "verdict", "n_seeds"]]
    sec.blocks.append(Table(f"Every configuration against {st.reference}: Wilcoxon W, raw p, BH-adjusted p, "
                            "matched-pairs rank-biserial effect.", tbl,
                            {"mse": ".4g", "mse_se": ".2g", "r": ".3f", "wilcoxon_W": ".0f", "p": ".2g",
                             "p_adj": ".2g", "effect_rb": ".2f"}, key="sweep_table"))
    return sec


def _ranking_section(st: Stats) -> Section:
    sec = Section("How well would it rank maps for a player?", key="ranking")
    if st.ranking is None:
        sec.blocks.append(Note("Omitted: no fit predictions."))
        return sec
    lo, hi = st.ranking_band
    sec.blocks.append(Table(
        f"Per-player ranking of their test maps, averaged over players: Spearman ρ, NDCG@10 (gain = true "
        f"score), and hit rate in the band [{lo:.3g}, {hi:.3g}] (top-10 maps predicted inside the band whose "
        "true score lands there; players with no prediction in the band are skipped).", st.ranking,
        {"spearman": ".3f", "ndcg": ".4f", "hit_rate": ".3f"}, key="ranking"))
    return sec


def _synthetic_section(st: Stats, inp: ReportInputs, seed: int) -> Section:
    sec = Section("How do Robo-Saber's scores compare with humans?", key="synthetic")
    if st.score_groups:
        sec.blocks.append(FigureBlock(
            "Score distributions: humans and each Robo-Saber variant (K: own exemplars, best of 32 candidates, "
            "per N_ref; elite: the elite player's exemplars on N maps) and the oracle, a world-only diagnostic "
            "upper bound (half-violin, points, quartile box).",
            raincloud.raincloud(st.score_groups, xlabel=SCORE_UNIT, seed=seed, ylabel="source"), key="scores"))
    else:
        sec.blocks.append(Note("Score distributions omitted: no human or synthetic score tables."))
    if not inp.synthetic:
        sec.blocks.append(Note("Robo-Saber figures omitted: no synthetic scores in this workspace "
                               "(percentiles, selection vs argmax, skill calibration)."))
    return sec


MAX_TABLE_ROWS = 40  # per-map tables longer than this show their first rows (all rows are in questions.json)
ORACLE_WORDS = ("The oracle is the world's own motion model replaying the true player with fresh draws: a "
                "world-only diagnostic upper bound, not a result.")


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
    sec.blocks.append(FigureBlock(
        "Elite Robo-Saber (conditioned on an elite player's exemplars, one row per N map): its percentile among "
        "all human scores on the same map, by map difficulty; each dot is a map, boxes are quartiles (50 % "
        "dashed: the median human). Mid-rank percentile (ties count half).",
        synthetic.percentile_by_difficulty(ans.plot["percentiles"], points=True, seed=seed), key="percentiles"))
    sec.blocks.append(Table("Median percentile of elite Robo-Saber per difficulty (maps = N maps with human "
                            "scores; q25/q75: quartiles over maps; share above the median human).",
                            ans.tables["by_difficulty"],
                            {"median_percentile": ".1f", "q25": ".1f", "q75": ".1f",
                             "share_above_median_human": ".2f"}, key="q1_by_difficulty"))
    pm = ans.tables["per_map"]
    more = f" First {MAX_TABLE_ROWS} of {len(pm)} maps; all are in questions.json." if len(pm) > MAX_TABLE_ROWS else ""
    sec.blocks.append(Table("Per map: elite player, elite Robo-Saber score, median human score, humans on the "
                            "map and the percentile." + more, pm.head(MAX_TABLE_ROWS),
                            {"score": ".3f", "human_median": ".3f", "percentile": ".1f"}, key="q1_per_map"))
    return sec


def _q2_section(ans) -> Section:
    sec = _question_section("Q2: Does choosing among candidate trajectories help?", "q2", ans)
    if not ans.available:
        return sec
    tbl = ans.tables["variants"]
    n = ans.numbers["n_pairs"]
    sec.blocks.append(FigureBlock(
        f"Mean TorchSaber score of the rollout when each chunk keeps the best of N_traj candidates, against "
        f"argmax (the network's most likely chunk, one candidate), on the same {n} pairs (N, N_ref 5, own "
        "exemplars); bars and band: ± SE over pairs.", synthetic.ntraj_vs_argmax(tbl), key="selection"))
    sec.blocks.append(Table(
        "Per variant: mean ± SE over the same pairs; difference from argmax (paired mean); two-sided Wilcoxon "
        "signed-rank of the per-pair score differences against argmax (W, p; p_adj: Benjamini–Hochberg over "
        "the N_traj comparisons); matched-pairs rank-biserial effect (> 0: the variant scores higher).", tbl,
        {"mean": ".4f", "se": ".2g", "diff_vs_argmax": "+.4f", "W": ".0f", "p": ".2g", "p_adj": ".2g",
         "effect_rb": "+.2f"}, key="q2_variants"))
    return sec


def _q3_section(ans, seed: int) -> Section:
    sec = _question_section("Q3: Do simulated scores track each player's skill?", "q3", ans)
    if not ans.available:
        return sec
    why = ("Pooled r is mostly map difficulty (a hard map lowers every player's score, human and simulated "
           "alike); within-map r subtracts each map's mean of both scores (maps with ≥ 2 pairs) and is the "
           "personal part: does the agent rank the players of one map as they rank themselves?")
    sec.blocks.append(FigureBlock(
        "Simulated against human score per pair (N ∪ R): pooled (left) and within maps (right). " + why + " "
        + ORACLE_WORDS, synthetic.calibration_pairs(ans.plot["calibration"], seed=seed), key="calibration"))
    sec.blocks.append(Table(
        "Pearson r between simulated and human score per pair, pooled (95 % Fisher CI) and within maps, for K "
        "with N_ref 0, 1, 5 exemplars (own, best of 32) and the oracle; rollouts: rows per pair, averaged (one "
        "per seed of psp generate). " + why + " " + ORACLE_WORDS,
        ans.tables["variants"], {**{c: ".3f" for c in ("pooled_r", "pooled_lo", "pooled_hi", "within_r")},
                                 "rollouts": ".1f"},
        key="q3_variants"))
    bd = ans.numbers.get("bootstrap_nref5_vs_nref0")
    if bd:
        frame = pd.DataFrame([{"comparison": f"{bd['a']} − {bd['b']}", "within r A": bd["within_r_a"],
                               "within r B": bd["within_r_b"], "difference": bd["diff"], "SE": bd["se"],
                               "95% CI": (f"[{bd['lo']:.3f}, {bd['hi']:.3f}]" if math.isfinite(bd["lo"])
                                          else "–"),
                               "p (one-sided, A > B)": bd["p_one_sided"], "pairs": bd["pairs"], "maps": bd["maps"]}])
        sec.blocks.append(Table(
            f"Paired bootstrap over pairs ({bd['n_boot']} replicates, seed {bd['seed']}) of the within-map r with "
            "N_ref 5 minus that with N_ref 0, on the pairs both have: each replicate redraws the pairs with "
            "replacement and re-estimates the map means; CI: percentile; p = (1 + #replicates ≤ 0) / "
            "(1 + replicates).", frame,
            {"within r A": ".3f", "within r B": ".3f", "difference": "+.3f", "SE": ".3f",
             "p (one-sided, A > B)": ".2g"}, key="q3_bootstrap"))
    return sec


def _q4_section(ans, seed: int) -> Section:
    sec = _question_section("Q4: Do synthetic scores improve predictions on unplayed maps?", "q4", ans)
    if not ans.available:
        return sec
    share = ans.numbers.get("gain_share")
    if share is not None and math.isfinite(share):
        m = ans.numbers["mse"]
        sec.blocks.append(Paragraph(
            f"Share of the oracle's MSE gain that K captures: (MSE fm:none − MSE fm:K) / (MSE fm:none − MSE "
            f"fm:oracle) = ({m['fm:none']:.4g} − {m['fm:K']:.4g}) / ({m['fm:none']:.4g} − {m['fm:oracle']:.4g}) "
            f"= {share:.2f}. {ORACLE_WORDS}"))
    sec.blocks.append(Table(
        "Test pairs N: each model at its best embedding size (chosen on N, optimistic for FM alike). MSE in score "
        "fraction², ± SE over seeds (over pairs with one seed; se_over); r: Pearson, mean over seeds. W, p: "
        "two-sided Wilcoxon signed-rank on per-pair squared errors of fm:K against the model (seed-averaged "
        "predictions), p_adj: Benjamini–Hochberg over these comparisons; effect: matched-pairs rank-biserial, "
        "< 0 means fm:K's errors are smaller. Player Sim predicts the synthetic score itself. "
        + ORACLE_WORDS, ans.tables["models"],
        {"mse": ".4g", "mse_se": ".2g", "r": ".3f", "W": ".0f", "p": ".2g", "p_adj": ".2g", "effect_rb": "+.2f"},
        key="q4_models"))
    if ans.plot.get("density"):
        sec.blocks.append(FigureBlock(
            "Predicted against true score on N per model (best embedding, all seeds pooled; dashed: y = x); "
            "models marked diagnostic use the oracle.", density.density_grid(ans.plot["density"]), key="q4_density"))
    if ans.plot.get("abs_errors"):
        sec.blocks.append(FigureBlock(
            "Absolute error |predicted − true| per pair and model on N: half-violin density, jittered pairs "
            "(≤ 400 shown), box = quartiles.",
            raincloud.raincloud(ans.plot["abs_errors"], xlabel="|predicted − true| (fraction of max)", seed=seed,
                                ylabel="model"), key="q4_errors"))
    return sec


def _question_sections(st: Stats, seed: int) -> list[Section]:
    q = st.questions
    if q is None:
        return []
    return [_q1_section(q.q1, seed), _q2_section(q.q2), _q3_section(q.q3, seed), _q4_section(q.q4, seed)]


def _headline_blocks(st: Stats) -> list:
    if st.questions is None:
        return []
    lines = [a.headline for a in st.questions if a.headline]
    return [Paragraph(h) for h in lines]


def _data_section(st: Stats, inp: ReportInputs) -> Section:
    sec = Section("What does this workspace hold?", key="data")
    if st.data_counts is not None:
        sec.blocks.append(Table("Score tables (scores as fraction of max).", st.data_counts,
                                {c: ".3f" for c in st.data_counts.columns if c.startswith("score")}, key="counts"))
    for note in inp.notes + st.notes:
        sec.blocks.append(Note(note))
    if st.fit_metrics is not None:
        sec.blocks.append(Table("Metrics as reported by `psp fit` (metrics.json).", st.fit_metrics,
                                {"mse": ".4g", "mse_se": ".2g", "r": ".3f"}, key="fit_metrics"))
    return sec


def structure(st: Stats, inp: ReportInputs, seed: int = 0, now=None) -> Report:
    sections = [*_question_sections(st, seed), _accuracy_section(st, seed), _sweep_section(st),
                _ranking_section(st), _synthetic_section(st, inp, seed), _data_section(st, inp)]
    return Report("psp evaluation report", f"workspace {inp.workspace.name}",
                  _summary_blocks(st) + _headline_blocks(st), sections, provenance(inp, st, now))
