"""Where the personal signal comes from: Q3 and Q4 under both selection rules, and the skill-quantile shortcut.

The paper keeps the best of N_traj candidates (``best``); psp's default keeps the candidate at the player's skill
quantile (``skill``), read from the exemplar plays' *scores* (``generator.rollout.grid.JobMaker.skill``): a
shortcut that feeds the player's score percentile straight into K. This answer (``q3_rules`` in questions.json)
reports, for each rule K.csv holds (the paper's first; psp's labelled as an extra):

* within-map and pooled r of K with the human score per N_ref 0, 1, 5 on N ∪ R and on N, and the paired
  bootstrap of within-map r for N_ref 5 against N_ref 0 *at the same rule* (N_ref 0's skill rows also get
  another quantile, 0.5, so only the best-of-N pair compares exemplar motion alone);
* the baseline that isolates the shortcut: the agent panel's K scores on the map read at the player's skill
  quantile (each job's quantile as its JobMaker computed it from the job's exemplars, ``psp report
  --skill-ranks``; no rollout of the player at all), its within-map r, and the partial within-map r of the
  player's own K rows beyond it (map means removed from all three, then the baseline regressed out) on the
  held-out pairs N ∪ R whose maps the panel played (N alone pairs each map with one player);
* Q4 per rule: fm:K against fm:none on N for each fit whose K rows were selected by that rule (the main fit's
  rule from metrics.json, another rule's fit in ``WS/fit-<rule>``).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
from scipy import stats as _st

from psp.shortcut import AGENTS_COMMAND, RANKS_COMMAND, panel_rows, shortcut_baseline
from reports import metrics as M
from reports import stats as S
from reports.questions import (
    MAIN,
    N_REFS,
    PAIR,
    Answer,
    _calibration_frame,
    _fmt,
    _human_pairs,
    _split_pairs,
    per_pair,
    variant_rows,
)

RULES = {"best": f"paper: best of {MAIN['n_traj']}", "skill": "psp extra: skill-matched"}
BOTH_COMMAND = "psp generate --workspace WS --synthetic K --selection best,skill"


def rule_label(rule: str, n_ref: int) -> str:
    return f"K N_ref={n_ref} ({RULES.get(rule, rule)})"


def partial_within_r(y, x, z, groups) -> tuple[float, int, int, float]:
    """Partial Pearson r of ``y`` and ``x`` given ``z`` within groups (map means removed from all three, groups of
    ≥ 2; then ``z`` regressed out of both): (r, pairs, groups, two-sided p of the t test with n − groups − 2 df)."""
    f = pd.DataFrame(
        {"y": np.asarray(y, float), "x": np.asarray(x, float), "z": np.asarray(z, float), "g": np.asarray(groups)}
    ).dropna()
    f = f[f.groupby("g")["g"].transform("size") >= 2]
    n, k = len(f), f["g"].nunique()
    if n - k < 3:
        return math.nan, n, k, math.nan
    w = {c: M.demean_within(f[c], f["g"]) for c in ("y", "x", "z")}
    z = w["z"]
    zz = float(z @ z)
    res = [v - (float(v @ z) / zz) * z if zz > 0 else v for v in (w["y"], w["x"])]
    if min(float(np.std(v)) for v in res) == 0:
        return math.nan, n, k, math.nan
    r = float(np.corrcoef(*res)[0, 1])
    df = n - k - 2
    p = float(2 * _st.t.sf(abs(r) * math.sqrt(df / max(1e-12, 1 - r * r)), df)) if df > 0 else math.nan
    return r, n, k, p


def _rule_rows(k: pd.DataFrame) -> dict[str, dict[int, pd.DataFrame]]:
    out = {}
    for rule in RULES:
        per = {n: variant_rows(k, n_ref=n, selection=rule) for n in N_REFS}
        per = {n: g for n, g in per.items() if len(g)}
        if per:
            out[rule] = per
    return out


def _calibration(rules, human, pairs_nr, pairs_n, n_boot: int, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows, boots = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        for rule, per in rules.items():
            frames = {}
            for n_ref, g in per.items():
                for where, pairs in (("N ∪ R", pairs_nr), ("N", pairs_n)):
                    f = _calibration_frame(g, human, pairs)
                    if len(f) < 3:
                        continue
                    w = M.within_pearson_r(f["human"], f["sim"], f["map_id"])
                    rows.append(
                        {
                            "rule": rule,
                            "variant": rule_label(rule, n_ref),
                            "n_ref": n_ref,
                            "pairs_set": where,
                            "extra": rule != "best",
                            "pairs": int(len(f)),
                            "mean_k": float(f["sim"].mean()),
                            "pooled_r": M.pearson_r(f["human"], f["sim"]),
                            "within_r": w.value,
                            "within_pairs": w.n,
                            "within_maps": w.n_groups,
                        }
                    )
                    if where == "N ∪ R":
                        frames[n_ref] = f
            hi, lo = N_REFS[-1], N_REFS[0]
            if hi in frames and lo in frames:
                both = frames[hi][PAIR + ["human", "sim"]].merge(
                    frames[lo][PAIR + ["sim"]], on=PAIR, suffixes=("_a", "_b")
                )
                if not (both.groupby("map_id")["map_id"].transform("size") >= 2).any():
                    continue  # no map with two pairs: no within-map r to compare
                bd = S.paired_bootstrap_within_r(
                    both["human"], both["sim_a"], both["sim_b"], both["map_id"], n_boot=n_boot, seed=seed
                )
                boots.append(
                    {
                        "rule": rule,
                        "comparison": f"N_ref {hi} − N_ref {lo} ({RULES[rule]})",
                        "within_r_5": bd.a,
                        "within_r_0": bd.b,
                        "diff": bd.diff,
                        "se": bd.se,
                        "lo": bd.lo,
                        "hi": bd.hi,
                        "p_one_sided": bd.p_one_sided,
                        "pairs": bd.n,
                        "maps": bd.n_groups,
                        "n_boot": bd.n_boot,
                    }
                )
    return pd.DataFrame(rows), pd.DataFrame(boots)


def _shortcut(inp, rules, human, pairs_nr) -> tuple[pd.DataFrame | None, list[str]]:
    """The shortcut baseline's rows on the held-out pairs N ∪ R whose map the agent panel played: within-map r
    needs several players a map, and N pairs each map with one player, so N alone has no within-map r."""
    ranks = getattr(inp, "skill_ranks", None)
    k = inp.synthetic["K"]
    agents = panel_rows(k)
    notes = []
    if ranks is None:
        notes.append(f"Shortcut baseline not run: {RANKS_COMMAND} (each pair's skill quantile, as its jobs had it).")
    if not len(agents):
        notes.append(f"Shortcut baseline not run: {AGENTS_COMMAND} (the agent panel's scores on every grid map).")
    if ranks is None or not len(agents):
        return None, notes
    where = pairs_nr if pairs_nr is not None else human[PAIR]
    base = shortcut_baseline(ranks, agents, where).merge(human, on=PAIR)
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        wb = M.within_pearson_r(base["human"], base["baseline"], base["map_id"])
        rows.append(
            {
                "predictor": "skill quantile on the agents' scores (no rollout of the player)",
                "pairs": int(len(base)),
                "within_r": wb.value,
                "pooled_r": M.pearson_r(base["human"], base["baseline"]),
                "partial_within_r": math.nan,
                "p": math.nan,
                "within_maps": wb.n_groups,
            }
        )
        for rule, per in rules.items():
            for n_ref in (N_REFS[-1], N_REFS[0]):
                if n_ref not in per:
                    continue
                f = base.merge(per_pair(per[n_ref], "sim"), on=PAIR)
                if len(f) < 3:
                    continue
                w = M.within_pearson_r(f["human"], f["sim"], f["map_id"])
                pr, n, g, p = partial_within_r(f["human"], f["sim"], f["baseline"], f["map_id"])
                rows.append(
                    {
                        "predictor": rule_label(rule, n_ref),
                        "pairs": int(len(f)),
                        "within_r": w.value,
                        "pooled_r": M.pearson_r(f["human"], f["sim"]),
                        "partial_within_r": pr,
                        "p": p,
                        "within_maps": g,
                    }
                )
    if not len(base):
        notes.append("Shortcut baseline: no held-out pair has both a skill quantile and agent rows on its map.")
        return None, notes
    return pd.DataFrame(rows), notes


def _best_config(pred: pd.DataFrame, model: str):
    """(embedding size, MSE, rows) of ``model``'s best embedding size in a fit's predictions; None when absent."""
    g = pred[pred["model"] == model]
    if not len(g):
        return None
    per = g.groupby("embed", dropna=False).apply(
        lambda x: ((x["y_true"] - x["y_pred"]) ** 2).mean(), include_groups=False
    )
    e = per.idxmin()
    return e, float(per.min()), g[g["embed"] == e] if pd.notna(e) else g[g["embed"].isna()]


def _q4_rules(inp) -> pd.DataFrame | None:
    fits = getattr(inp, "fits_by_selection", None) or {}
    rows = []
    for rule, pred in fits.items():
        got = {m: b for m in ("fm:K", "fm:none") if (b := _best_config(pred, m)) is not None}
        if len(got) < 2:
            continue
        a, b = (got[m][2].groupby(PAIR, as_index=False)[["y_true", "y_pred"]].mean() for m in ("fm:K", "fm:none"))
        pf = a.merge(b, on=PAIR, suffixes=("_k", "_n"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.DegenerateWarning)
            t = S.wilcoxon_paired(pf["y_true_k"], pf["y_pred_k"], pf["y_pred_n"])
        rows.append(
            {
                "rule": rule,
                "label": RULES.get(rule, rule),
                "mse_fm_K": got["fm:K"][1],
                "mse_fm_none": got["fm:none"][1],
                "pairs": int(len(pf)),
                "W": t.statistic,
                "p": t.p,
                "effect_rb": t.effect,
            }
        )
    return pd.DataFrame(rows) if rows else None


SHORTCUT_MODELS = ("fm:shortcut", "fm:K", "fm:none")
SHORTCUT_FIT = "psp generate --workspace WS --synthetic shortcut, then psp fit --workspace WS --synthetic K,shortcut"


def _q4_shortcut(inp) -> tuple[pd.DataFrame | None, list[str]]:
    """Q4 with the shortcut baseline as a synthetic source: fm:shortcut, fm:K and fm:none on N (each at its best
    embedding size), each model's per-pair squared errors (seed-averaged predictions) against fm:shortcut's by a
    paired Wilcoxon signed-rank (effect > 0: that model's errors are larger than fm:shortcut's). fm:K against
    fm:shortcut is what the player's own rollouts add beyond the shortcut; fm:none against it, what the shortcut
    alone adds to R."""
    pred = getattr(inp, "predictions", None)
    got = {} if pred is None else {m: b for m in SHORTCUT_MODELS if (b := _best_config(pred, m)) is not None}
    if "fm:shortcut" not in got:
        return None, [f"The FM with the shortcut baseline as a synthetic source is not in the fit: {SHORTCUT_FIT}."]
    nset = _split_pairs(inp, "N")
    on_n = {m: (b[0], b[2] if nset is None else b[2].merge(nset, on=PAIR)) for m, b in got.items()}
    per = {m: g.groupby(PAIR, as_index=False)[["y_true", "y_pred"]].mean() for m, (_, g) in on_n.items()}
    rows = []
    for m, (embed, g) in on_n.items():
        row = {"model": m, "embed": embed, "mse": float(((g["y_true"] - g["y_pred"]) ** 2).mean())}
        row.update(pairs=int(len(per[m])), W=math.nan, p=math.nan, effect_rb=math.nan, n_tested=0)
        if m != "fm:shortcut":
            pf = per[m].merge(per["fm:shortcut"], on=PAIR, suffixes=("_a", "_b"))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", M.DegenerateWarning)
                t = S.wilcoxon_paired(pf["y_true_a"], pf["y_pred_a"], pf["y_pred_b"])
            row.update(W=t.statistic, p=t.p, effect_rb=t.effect, n_tested=t.n)
        rows.append(row)
    notes = [f"Not in the fit results: {m}." for m in SHORTCUT_MODELS if m not in got]
    return pd.DataFrame(rows), notes


def q3_rules(inp, n_boot: int = 2000, seed: int = 0) -> Answer:
    a = Answer(
        "q3_rules", "Where the personal signal comes from: Q3/Q4 per selection rule and the skill-quantile shortcut"
    )
    human = _human_pairs(inp)
    k = inp.synthetic.get("K")
    if human is None or k is None:
        a.notes.append("Omitted: needs human scores and synthetic/K.csv.")
        return a
    rules = _rule_rows(variant_rows(k, n_ref=None, selection=None))
    if "best" not in rules:
        a.notes.append(f"No rows at the paper's rule (best of {MAIN['n_traj']}); not run: {BOTH_COMMAND}")
    if "skill" not in rules:
        a.notes.append(f"No skill-matched rows (psp's extra); not run: {BOTH_COMMAND}")
    if not rules:
        return a
    calib, boots = _calibration(rules, human, _split_pairs(inp, "NR"), _split_pairs(inp, "N"), n_boot, seed)
    short, notes = _shortcut(inp, rules, human, _split_pairs(inp, "NR"))
    a.notes += notes
    q4_short, short_notes = _q4_shortcut(inp)
    a.notes += short_notes
    q4 = _q4_rules(inp)
    if q4 is None or len(q4) < len(rules):
        a.notes.append(
            "Q4 per rule needs a fit per rule: psp fit --workspace WS --synthetic K --selection best "
            "--out WS/fit-best (and --selection skill --out WS/fit-skill)."
        )
    a.tables = {
        k_: v
        for k_, v in (
            ("calibration", calib),
            ("bootstrap", boots),
            ("shortcut", short),
            ("q4_by_rule", q4),
            ("q4_shortcut", q4_short),
        )
        if v is not None and len(v)
    }
    if not a.tables:
        return a
    a.headline = _headline(a)
    return a


def _headline(a: Answer) -> str:
    parts = []
    for r in a.tables.get("bootstrap", pd.DataFrame()).itertuples():
        parts.append(
            f"{RULES[r.rule]}: within-map r {_fmt(r.within_r_5)} with N_ref 5 vs {_fmt(r.within_r_0)} with "
            f"N_ref 0 (bootstrap p = {_fmt(r.p_one_sided, '.2g')})"
        )
    sh = a.tables.get("shortcut")
    if sh is not None and len(sh) > 1:
        base = sh.iloc[0]
        rest = "; ".join(
            f"{r.predictor} partial r {_fmt(r.partial_within_r)} (p = {_fmt(r.p, '.2g')})"
            for r in sh.iloc[1:].itertuples()
        )
        parts.append(f"the skill quantile alone has within-map r {_fmt(base['within_r'])} on N ∪ R; beyond it, {rest}")
    fm = a.tables.get("q4_shortcut")
    if fm is not None:
        by = fm.set_index("model")
        vs = "; ".join(
            f"{m} {_fmt(by.loc[m, 'mse'], '.4g')} (Wilcoxon p = {_fmt(by.loc[m, 'p'], '.2g')})"
            for m in SHORTCUT_MODELS[1:]
            if m in by.index
        )
        parts.append(f"on N, fm:shortcut has MSE {_fmt(by.loc['fm:shortcut', 'mse'], '.4g')} against {vs}")
    return ("Q3 by rule: " + "; ".join(parts) + ".") if parts else ""
