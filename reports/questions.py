"""The paper's four questions, answered from a workspace's tables (numbers only; figures live in ``structure``).

* **Q1** Does elite Robo-Saber play like a strong human? Its percentile among the human scores on the same map
  (rows with ``exemplars == "elite"``: one per N map, conditioned on the elite player's exemplars).
* **Q2** Does choosing among candidates help? Mean TorchSaber score for N_traj 1, 4, 16, 32 (best candidate
  kept) against argmax (the network's most likely chunk) on the same pairs, N_ref 5, own exemplars; paired
  Wilcoxon signed-rank of each against argmax with the matched-pairs rank-biserial effect.
* **Q3** Do simulated scores track each player? Pearson r between simulated and human score per pair, pooled and
  within maps (each map's mean of both scores subtracted; maps with >= 2 pairs), for N_ref 0, 1, 5 and the
  oracle; paired bootstrap over pairs of within-map r for N_ref 5 against N_ref 0.
* **Q4** Do synthetic scores improve predictions on N? FM with K vs FM without, Biases, Mean, Player Sim and
  the oracle variants: MSE ± SE, r, Wilcoxon on per-pair squared errors (fm:K vs each), and the share of the
  oracle's MSE gain that K captures.

Q3's rows are the paper's best-of-N_traj rows first (``K N_ref=n``); psp's skill-matched rows are labelled as an
extra. Q3 per selection rule with the skill-quantile shortcut, Q3's style recognition and traces, Q5 and Q6 are
answered by their own modules and gathered with these by ``reports.answers.answer_all``.

The oracle (``synthetic/oracle.csv``) is the world's own motion model replaying the true player with fresh
draws: a world-only *diagnostic* upper bound, never a result. Every answer degrades to notes when its inputs
are absent. ``Answers.to_json()`` is what ``build.write_report`` stores as ``questions.json``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from generator.io import json_safe
from generator.rollout.selection import prediction_selection
from reports import metrics as M
from reports import stats as S

PAIR = ["player_id", "map_id"]
# The main rows of K.csv; "selection": None stands for the table's prediction selection (skill-matched where
# it has such rows, else best: generator.rollout.selection, the rule psp fit follows).
MAIN = {"n_ref": 5, "n_traj": 32, "selection": None, "exemplars": "own"}
N_TRAJ = (1, 4, 16, 32)
N_REFS = (0, 1, 5)
ORACLE = "oracle"
Q4_MODELS = ("fm:K", "fm:none", "player_sim:K", "biases", "mean", "fm:oracle", "player_sim:oracle")
CALIBRATION_BOOT = 2000
SCHEMA = 1


DIFF_ORDER = ("Easy", "Normal", "Hard", "Expert", "ExpertPlus")


def order_difficulty(values) -> list:
    """Distinct difficulties in the game's order (unknown names after, alphabetically)."""
    vals = list(dict.fromkeys(values))
    return sorted(vals, key=lambda v: (DIFF_ORDER.index(v) if v in DIFF_ORDER else len(DIFF_ORDER), str(v)))


def is_diagnostic(name: str) -> bool:
    """Oracle sources and models are diagnostics (world-only upper bounds), never results."""
    return ORACLE in str(name)


def label(name: str) -> str:
    return f"{name} (diagnostic)" if is_diagnostic(name) else str(name)


def variant_rows(frame: pd.DataFrame, **want) -> pd.DataFrame:
    """Rows of a synthetic table for one variant (``MAIN`` updated by ``want``; a value of None: any).

    A column the table lacks reads as its main value (a 4-column K.csv is all main rows). The main selection is
    the table's prediction selection (:func:`main_selection`) unless ``want`` names one (or None: any).
    """
    spec = {**MAIN, "selection": main_selection(frame), **want}
    keep = np.ones(len(frame), dtype=bool)
    for col, val in spec.items():
        if val is None:
            continue
        if col in frame.columns:
            if col in ("n_ref", "n_traj"):
                keep &= pd.to_numeric(frame[col], errors="coerce").to_numpy() == float(val)
            else:
                keep &= frame[col].astype(str).str.strip().str.lower().to_numpy() == str(val).lower()
        elif val != MAIN[col] and not (col == "selection" and val == "best"):
            keep[:] = False
    return frame[keep]


def main_selection(frame: pd.DataFrame) -> str:
    """The selection of a table's prediction rows: skill where it has skill rows, else best (a table without
    the column is all best-of-n rows)."""
    if "selection" not in frame.columns:
        return "best"
    return prediction_selection(frame["selection"].dropna().astype(str)) or "best"


def main_rows(frame: pd.DataFrame) -> pd.DataFrame:
    return variant_rows(frame)


def elite_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows conditioned on an elite player's exemplars: those at the main settings, else any elite rows."""
    anyway = variant_rows(frame, exemplars="elite", n_ref=None, n_traj=None, selection=None)
    main = variant_rows(anyway, exemplars="elite")
    return main if len(main) else anyway


def per_pair(frame: pd.DataFrame, name: str = "score") -> pd.DataFrame:
    """One score per (player, map): the mean of that pair's rows."""
    return frame.groupby(PAIR, as_index=False)["score"].mean().rename(columns={"score": name})


@dataclass
class Answer:
    """One question's answer: JSON numbers, tables (also stored as records) and figure inputs (not stored)."""

    key: str
    question: str
    numbers: dict = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    plot: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    headline: str = ""

    @property
    def available(self) -> bool:
        return bool(self.numbers or self.tables)

    def to_json(self) -> dict:
        return json_safe(
            {
                "question": self.question,
                "available": self.available,
                "headline": self.headline,
                "notes": list(self.notes),
                **self.numbers,
                **{k: v.to_dict(orient="records") for k, v in self.tables.items()},
            }
        )


@dataclass
class Answers:
    """Q1–Q4 (this module), and where answered (``reports.answers``): Q3's selection rules and shortcut
    (``q3_rules``), Q3's style recognition (``q3_style``), Q5 and Q6."""

    q1: Answer
    q2: Answer
    q3: Answer
    q4: Answer
    notes: list[str] = field(default_factory=list)
    q3_rules: Answer | None = None
    q3_style: Answer | None = None
    q3_traces: Answer | None = None
    q5: Answer | None = None
    q6: Answer | None = None

    def __iter__(self):
        return iter(
            [
                a
                for a in (
                    self.q1,
                    self.q2,
                    self.q3,
                    self.q3_rules,
                    self.q3_style,
                    self.q3_traces,
                    self.q4,
                    self.q5,
                    self.q6,
                )
                if a is not None
            ]
        )

    def to_json(self) -> dict:
        return {
            "schema": SCHEMA,
            "oracle_is_diagnostic": True,
            "notes": list(self.notes),
            **{a.key: a.to_json() for a in self},
        }


def _f(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _fmt(x, spec: str = ".3f") -> str:
    x = _f(x)
    return format(x, spec) if math.isfinite(x) else "–"


def _split_pairs(inp, which: str) -> pd.DataFrame | None:
    split = getattr(inp, "split", None)
    if split is None:
        return None
    if which == "N":
        return split.test[PAIR].drop_duplicates()
    return split.holdout_pairs.drop_duplicates()


def _human_pairs(inp) -> pd.DataFrame | None:
    return None if inp.human is None else per_pair(inp.human, "human")


# --------------------------------------------------------------------------- Q1


def q1_elite(inp) -> Answer:
    a = Answer("q1", "Elite Robo-Saber's percentile among the human scores on the same map")
    k = inp.synthetic.get("K")
    if k is None:
        a.notes.append("Omitted: no Robo-Saber K scores (synthetic/K.csv).")
        return a
    elite = elite_rows(k)
    if not len(elite):
        a.notes.append("Omitted: synthetic/K.csv has no elite rows (exemplars = elite).")
        return a
    if inp.human is None:
        a.notes.append("Omitted: no human scores to rank the elite agent against.")
        return a
    per_map = elite.groupby("map_id", as_index=False).agg(
        elite_player=("player_id", lambda s: ",".join(sorted(set(map(str, s))))), score=("score", "mean")
    )
    per_map["percentile"] = M.percentile_vs_humans(per_map, inp.human).to_numpy()
    hum = inp.human.groupby("map_id")["score"].agg(["size", "median"])
    per_map["n_humans"] = per_map["map_id"].map(hum["size"]).fillna(0).astype(int)
    per_map["human_median"] = per_map["map_id"].map(hum["median"])
    if inp.maps is not None and "difficulty" in inp.maps.columns:
        diff = inp.maps.drop_duplicates("map_id").set_index("map_id")["difficulty"]
        per_map["difficulty"] = per_map["map_id"].map(diff).fillna("unknown").astype(str)
    else:
        per_map["difficulty"] = "unknown"
        a.notes.append("No map table with difficulty: the by-difficulty breakdown has one group, 'unknown'.")
    missing = int(per_map["percentile"].isna().sum())
    if missing:
        a.notes.append(f"{missing} elite map(s) have no human score and are left out.")
    per_map = per_map.dropna(subset=["percentile"])
    if not len(per_map):
        a.notes.append("Omitted: no elite map has human scores.")
        return a
    per_map = per_map[["map_id", "difficulty", "elite_player", "score", "human_median", "n_humans", "percentile"]]
    rows = []
    for d in order_difficulty(per_map["difficulty"]):
        p = per_map.loc[per_map["difficulty"] == d, "percentile"]
        rows.append(
            {
                "difficulty": d,
                "maps": int(p.size),
                "median_percentile": float(p.median()),
                "q25": float(p.quantile(0.25)),
                "q75": float(p.quantile(0.75)),
                "share_above_median_human": float((p > 50).mean()),
            }
        )
    by = pd.DataFrame(rows)
    a.tables = {"by_difficulty": by, "per_map": per_map.sort_values(["difficulty", "map_id"]).reset_index(drop=True)}
    med = float(per_map["percentile"].median())
    a.numbers = {
        "n_maps": int(len(per_map)),
        "median_percentile": med,
        "mean_percentile": float(per_map["percentile"].mean()),
    }
    a.plot = {"percentiles": per_map.assign(variant="elite")}
    a.headline = (
        f"Q1: elite Robo-Saber's median percentile among humans on the same map is {med:.0f} "
        f"({len(per_map)} maps; by difficulty: "
        + ", ".join(f"{r.difficulty} {r.median_percentile:.0f}" for r in by.itertuples())
        + ")."
    )
    return a


# --------------------------------------------------------------------------- Q2


def q2_selection(inp) -> Answer:
    a = Answer("q2", "Mean TorchSaber score by number of candidates (best kept) against argmax, same pairs")
    k = inp.synthetic.get("K")
    if k is None:
        a.notes.append("Omitted: no Robo-Saber K scores (synthetic/K.csv).")
        return a
    variants = [(f"best of {n}", "best", n, variant_rows(k, n_traj=n, selection="best")) for n in N_TRAJ]
    variants.append(("argmax", "argmax", 1, variant_rows(k, selection="argmax", n_traj=None)))
    present = [(lab, sel, n, per_pair(g)) for lab, sel, n, g in variants if len(g)]
    if len(present) < 2:
        a.notes.append(
            "Omitted: synthetic/K.csv has no selection variants (N_traj 1/4/16 or argmax rows "
            "with N_ref 5, own exemplars)."
        )
        return a
    n_pairs = _split_pairs(inp, "N")
    common = None
    for _, _, _, g in present:
        keys = g[PAIR]
        common = keys if common is None else common.merge(keys, on=PAIR)
    if n_pairs is not None:
        common = common.merge(n_pairs, on=PAIR)
    else:
        a.notes.append("No paper split (splits/paper/): compared on the pairs every variant has.")
    if not len(common):
        a.notes.append("Omitted: the selection variants share no pair.")
        return a
    wide = common.copy()
    for lab, _, _, g in present:
        wide = wide.merge(g.rename(columns={"score": lab}), on=PAIR)
    have_argmax = present[-1][0] == "argmax"
    if not have_argmax:
        a.notes.append("No argmax rows in synthetic/K.csv: means only, no tests.")
    rows = []
    for lab, sel, n, _ in present:
        s = wide[lab].to_numpy(float)
        row = {
            "variant": lab,
            "selection": sel,
            "n_traj": n,
            "pairs": int(s.size),
            "mean": float(s.mean()),
            "se": float(s.std(ddof=1) / math.sqrt(s.size)) if s.size > 1 else math.nan,
            "diff_vs_argmax": math.nan,
            "W": math.nan,
            "p": math.nan,
            "effect_rb": math.nan,
            "n_tested": 0,
        }
        if have_argmax and lab != "argmax":
            d = s - wide["argmax"].to_numpy(float)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", M.DegenerateWarning)
                t = S.wilcoxon_signed_rank(d)
            row.update(diff_vs_argmax=float(d.mean()), W=t.statistic, p=t.p, effect_rb=t.effect, n_tested=t.n)
        rows.append(row)
    tbl = pd.DataFrame(rows)
    tbl.insert(tbl.columns.get_loc("p") + 1, "p_adj", S.benjamini_hochberg(tbl["p"].to_numpy()))
    a.tables = {"variants": tbl}
    a.numbers = {"n_pairs": int(len(wide))}
    main = tbl[tbl["variant"] == f"best of {MAIN['n_traj']}"]
    if have_argmax and len(main):
        m = main.iloc[0]
        a.numbers["best32_vs_argmax"] = {
            "diff": m["diff_vs_argmax"],
            "p": m["p"],
            "effect_rb": m["effect_rb"],
            "n": int(m["n_tested"]),
            "mean_best32": m["mean"],
            "mean_argmax": float(tbl.loc[tbl["variant"] == "argmax", "mean"].iloc[0]),
        }
        a.headline = (
            f"Q2: best of {MAIN['n_traj']} candidates scores {_fmt(m['mean'])} against argmax's "
            f"{_fmt(a.numbers['best32_vs_argmax']['mean_argmax'])} on the same {len(wide)} pairs "
            f"(difference {_fmt(m['diff_vs_argmax'], '+.3f')}, Wilcoxon p = {_fmt(m['p'], '.2g')}, "
            f"rank-biserial {_fmt(m['effect_rb'], '+.2f')})."
        )
    a.plot = {"selection": tbl}
    return a


# --------------------------------------------------------------------------- Q3


def _calibration_frame(sim: pd.DataFrame, human: pd.DataFrame, pairs: pd.DataFrame | None) -> pd.DataFrame:
    both = per_pair(sim, "sim").merge(human, on=PAIR)
    if pairs is not None:
        both = both.merge(pairs, on=PAIR)
    size = both.groupby("map_id")["map_id"].transform("size")
    within = size >= 2
    both["human_w"] = np.where(within, M.demean_within(both["human"], both["map_id"]), np.nan)
    both["sim_w"] = np.where(within, M.demean_within(both["sim"], both["map_id"]), np.nan)
    return both


RULE_WORDS = {"best": f"best of {MAIN['n_traj']}", "skill": "skill-matched"}


def q3_name(rule: str, n_ref: int) -> str:
    """A Q3 variant's name: the paper's best-of-N rows plainly, psp's skill-matched rows marked as an extra."""
    return f"K N_ref={n_ref}" if rule == "best" else f"K N_ref={n_ref}, skill-matched (psp extra)"


def q3_calibration(inp, n_boot: int = CALIBRATION_BOOT, seed: int = 0) -> Answer:
    """Q3: r between simulated and human score per pair, pooled and within maps, for each N_ref (the paper's rule
    and psp's skill-matched rows) and the oracle; N_ref 5 against N_ref 0 by a paired bootstrap."""
    a = Answer("q3", "Pearson r between simulated and human score per pair, pooled and within maps")
    human = _human_pairs(inp)
    if human is None:
        a.notes.append("Omitted: no human scores.")
        return a
    sources = _q3_sources(inp, a)
    pairs = _split_pairs(inp, "NR")
    if pairs is None:
        a.notes.append("No paper split (splits/paper/): every pair with a human and a simulated score is used.")
    rows, frames = _q3_rows(sources, human, pairs)
    if not rows:
        a.notes.append("Omitted: no synthetic variant shares three pairs with the human scores.")
        return a
    tbl = pd.DataFrame(rows).drop(columns="name")
    a.tables = {"variants": tbl}
    a.plot = {"calibration": {label(k_): f for k_, f in frames.items()}}
    a.numbers = {}
    _q3_bootstrap(a, frames, n_boot, seed)
    a.numbers["pooled_r"] = {r["name"]: r["pooled_r"] for r in rows}
    a.numbers["within_r"] = {r["name"]: r["within_r"] for r in rows}
    orc = tbl[tbl["diagnostic"]]
    if a.headline:
        a.headline += f"; the oracle diagnostic reaches {_fmt(orc['within_r'].iloc[0])}." if len(orc) else "."
    return a


def _q3_sources(inp, a: Answer) -> list[tuple[str, int | None, pd.DataFrame]]:
    """(name, N_ref or None for the oracle, rows) of each Q3 variant; notes for the missing tables."""
    k = inp.synthetic.get("K")
    sources = []
    if k is not None:  # the paper's rule (best of N_traj) first; psp's skill-matched rows as a labelled extra
        sources += [
            (q3_name(rule, n), n, variant_rows(k, n_ref=n, selection=rule))
            for rule in ("best", "skill")
            for n in N_REFS
        ]
    else:
        a.notes.append("No Robo-Saber K scores (synthetic/K.csv).")
    oracle = getattr(inp, "oracle", None)
    if oracle is not None:
        sources.append((ORACLE, None, oracle))
    else:
        a.notes.append("No oracle scores (synthetic/oracle.csv): no diagnostic upper bound.")
    return sources


def _q3_rows(sources, human: pd.DataFrame, pairs) -> tuple[list[dict], dict[str, pd.DataFrame]]:
    """One table row per variant with at least three pairs (pooled r with its Fisher CI, within-map r), and the
    calibration frame of each."""
    rows, frames = [], {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        for name, n_ref, g in sources:
            if not len(g):
                continue
            f = _calibration_frame(g, human, pairs)
            if len(f) < 3:
                continue
            pooled = M.pearson_fisher_ci(f["human"], f["sim"])
            within = M.within_pearson_r(f["human"], f["sim"], f["map_id"])
            frames[name] = f
            rows.append(
                {
                    "variant": label(name),
                    "name": name,
                    "source": ORACLE if n_ref is None else "K",
                    "n_ref": n_ref if n_ref is not None else math.nan,
                    "diagnostic": is_diagnostic(name),
                    "pairs": int(len(f)),
                    "maps": int(f["map_id"].nunique()),
                    "rollouts": float(g.groupby(PAIR).size().reindex(pd.MultiIndex.from_frame(f[PAIR])).mean()),
                    "pooled_r": pooled.value,
                    "pooled_lo": pooled.lo,
                    "pooled_hi": pooled.hi,
                    "within_r": within.value,
                    "within_pairs": within.n,
                    "within_maps": within.n_groups,
                }
            )
    return rows, frames


def _q3_bootstrap(a: Answer, frames: dict[str, pd.DataFrame], n_boot: int, seed: int) -> None:
    """Within-map r of N_ref 5 against N_ref 0 at the paper's rule (else psp's) by a paired bootstrap over pairs:
    into ``a.numbers`` and the headline, or a note saying why not."""
    rule = "best" if q3_name("best", N_REFS[-1]) in frames else "skill"
    hi, lo = q3_name(rule, N_REFS[-1]), q3_name(rule, N_REFS[0])
    if not (hi in frames and lo in frames):
        a.notes.append("No bootstrap of N_ref 5 against N_ref 0: synthetic/K.csv lacks one of them.")
        return
    if not frames[hi]["human_w"].notna().any():
        a.notes.append("No map has two pairs with both N_ref 5 and N_ref 0 rows: no within-map r to compare.")
        return
    both = frames[hi][PAIR + ["human", "sim"]].merge(frames[lo][PAIR + ["sim"]], on=PAIR, suffixes=("_a", "_b"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        bd = S.paired_bootstrap_within_r(
            both["human"], both["sim_a"], both["sim_b"], both["map_id"], n_boot=n_boot, seed=seed
        )
    a.numbers["bootstrap_nref5_vs_nref0"] = {
        "a": hi,
        "b": lo,
        "within_r_a": bd.a,
        "within_r_b": bd.b,
        "diff": bd.diff,
        "se": bd.se,
        "lo": bd.lo,
        "hi": bd.hi,
        "p_one_sided": bd.p_one_sided,
        "pairs": bd.n,
        "maps": bd.n_groups,
        "n_boot": bd.n_boot,
        "seed": bd.seed,
    }
    a.headline = (
        f"Q3: within maps, r(simulated, human) is {_fmt(bd.a)} with N_ref 5 against {_fmt(bd.b)} "
        f"with N_ref 0 at {'the paper' if rule == 'best' else 'psp'}'s rule ({RULE_WORDS[rule]}; "
        f"difference {_fmt(bd.diff, '+.3f')}, one-sided bootstrap p = "
        f"{_fmt(bd.p_one_sided, '.2g')}, {bd.n} pairs on {bd.n_groups} maps)"
    )


# --------------------------------------------------------------------------- Q4


def _pair_errors(pred: pd.DataFrame, model: str, embed) -> pd.DataFrame:
    m = pred["model"] == model
    m &= pred["embed"].isna() if pd.isna(embed) else pred["embed"] == embed
    return pred[m].groupby(PAIR, as_index=False)[["y_true", "y_pred"]].mean()


def q4_prediction(inp, st) -> Answer:
    """Q4: on N, FM with K against FM without, the baselines, Player Sim and the oracle (MSE, r, Wilcoxon
    against fm:K, BH-adjusted) and the share of the oracle's gain that K captures."""
    a = Answer("q4", "Prediction on N: FM with K against FM without, baselines, Player Sim and the oracle")
    if st is None or st.summary is None:
        a.notes.append(
            "Omitted: no fit predictions (fit/predictions.csv); run `psp fit --workspace WS --synthetic K,oracle`."
        )
        return a
    summ = st.summary.set_index("model")
    present = [m for m in Q4_MODELS if m in summ.index]
    absent = [m for m in Q4_MODELS if m not in summ.index]
    if absent:
        a.notes.append("Not in the fit results: " + ", ".join(absent) + ".")
    if not present:
        a.notes.append("Omitted: the fit has none of the models " + ", ".join(Q4_MODELS) + ".")
        return a
    nset = _split_pairs(inp, "N")
    pairs_pred = inp.predictions[PAIR].drop_duplicates()
    if nset is not None and len(pairs_pred.merge(nset, on=PAIR)) < len(pairs_pred):
        a.notes.append("Some test pairs of the fit are not in the paper split's N: the fit used another split.")
    ref = "fm:K"
    rows, errs = _q4_rows(inp.predictions, summ, present)
    if ref in errs:
        _q4_tests(rows, present, errs, ref)
    else:
        a.notes.append("No fm:K in the fit: no Wilcoxon tests against it.")
    tbl = pd.DataFrame(rows)
    tbl.insert(tbl.columns.get_loc("p") + 1, "p_adj", S.benjamini_hochberg(tbl["p"].to_numpy()))
    a.tables = {"models": tbl}
    mse, share, share_note = _q4_gain_share(summ)
    if share_note:
        a.notes.append(f"Share of the oracle's gain captured by K is undefined: {share_note}.")
    a.numbers = {"mse": mse, "gain_share": share, "gain_share_note": share_note, "n_pairs": int(tbl["pairs"].max())}
    a.plot = _q4_plot(st, summ, present)
    if ref in errs and "fm:none" in errs:
        r_none = tbl[tbl["model"] == "fm:none"].iloc[0]
        a.headline = (
            f"Q4: on N, fm:K has MSE {_fmt(mse['fm:K'], '.4g')} against fm:none's "
            f"{_fmt(mse['fm:none'], '.4g')} (Wilcoxon p = {_fmt(r_none['p'], '.2g')}, rank-biserial "
            f"{_fmt(r_none['effect_rb'], '+.2f')}; < 0: fm:K's errors are smaller)"
            + (f"; K captures {100 * share:.0f} % of the oracle's gain (diagnostic)." if math.isfinite(share) else ".")
        )
    return a


def _q4_rows(pred: pd.DataFrame, summ: pd.DataFrame, present: list[str]) -> tuple[list[dict], dict]:
    """One table row per present model (its best configuration's numbers, tests still empty) and its per-pair
    seed-averaged predictions."""
    rows, errs = [], {}
    for m in present:
        s = summ.loc[m]
        errs[m] = _pair_errors(pred, m, s["embed"])
        rows.append(
            {
                "model": label(m),
                "config": s["config"],
                "diagnostic": is_diagnostic(m),
                "mse": s["mse"],
                "mse_se": s["mse_se"],
                "se_over": s["se_over"],
                "r": s["r"],
                "pairs": int(s["n_pairs"]),
                "seeds": int(s["n_seeds"]),
                "W": math.nan,
                "p": math.nan,
                "effect_rb": math.nan,
                "n_tested": 0,
            }
        )
    return rows, errs


def _q4_tests(rows: list[dict], present: list[str], errs: dict, ref: str) -> None:
    """Wilcoxon signed-rank of each model's per-pair squared errors against ``ref``'s, into its row."""
    for row, m in zip(rows, present):
        if m == ref:
            continue
        pf = errs[ref].merge(errs[m], on=PAIR, suffixes=("_a", "_b"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.DegenerateWarning)
            t = S.wilcoxon_paired(pf["y_true_a"], pf["y_pred_a"], pf["y_pred_b"])
        row.update(W=t.statistic, p=t.p, effect_rb=t.effect, n_tested=t.n)


def _q4_gain_share(summ: pd.DataFrame) -> tuple[dict, float, str | None]:
    """MSE of fm:none, fm:K and fm:oracle, the share of the oracle's gain K captures, and why it is undefined."""
    mse = {m: _f(summ.loc[m, "mse"]) if m in summ.index else math.nan for m in ("fm:none", "fm:K", "fm:oracle")}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        share = M.gain_share(mse["fm:none"], mse["fm:K"], mse["fm:oracle"])
    share_note = None
    if "fm:oracle" not in summ.index:
        share_note = "no fm:oracle in the fit (run `psp fit --synthetic K,oracle`)"
    elif not (math.isfinite(mse["fm:none"]) and math.isfinite(mse["fm:K"])):
        share_note = "fm:none or fm:K missing"
    elif not math.isfinite(share):
        share_note = "the oracle does not lower the MSE of fm:none: no gain to share"
    return mse, share, share_note


def _q4_plot(st, summ: pd.DataFrame, present: list[str]) -> dict:
    """Figure inputs: predicted-vs-true density and absolute errors of each present model's best configuration."""
    return {
        "density": {
            label(m): st.density[summ.loc[m, "config"]] for m in present if summ.loc[m, "config"] in st.density
        },
        "abs_errors": {
            label(m): np.abs(st.residuals[summ.loc[m, "config"]])
            for m in present
            if summ.loc[m, "config"] in st.residuals
        },
    }


# --------------------------------------------------------------------------- all four


def answer(inp, st=None, n_boot: int = CALIBRATION_BOOT, seed: int = 0) -> Answers:
    """Answer Q1–Q4 from report inputs (and the prediction statistics ``st`` from ``describe``)."""
    notes = []
    if getattr(inp, "split", None) is None:
        notes.append("No paper split (splits/paper/split.json): N and R are unknown; pairs are taken as found.")
    return Answers(
        q1_elite(inp), q2_selection(inp), q3_calibration(inp, n_boot=n_boot, seed=seed), q4_prediction(inp, st), notes
    )
