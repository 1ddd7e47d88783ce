"""Stage 1 of a report: numbers only. ``describe(inputs) -> Stats`` (no figures, no markup); the paper's
four questions are answered by ``reports.questions`` into ``Stats.questions``.

Conventions (stated again in the report's captions):

* A *configuration* is a (model, embedding size) pair; models without an embedding have ``embed`` NaN.
* MSE is averaged over seeds; its SE is the sd over seeds / sqrt(seeds) when there are ≥ 2 seeds, else the
  per-pair SE. The 95 % CI is a cluster bootstrap that resamples maps (all rows of a map together).
* r is averaged over seeds like MSE; ``r_pooled`` with its Fisher and bootstrap CIs, Spearman and the
  Wilcoxon test use one prediction per pair (the mean over seeds), so each pair counts once.
* Figures pool every seed's rows of a configuration (their MSE is the mean over seeds).
* The reference is the best Player Sim model (oracle models, diagnostics, never); without synthetic data,
  the best baseline (mean, biases).
  p-values are Wilcoxon signed-rank on paired squared errors, Benjamini–Hochberg adjusted over every
  configuration compared (the whole sweep).
* The summary lists each model at its best embedding size, chosen on the same test pairs (optimistic
  for FM, stated in the caption); the sweep section lists all sizes.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from generator.errors import TableError
from reports import metrics as M
from reports import questions as Q
from reports import stats as S
from reports.answers import answer_all
from reports.inputs import ReportInputs
from reports.leaderboard import LeaderboardAnswer, describe_leaderboard

ALPHA = 0.05
BASELINES = ("mean", "biases")


@dataclass
class Stats:
    configs: pd.DataFrame | None = None  # one row per (model, embed) with all numbers
    per_seed: pd.DataFrame | None = None  # (model, embed, seed, mse, r, n)
    summary: pd.DataFrame | None = None  # best embed per model
    reference: str | None = None
    reference_kind: str = ""
    per_difficulty: pd.DataFrame | None = None
    ranking: pd.DataFrame | None = None
    ranking_band: tuple[float, float] | None = None
    residuals: dict[str, np.ndarray] = field(default_factory=dict)
    density: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    score_groups: dict[str, np.ndarray] = field(default_factory=dict)
    questions: Q.Answers | None = None  # the paper's questions (reports.questions, reports.answers)
    data_counts: pd.DataFrame | None = None
    fit_metrics: pd.DataFrame | None = None
    seeds: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    leaderboard: LeaderboardAnswer | None = None  # held-out maps on a leaderboard (reports.leaderboard)


def config_label(model: str, embed) -> str:
    return model if embed is None or (isinstance(embed, float) and math.isnan(embed)) else f"{model} k={int(embed)}"


def _select(pred: pd.DataFrame, model: str, embed) -> pd.DataFrame:
    m = pred["model"] == model
    m &= pred["embed"].isna() if pd.isna(embed) else pred["embed"] == embed
    return pred[m]


def _per_seed(pred: pd.DataFrame) -> pd.DataFrame:
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        for (model, embed, seed), g in pred.groupby(["model", "embed", "seed"], dropna=False, sort=True):
            m = M.mse_se(g["y_true"], g["y_pred"])
            rows.append((model, embed, seed, m.value, m.se, M.pearson_r(g["y_true"], g["y_pred"]), m.n))
    return pd.DataFrame(rows, columns=["model", "embed", "seed", "mse", "mse_pair_se", "r", "n"])


def _verdict(p_adj: float, effect: float, ref: str, n_pairs: int = 1, n_tested: int = 1) -> str:
    if n_pairs > 0 and n_tested == 0:
        return f"same errors as {ref} on every pair"
    if not math.isfinite(p_adj):
        return "not tested"
    size = abs(effect)
    mag = "negligibly" if size < 0.1 else "slightly" if size < 0.3 else "clearly" if size < 0.5 else "much"
    if p_adj >= ALPHA:
        return f"no clear difference from {ref}"
    return f"{mag} {'better' if effect < 0 else 'worse'} than {ref}"


def describe_predictions(
    pred: pd.DataFrame,
    maps: pd.DataFrame | None,
    n_boot: int = 500,
    seed: int = 0,
    band: tuple[float, float] | None = None,
    k: int = 10,
) -> Stats:
    """Every configuration's numbers, its test against the reference, the per-model summary, the breakdown by
    difficulty and the ranking metrics (see the module docstring for the conventions)."""
    st = Stats()
    st.seeds = sorted(int(s) for s in pred["seed"].unique())
    st.per_seed = _per_seed(pred)
    cfg = _config_table(pred, st.per_seed, n_boot, seed)
    ref_row = _reference_row(cfg, st)
    _test_against_reference(pred, cfg, ref_row, st.reference)
    st.configs = cfg
    finite = cfg.dropna(subset=["mse"])
    best = cfg.loc[finite.groupby("model")["mse"].idxmin()].sort_values("mse").reset_index(drop=True)
    st.summary = best
    pooled = _best_pairs(pred, best, st)
    if maps is not None and "difficulty" in maps.columns:
        joined = pooled.merge(maps[["map_id", "difficulty"]], on="map_id", how="left")
        st.per_difficulty = M.per_group(joined, ["config", "difficulty"])
    else:
        st.notes.append("Per-difficulty breakdown omitted: no map table with a difficulty column.")
    if band is None:
        q = pooled.drop_duplicates(["player_id", "map_id"])["y_true"].quantile([1 / 3, 2 / 3])
        band = (float(q.iloc[0]), float(q.iloc[1]))
    st.ranking_band = band
    st.ranking = _ranking_table(pooled, band, k)
    return st


def _config_table(pred: pd.DataFrame, per_seed: pd.DataFrame, n_boot: int, seed: int) -> pd.DataFrame:
    """One row per configuration: MSE with its SE and cluster-bootstrap CI, r (per seed and pooled, with Fisher
    and bootstrap CIs), Spearman and the counts."""
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.DegenerateWarning)
        for (model, embed), g in per_seed.groupby(["model", "embed"], dropna=False, sort=True):
            sub = _select(pred, model, embed)
            n_seeds = len(g)
            if n_seeds >= 2:
                se, se_kind = float(g["mse"].std(ddof=1) / math.sqrt(n_seeds)), "seeds"
            else:
                se, se_kind = float(g["mse_pair_se"].iloc[0]), "pairs"
            ci = M.mse_cluster_ci(sub["y_true"], sub["y_pred"], sub["map_id"], n_boot=n_boot, seed=seed)
            avg = sub.groupby(["player_id", "map_id"], as_index=False)[["y_true", "y_pred"]].mean()
            fz = M.pearson_fisher_ci(avg["y_true"], avg["y_pred"])
            rb = M.pearson_bootstrap_ci(avg["y_true"], avg["y_pred"], avg["map_id"], n_boot=n_boot, seed=seed)
            rows.append(
                dict(
                    config=config_label(model, embed),
                    model=model,
                    embed=embed,
                    mse=float(g["mse"].mean()),
                    mse_se=se,
                    se_over=se_kind,
                    mse_lo=ci.lo,
                    mse_hi=ci.hi,
                    r=float(g["r"].mean()),
                    r_pooled=fz.value,
                    r_fisher_lo=fz.lo,
                    r_fisher_hi=fz.hi,
                    r_boot_lo=rb.lo,
                    r_boot_hi=rb.hi,
                    spearman=M.spearman_rho(avg["y_true"], avg["y_pred"]),
                    n_pairs=len(avg),
                    n_maps=avg["map_id"].nunique(),
                    n_seeds=n_seeds,
                )
            )
    return pd.DataFrame(rows)


def _reference_row(cfg: pd.DataFrame, st: Stats) -> pd.Series:
    """The reference configuration: the best Player Sim, else the best plain baseline, else the best non-oracle
    configuration; sets ``st.reference`` and ``st.reference_kind``."""
    diag = cfg["model"].map(Q.is_diagnostic)  # oracle models are diagnostics, never the reference
    psim = cfg[cfg["model"].str.startswith("player_sim") & ~diag]
    base = cfg[cfg["model"].isin(BASELINES)]
    ref_pool, st.reference_kind = (psim, "Player Sim") if len(psim) else (base, "best baseline")
    ref_pool = ref_pool[ref_pool["mse"].notna()]
    if not len(ref_pool):
        ref_pool, st.reference_kind = cfg[cfg["mse"].notna() & ~diag], "best configuration"
    if not len(ref_pool):
        ref_pool = cfg[cfg["mse"].notna()]
    if not len(ref_pool):
        raise TableError("no model has a finite prediction for any test pair", field="y_pred")
    ref_row = ref_pool.loc[ref_pool["mse"].idxmin()]
    st.reference = ref_row["config"]
    return ref_row


def _test_against_reference(pred: pd.DataFrame, cfg: pd.DataFrame, ref_row: pd.Series, reference: str) -> None:
    """Add to ``cfg`` each configuration's Wilcoxon test against the reference on their common pairs, the
    BH-adjusted p and the verdict in words."""
    tests = []
    for _, row in cfg.iterrows():
        if row["config"] == reference:
            tests.append((math.nan, math.nan, math.nan, 0, 0))
            continue
        pf = S.paired_frame(pred, _sel(row), _sel(ref_row))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.DegenerateWarning)
            t = S.wilcoxon_paired(pf["y_true"], pf["pred_a"], pf["pred_b"])
        tests.append((t.statistic, t.p, t.effect, t.n, len(pf)))
    cfg[["wilcoxon_W", "p", "effect_rb", "n_tested", "n_common"]] = pd.DataFrame(tests, index=cfg.index)
    cfg["p_adj"] = S.benjamini_hochberg(cfg["p"].to_numpy())
    cfg["verdict"] = [
        ("reference" if c == reference else _verdict(pa, e, reference, int(nc), int(nt)))
        for c, pa, e, nc, nt in zip(cfg["config"], cfg["p_adj"], cfg["effect_rb"], cfg["n_common"], cfg["n_tested"])
    ]


def _best_pairs(pred: pd.DataFrame, best: pd.DataFrame, st: Stats) -> pd.DataFrame:
    """Per-model data for figures and breakdowns (best embedding of each model): residuals and density into
    ``st``; the seed-averaged pairs of every model, pooled."""
    frames = []
    for _, row in best.iterrows():
        sub = _select(pred, row["model"], row["embed"])
        st.residuals[row["config"]] = (sub["y_pred"] - sub["y_true"]).to_numpy()
        st.density[row["config"]] = (sub["y_true"].to_numpy(), sub["y_pred"].to_numpy())
        avg = sub.groupby(["player_id", "map_id"], as_index=False)[["y_true", "y_pred"]].mean()
        avg["config"] = row["config"]
        frames.append(avg)
    return pd.concat(frames, ignore_index=True)


def _ranking_table(pooled: pd.DataFrame, band: tuple[float, float], k: int) -> pd.DataFrame:
    """Per configuration, the per-player ranking metrics averaged: Spearman, NDCG@k and the band hit rate."""
    rk = []
    for cfg_name, g in pooled.groupby("config", sort=False):
        per = M.ranking_metrics(g, k=k, band=band)
        rk.append(
            dict(
                config=cfg_name,
                players=len(per),
                spearman=per["spearman"].mean(),
                ndcg=per[f"ndcg@{k}"].mean(),
                hit_rate=per["hit_rate"].mean(),
                players_in_band=int(per["hit_rate"].notna().sum()),
            )
        )
    return pd.DataFrame(rk)


def _sel(row) -> dict:
    d = {"model": row["model"]}
    if not pd.isna(row["embed"]):
        d["embed"] = row["embed"]
    else:
        d["embed"] = np.nan
    return d


def _elite_groups(inp: ReportInputs, src: str, frame: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """A source's elite groups: the paper's Q1 protocol (held-out elite players, best of N at N_ref 5) and psp's
    extra elite rows, each its own group so the two protocols never mix."""
    out = []
    paper = Q.paper_mask(frame, getattr(inp, "split", None), Q.paper_record(inp))
    if paper.any():
        rows = Q.variant_rows(frame[paper], exemplars="elite", selection="best")
        out.append((f"Robo-Saber {src} elite (paper's Q1 protocol)", rows))
    elite = Q.elite_rows(frame[~paper])
    if len(elite):
        out.append((f"Robo-Saber {src} elite{' (psp extra)' if paper.any() else ''}", elite))
    return [(name, g) for name, g in out if len(g)]


def _variant_frames(inp: ReportInputs) -> list[tuple[str, pd.DataFrame]]:
    """Synthetic tables as the score-distribution groups: K's main rows per N_ref (own exemplars, 32 candidates,
    the prediction selection: skill-matched rows labelled as psp's extra, else best of 32), K's elite rows (the
    paper's Q1 protocol apart from psp's extra), the expert reference players' rows (the paper's P plan, and the
    K rollouts it tracks), other sources whole, and the oracle labelled as a diagnostic."""
    out = []
    for src, frame in inp.synthetic.items():
        rule = " skill-matched (psp extra)" if Q.main_selection(frame) == "skill" else ""
        if "n_ref" in frame.columns:
            for n in sorted(pd.to_numeric(frame["n_ref"], errors="coerce").dropna().unique()):
                g = Q.variant_rows(frame, n_ref=n)
                if len(g):
                    out.append((f"Robo-Saber {src} N_ref={n:g}{rule}", g))
        else:
            g = Q.main_rows(frame)
            if len(g):
                out.append((f"Robo-Saber {src}", g))
        out.extend(_elite_groups(inp, src, frame))
        experts = Q.variant_rows(frame, exemplars="expert", n_ref=None, n_traj=None)
        if len(experts):
            out.append((f"Robo-Saber {src} experts", experts))
    if inp.oracle is not None:
        out.append(("oracle (diagnostic)", inp.oracle))
    return out


def describe(
    inp: ReportInputs,
    n_boot: int = 500,
    seed: int = 0,
    band: tuple[float, float] | None = None,
    calibration_boot: int = Q.CALIBRATION_BOOT,
) -> Stats:
    """All numbers the report shows, from whatever the inputs hold."""
    if inp.predictions is not None and len(inp.predictions):
        st = describe_predictions(inp.predictions, inp.maps, n_boot=n_boot, seed=seed, band=band)
    else:
        st = Stats()
    if inp.human is not None:
        st.score_groups["humans"] = inp.human["score"].to_numpy(float)
    for name, g in _variant_frames(inp):
        st.score_groups[name] = g["score"].to_numpy(float)
    counts = []
    if inp.human is not None:
        counts.append(_count("human scores", inp.human))
    for name, g in inp.synthetic.items():
        counts.append(_count(f"synthetic {name}", g))
    if inp.oracle is not None:
        counts.append(_count("oracle (diagnostic)", inp.oracle))
    st.data_counts = pd.DataFrame(counts) if counts else None
    if inp.metrics and isinstance(inp.metrics.get("configs"), dict):
        rows = [
            {"config": k, **{kk: vv for kk, vv in v.items() if isinstance(vv, (int, float, str))}}
            for k, v in inp.metrics["configs"].items()
            if isinstance(v, dict)
        ]
        st.fit_metrics = pd.DataFrame(rows) if rows else None
    st.questions = answer_all(inp, st if st.summary is not None else None, n_boot=calibration_boot, seed=seed)
    st.leaderboard = describe_leaderboard(inp)
    return st


def _count(name: str, frame: pd.DataFrame) -> dict:
    s = frame["score"].astype(float)
    return {
        "table": name,
        "rows": len(frame),
        "players": frame["player_id"].nunique(),
        "maps": frame["map_id"].nunique(),
        "score_mean": s.mean(),
        "score_sd": s.std(),
        "score_min": s.min(),
        "score_median": s.median(),
        "score_max": s.max(),
    }
