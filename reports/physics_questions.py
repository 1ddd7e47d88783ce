"""The paper's Q5 and Q6: physics tracking's performance, and whether physics helps PSP (numbers only).

* **Q5** How performant is physics tracking? For every tracked rollout of P.csv (``--from K``: the expert
  panel's K rollouts, the paper's plan, or the grid pairs' own), the percentile of its K score and of its P
  score among the human scores of its map, by map difficulty, side by side; the paired Wilcoxon signed-rank of
  the P − K percentile per level; the tracking error (hand, head, blade), saturation and the share of the
  original motion's good cuts that the tracked motion keeps (P.csv's ``good_orig`` / ``good_kept``). The
  world's own plays tracked (``--from human``: P.csv, or the rows ``psp generate`` kept of that plan in
  ``synthetic/P.runs/rows-human-<plan>.csv``) are the control: there the original is the world's play.
* **Q6** Does physics help PSP? The FM sweep over embedding sizes for none, K, P, KP (+ Mean as a line): MSE
  and r on N per seed, mean ± SE over seeds, from the fit's predictions (``psp fit --synthetic K,P,KP --sweep``;
  psp's earlier KP-own, own-pair K + the experts' P rows, is shown as an extra where fitted);
  at each configuration's best size, the paired Wilcoxon signed-rank on per-pair squared errors against
  fm:none and KP against K (whose difference isolates tracking, when KP is the experts' P rows plus the same
  experts' K rows).

Missing inputs give ``not run: <command>`` notes.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd

from reports import metrics as M
from reports import stats as S
from reports.questions import PAIR, Answer, _fmt, order_difficulty

K_KEYS = ("seed", "n_ref", "n_traj", "selection", "exemplars")
TRACKING = ("hand_cm", "head_cm", "blade_deg", "saturated")
Q5_COMMAND = (
    "psp generate --workspace WS --synthetic K --experts 3 && psp generate --workspace WS --synthetic P --from K"
)
Q5_CONTROL_COMMAND = "psp generate --workspace WS --synthetic P --from human"
Q6_CONFIGS = ("fm:none", "fm:K", "fm:P", "fm:KP")
Q6_EXTRA = ("fm:KP-own",)  # psp's earlier KP (own-pair K + the experts' P rows): a labelled extra where fitted
Q6_FLAT = ("mean",)
Q6_COMMAND = "psp fit --workspace WS --synthetic K,P,KP --sweep --seeds 3"
Q6_MIN_SEEDS = 3
PAPER_P_NORMAL = 40.0  # the paper's Q5: P's percentile is above 40 % on Normal maps


def _difficulty(frame: pd.DataFrame, maps: pd.DataFrame | None) -> pd.Series:
    if maps is not None and "difficulty" in maps.columns:
        diff = maps.drop_duplicates("map_id").set_index("map_id")["difficulty"].astype(str)
        return frame["map_id"].map(diff).fillna("unknown")
    return pd.Series("unknown", index=frame.index)


def _origin(p: pd.DataFrame) -> pd.Series:
    return p["origin"].astype(str).str.strip() if "origin" in p.columns else pd.Series("K", index=p.index)


def tracked_rollouts(p: pd.DataFrame, k: pd.DataFrame | None) -> pd.DataFrame:
    """P.csv's rows tracked from K with their K score (the K row of the same pair, seed and variant; else the
    rescored original, ``orig_score``): columns PAIR, k_score, p_score and the tracking columns present."""
    rows = p[_origin(p) == "K"].copy()
    rows = rows.rename(columns={"score": "p_score"})
    if k is not None and len(rows):
        keys = PAIR + [c for c in K_KEYS if c in rows.columns and c in k.columns]
        kk = k[keys + ["score"]].copy()
        for c in keys[2:]:
            if c in ("n_ref", "n_traj", "seed"):
                kk[c], rows[c] = pd.to_numeric(kk[c], errors="coerce"), pd.to_numeric(rows[c], errors="coerce")
            else:
                kk[c], rows[c] = kk[c].astype(str).str.lower(), rows[c].astype(str).str.lower()
        kk = kk.groupby(keys, as_index=False)["score"].mean().rename(columns={"score": "k_score"})
        rows = rows.merge(kk, on=keys, how="left")
    else:
        rows["k_score"] = np.nan
    if "orig_score" in rows.columns:
        rows["k_score"] = rows["k_score"].fillna(pd.to_numeric(rows["orig_score"], errors="coerce"))
    return rows[~rows["k_score"].isna()].reset_index(drop=True)


def _k_origin(p: pd.DataFrame | None, kept: dict) -> pd.DataFrame | None:
    """The rows tracked from K: P.csv's, else the latest kept rows of a K plan (the paper plan's first)."""
    if p is not None and (_origin(p) == "K").any():
        return p
    for name in ("K-paper", "K-pairs"):
        if name in kept and len(kept[name]):
            return kept[name]
    return p


def _control_rows(p: pd.DataFrame, controls: dict, human: pd.DataFrame) -> pd.DataFrame | None:
    """The world's tracked plays: original = the rescored world play (``orig_score``), else the pair's human
    score (a stored play); None when there are none."""
    frames = [p[_origin(p) == "human"]] + [c[_origin(c) == "human"] for c in (controls or {}).values()]
    frames = [f for f in frames if len(f)]
    if not frames:
        return None
    rows = pd.concat(frames, ignore_index=True).drop_duplicates(PAIR + (["seed"] if "seed" in frames[0] else []))
    rows = rows.rename(columns={"score": "p_score"})
    orig = pd.to_numeric(rows["orig_score"], errors="coerce") if "orig_score" in rows.columns else np.nan
    hum = rows[PAIR].merge(human.groupby(PAIR, as_index=False)["score"].mean(), on=PAIR, how="left")["score"]
    rows["k_score"] = pd.Series(orig, index=rows.index).fillna(pd.Series(hum.to_numpy(), index=rows.index))
    return rows[~rows["k_score"].isna()].reset_index(drop=True)


def _by_level(rows: pd.DataFrame, first: str) -> pd.DataFrame:
    """Per difficulty level (and all levels): the two percentiles, their paired Wilcoxon test, the tracking
    error and the share of good cuts kept."""
    out = []
    levels = order_difficulty(rows["difficulty"])
    for lv in [*levels, "all"]:
        g = rows if lv == "all" else rows[rows["difficulty"] == lv]
        if not len(g):
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.DegenerateWarning)
            t = S.wilcoxon_signed_rank(g["p_pct"] - g["k_pct"])
        row = {
            "difficulty": lv,
            "rollouts": int(len(g)),
            "maps": int(g["map_id"].nunique()),
            f"{first}_median_pct": float(g["k_pct"].median()),
            "P_median_pct": float(g["p_pct"].median()),
            f"{first}_score": float(g["k_score"].mean()),
            "P_score": float(g["p_score"].mean()),
            "drop": float((g["k_score"] - g["p_score"]).mean()),
            "W": t.statistic,
            "p": t.p,
            "effect_rb": t.effect,
            "P_share_above_40": float((g["p_pct"] > PAPER_P_NORMAL).mean()),
        }
        for c in TRACKING:
            row[c] = float(pd.to_numeric(g[c], errors="coerce").mean()) if c in g.columns else math.nan
        if {"good_orig", "good_kept"} <= set(g.columns):
            was, kept = pd.to_numeric(g["good_orig"], errors="coerce"), pd.to_numeric(g["good_kept"], errors="coerce")
            ok = was.notna() & kept.notna()
            row["good_cuts_kept"] = float(kept[ok].sum() / was[ok].sum()) if was[ok].sum() > 0 else math.nan
        else:
            row["good_cuts_kept"] = math.nan
        out.append(row)
    tbl = pd.DataFrame(out)
    tbl.insert(
        tbl.columns.get_loc("p") + 1,
        "p_adj",
        S.benjamini_hochberg(np.where(tbl["difficulty"] == "all", np.nan, tbl["p"].to_numpy(float))),
    )
    return tbl


def _percentiles(rows: pd.DataFrame, human: pd.DataFrame, maps) -> pd.DataFrame:
    rows = rows.copy()
    rows["k_pct"] = M.percentile_vs_humans(rows.assign(score=rows["k_score"]), human).to_numpy()
    rows["p_pct"] = M.percentile_vs_humans(rows.assign(score=rows["p_score"]), human).to_numpy()
    rows["difficulty"] = _difficulty(rows, maps).to_numpy()
    return rows.dropna(subset=["k_pct", "p_pct"]).reset_index(drop=True)


def _long(rows: pd.DataFrame, first: str) -> pd.DataFrame:
    """Figure input: one row per (rollout, K or P) with its percentile."""
    return pd.concat(
        [
            rows.assign(variant=first, percentile=rows["k_pct"]),
            rows.assign(variant="P (tracked)", percentile=rows["p_pct"]),
        ],
        ignore_index=True,
    )


def q5_physics(inp) -> Answer:
    a = Answer(
        "q5",
        "Physics tracking: K and P percentiles among the humans of each map by level; tracking error "
        "and good cuts kept",
    )
    kept = getattr(inp, "p_controls", {}) or {}
    p = _k_origin(inp.synthetic.get("P"), kept)
    if inp.human is None:
        a.notes.append("Omitted: no human scores to rank K and P against.")
        return a
    if p is None:
        a.notes.append(f"not run: {Q5_COMMAND}")
        return a
    head = tracked_rollouts(p, inp.synthetic.get("K"))
    control = _control_rows(inp.synthetic.get("P", p), kept, inp.human)
    if not len(head):
        a.notes.append(f"not run: {Q5_COMMAND} (P.csv holds no rollouts tracked from K)")
    if control is None:
        a.notes.append(f"No control (the world's own plays tracked); not run: {Q5_CONTROL_COMMAND}")
    if not len(head) and control is None:
        return a
    plots, tables = {}, {}
    if len(head):
        head = _percentiles(head, inp.human, inp.maps)
        flag = str(head["exemplars"].iloc[0]) if "exemplars" in head.columns and len(head) else "own"
        what = (
            "the expert panel's K rollouts (the paper's plan)" if flag == "expert" else "the grid pairs' own K rollouts"
        )
        tables["by_level"] = _by_level(head, "K")
        keep = [
            c
            for c in PAIR + ["difficulty", "k_score", "p_score", "k_pct", "p_pct", *TRACKING, "good_orig", "good_kept"]
            if c in head.columns
        ]
        tables["per_rollout"] = head[keep].sort_values(["difficulty", "map_id", "player_id"]).reset_index(drop=True)
        plots["percentiles"] = _long(head, "K (rollout)")
        a.numbers["tracked"] = what
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.DegenerateWarning)
            a.numbers["r_k_p"] = float(M.pearson_r(head["k_score"], head["p_score"])) if len(head) >= 3 else math.nan
    if control is not None and len(control):
        control = _percentiles(control, inp.human, inp.maps)
        if len(control):
            tables["control_by_level"] = _by_level(control, "world")
            plots["control"] = _long(control, "world play")
    if not tables:
        a.notes.append("Omitted: no tracked map has human scores.")
        return a
    a.tables, a.plot = tables, plots
    a.headline = _q5_headline(a)
    return a


def _q5_headline(a: Answer) -> str:
    parts = []
    if "by_level" in a.tables:
        by = a.tables["by_level"]
        lv = by[by["difficulty"] != "all"]
        allr = by[by["difficulty"] == "all"].iloc[0]
        parts.append(
            f"Q5: tracking {a.numbers['tracked']} ({int(allr['rollouts'])} rollouts), the median percentile "
            f"among humans goes from {_fmt(allr['K_median_pct'], '.0f')} (K) to "
            f"{_fmt(allr['P_median_pct'], '.0f')} (P) (Wilcoxon p = {_fmt(allr['p'], '.2g')}); by level "
            + ", ".join(f"{r.difficulty} {r.K_median_pct:.0f}→{r.P_median_pct:.0f}" for r in lv.itertuples())
            + f"; hand error {_fmt(allr['hand_cm'], '.1f')} cm, good cuts kept "
            + (f"{100 * allr['good_cuts_kept']:.0f} %" if math.isfinite(allr["good_cuts_kept"]) else "–")
            + " (paper: P above 40 % on Normal, poor on Expert and up)"
        )
    if "control_by_level" in a.tables:
        c = a.tables["control_by_level"]
        c = c[c["difficulty"] == "all"].iloc[0]
        parts.append(
            f"control, the world's own plays tracked: {_fmt(c['world_median_pct'], '.0f')} → "
            f"{_fmt(c['P_median_pct'], '.0f')}"
        )
    return ("; ".join(parts) + ".") if parts else ""


# --------------------------------------------------------------------------- Q6


def sweep_frame(pred: pd.DataFrame) -> pd.DataFrame:
    """One row per (model, embed, seed) of the Q6 models: MSE and Pearson r on the test pairs."""
    rows = []
    sub = pred[pred["model"].isin(Q6_CONFIGS + Q6_EXTRA + Q6_FLAT)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        for (model, embed, seed), g in sub.groupby(["model", "embed", "seed"], dropna=False, sort=True):
            rows.append(
                {
                    "model": model,
                    "embed": embed,
                    "seed": seed,
                    "mse": float(((g["y_true"] - g["y_pred"]) ** 2).mean()),
                    "r": M.pearson_r(g["y_true"], g["y_pred"]),
                    "n": int(len(g)),
                }
            )
    return pd.DataFrame(rows, columns=["model", "embed", "seed", "mse", "r", "n"])


def _sweep_table(frame: pd.DataFrame) -> pd.DataFrame:
    g = frame.groupby(["model", "embed"], dropna=False, sort=True)
    out = g.agg(
        mse=("mse", "mean"),
        mse_sd=("mse", "std"),
        r=("r", "mean"),
        r_sd=("r", "std"),
        seeds=("seed", "nunique"),
        pairs=("n", "max"),
    ).reset_index()
    root = np.sqrt(out["seeds"].clip(lower=1))
    out["mse_se"], out["r_se"] = out.pop("mse_sd") / root, out.pop("r_sd") / root
    return out[["model", "embed", "mse", "mse_se", "r", "r_se", "seeds", "pairs"]]


def _pair_se(pred: pd.DataFrame, model: str, embed) -> pd.DataFrame:
    m = pred["model"] == model
    m &= pred["embed"].isna() if pd.isna(embed) else pred["embed"] == embed
    return pred[m].groupby(PAIR, as_index=False)[["y_true", "y_pred"]].mean()


def _q6_tests(pred: pd.DataFrame, best: pd.DataFrame) -> pd.DataFrame:
    """At each model's best embedding size: Wilcoxon on per-pair squared errors (seed-averaged predictions)."""
    at = {r.model: r.embed for r in best.itertuples()}
    rows = []
    for a_, b_ in (
        ("fm:K", "fm:none"),
        ("fm:P", "fm:none"),
        ("fm:KP", "fm:none"),
        ("fm:KP", "fm:K"),
        ("fm:P", "fm:K"),
        ("fm:KP-own", "fm:KP"),
    ):
        if a_ not in at or b_ not in at:
            continue
        pf = _pair_se(pred, a_, at[a_]).merge(_pair_se(pred, b_, at[b_]), on=PAIR, suffixes=("_a", "_b"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.DegenerateWarning)
            t = S.wilcoxon_paired(pf["y_true_a"], pf["y_pred_a"], pf["y_pred_b"])
        d = ((pf["y_pred_a"] - pf["y_true_a"]) ** 2 - (pf["y_pred_b"] - pf["y_true_a"]) ** 2).mean()
        rows.append(
            {
                "comparison": f"{a_} vs {b_}",
                "embed_a": at[a_],
                "embed_b": at[b_],
                "pairs": int(len(pf)),
                "mse_diff": float(d),
                "W": t.statistic,
                "p": t.p,
                "effect_rb": t.effect,
            }
        )
    tbl = pd.DataFrame(rows, columns=["comparison", "embed_a", "embed_b", "pairs", "mse_diff", "W", "p", "effect_rb"])
    S.with_p_adj(tbl)
    return tbl


def q6_sweep(inp) -> Answer:
    a = Answer("q6", "Does physics help PSP? FM sweep over embedding sizes for none, K, P, KP and Mean on N")
    pred = getattr(inp, "predictions", None)
    if pred is None:
        a.notes.append(f"not run: {Q6_COMMAND}")
        return a
    missing = [m for m in Q6_CONFIGS if m not in set(pred["model"])]
    if missing:
        a.notes.append(f"The fit has no {', '.join(missing)}; not run: {Q6_COMMAND}")
    if "fm:P" in missing and "fm:KP" in missing:
        return a
    frame = sweep_frame(pred)
    fm = frame[frame["model"].str.startswith("fm:") & frame["embed"].notna()]
    if fm["embed"].nunique() < 2:
        a.notes.append(f"Fewer than two embedding sizes in the fit (no sweep); not run: {Q6_COMMAND}")
    if not len(fm):
        return a
    seeds = int(fm.groupby(["model", "embed"])["seed"].nunique().min())
    if seeds < Q6_MIN_SEEDS:
        a.notes.append(f"Only {seeds} seed(s) per configuration: the SE bars need ≥ {Q6_MIN_SEEDS} ({Q6_COMMAND}).")
    tbl = _sweep_table(frame)
    curves = tbl[tbl["embed"].notna()]
    best = curves.loc[curves.groupby("model")["mse"].idxmin()].sort_values("mse").reset_index(drop=True)
    a.tables = {"sweep": tbl, "best": best, "tests": _q6_tests(pred, best)}
    a.plot = {"sweep": frame}
    a.numbers = {
        "embeds": sorted(int(e) for e in fm["embed"].unique()),
        "min_seeds": seeds,
        "best_mse": {r.model: r.mse for r in best.itertuples()},
        "best_embed": {r.model: int(r.embed) for r in best.itertuples()},
    }
    t = a.tables["tests"].set_index("comparison")
    words = [f"{r.model} {r.mse:.4g} (k={int(r.embed)})" for r in best.itertuples()]
    a.headline = (
        "Q6: best test MSE on N per configuration: "
        + ", ".join(words)
        + (f"; KP vs K Wilcoxon p = {_fmt(t.loc['fm:KP vs fm:K', 'p'], '.2g')}" if "fm:KP vs fm:K" in t.index else "")
        + (f"; P vs none p = {_fmt(t.loc['fm:P vs fm:none', 'p'], '.2g')}" if "fm:P vs fm:none" in t.index else "")
        + "."
    )
    return a
