"""A report for one player: predicted scores on unplayed maps with uncertainty, the recommended band,
and how their Robo-Saber agent's scores compare with their real ones.

Predictions come from ``psp.recommend.recommend`` when it can rank maps for the player; otherwise
the fit run's held-out predictions for this player are shown (maps the model did not see in training),
with the spread over seeds as the uncertainty, and the report says so.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pandas as pd

import psp.recommend
from generator.errors import PspError, WorkspaceError
from generator.rollout.selection import selection_words
from reports import questions as Q
from reports.describe import Stats, describe_predictions
from reports.figures import density
from reports.figures.style import PALETTE, SCORE_UNIT, ensure_ax, styled
from reports.inputs import ReportInputs
from reports.structure import provenance
from reports.tree import FigureBlock, Note, Paragraph, Report, Section, Table


def _call_recommend(inp: ReportInputs, player_id: str, top: int, band):
    """Call psp.recommend.recommend with whatever of (model/dir, player, top, band) it accepts."""
    fn = getattr(psp.recommend, "recommend", None)
    if fn is None:
        return None, "psp.recommend has no recommend() function"
    params = inspect.signature(fn).parameters
    kwargs = {}
    for name in ("top", "k", "n"):
        if name in params:
            kwargs[name] = None if band is not None else top  # with a band, rank by p_band below
            break
    if "band" in params and band is not None:
        kwargs["band"] = band
    first = next(iter(params))
    source = (
        inp.workspace
        if first in ("workspace", "ws")
        else (inp.run_dir / "recommender" if (inp.run_dir / "recommender").is_dir() else inp.run_dir)
    )
    try:
        out = fn(source, player_id, **kwargs)
    except PspError as exc:
        return None, f"psp.recommend could not rank maps: {exc.message()}"
    if not isinstance(out, pd.DataFrame) or "map_id" not in out or "y_pred" not in out:
        return None, "psp.recommend returned no (map_id, y_pred) table"
    if band is not None and "p_band" in out and out["p_band"].notna().any():
        out = out.sort_values(["p_band", "y_pred"], ascending=False, kind="stable")
    return out.head(top).reset_index(drop=True), None


@styled
def _agent_vs_real(frame: pd.DataFrame, ax=None):
    """This player's real score against each Robo-Saber source's score, map by map."""
    ax = ensure_ax(ax, 4.8, 4.2)
    cols = [c for c in frame.columns if c.startswith("Robo-Saber")]
    vals = frame[["human", *cols]].to_numpy(float)
    lo, hi = np.nanmin(vals), np.nanmax(vals)
    pad = 0.03 * (hi - lo or 1)
    for i, c in enumerate(cols):
        ax.scatter(frame["human"], frame[c], s=18, color=PALETTE[i % len(PALETTE)], label=c, alpha=0.8, lw=0)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], ls="--", color="#777777", lw=1, label="y = x")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_aspect("equal")
    ax.set_xlabel(f"real {SCORE_UNIT}")
    ax.set_ylabel(f"Robo-Saber {SCORE_UNIT}")
    ax.legend(loc="upper left")
    return ax.figure


def _fallback_predictions(inp: ReportInputs, player_id: str) -> tuple[pd.DataFrame | None, str]:
    pred = inp.predictions
    if pred is None or not (pred["player_id"] == player_id).any():
        return None, ""
    st = describe_predictions(pred, None, n_boot=50)
    best = st.summary.iloc[0]
    sel = pred[
        (pred["model"] == best["model"])
        & ((pred["embed"] == best["embed"]) | (pred["embed"].isna() & pd.isna(best["embed"])))
    ]
    mine = sel[sel["player_id"] == player_id]
    out = mine.groupby("map_id", as_index=False).agg(
        y_pred=("y_pred", "mean"), y_std=("y_pred", "std"), y_true=("y_true", "mean"), seeds=("seed", "nunique")
    )
    return out.sort_values("y_pred", ascending=False), best["config"]


def player_report(
    inp: ReportInputs, player_id: str, band=None, top: int = 10, recommendations=None, now=None
) -> Report:
    """One player's report: predictions on unplayed maps, their agent against their real play, and how accurate
    psp was for them."""
    _check_known(inp, player_id)
    sections, facts = [], []
    for make in (
        lambda: _predictions_section(inp, player_id, band, top, recommendations),
        lambda: _agent_section(inp, player_id),
        lambda: _accuracy_section(inp, player_id),
    ):
        sec, more = make()
        sections.append(sec)
        facts += more
    seeds = sorted(int(x) for x in inp.predictions["seed"].unique()) if inp.predictions is not None else []
    prov = provenance(inp, Stats(seeds=seeds), now)
    return Report(
        f"psp player report: {player_id}",
        f"workspace {inp.workspace.name}",
        [
            Paragraph(
                f"What psp predicts for {player_id} on maps they have not played, how their "
                "simulated agent compares with their real play, and how accurate psp was for them."
            ),
            *[Paragraph(f) for f in facts],
        ],
        sections,
        prov,
        summary_title="At a glance",
        page_per_section=False,
    )


def _check_known(inp: ReportInputs, player_id: str) -> None:
    """Refuse a player no score table names."""
    known = set()
    for frame in [inp.human, inp.predictions, *inp.synthetic.values()]:
        if frame is not None:
            known |= set(frame["player_id"].astype(str))
    if player_id not in known:
        raise WorkspaceError(
            f"unknown player {player_id!r}",
            field="--player",
            hint=f"players look like {sorted(known)[:3]}" if known else "the workspace has no scores",
        )


def _predictions_section(inp: ReportInputs, player_id: str, band, top: int, recommendations):
    """Predicted scores on unplayed maps: psp.recommend's ranking, else the fit run's held-out predictions."""
    sec = Section("Predicted scores on maps this player has not played", key="predictions")
    recs, why = (recommendations, None) if recommendations is not None else _call_recommend(inp, player_id, top, band)
    if recs is not None:
        facts = _recommend_blocks(sec, recs, band, top)
    else:
        facts = ["No live recommendations (psp.recommend unavailable or no recommender fitted)."]
        _fallback_blocks(sec, inp, player_id, band, top, why)
    if band is not None:
        sec.blocks.append(
            Paragraph(f"Requested band: scores between {band[0]:.3g} and {band[1]:.3g} (fraction of max).")
        )
    return sec, facts


def _recommend_blocks(sec: Section, recs: pd.DataFrame, band, top: int) -> list[str]:
    """psp.recommend's top maps as a table; the top one as a fact."""
    cols = [c for c in ("map_id", "y_pred", "y_std", "p_band") if c in recs.columns]
    extra = [c for c in recs.columns if c not in cols]
    tbl = recs[cols + extra].head(top)
    facts = []
    if len(tbl):
        r0 = tbl.iloc[0]
        facts.append(
            f"Top recommendation: {r0['map_id']}, predicted {r0['y_pred']:.3f}"
            + (f" ± {r0['y_std']:.3f}" if "y_std" in tbl and pd.notna(r0["y_std"]) else "")
            + (f", P(in band) = {r0['p_band']:.2f}" if "p_band" in tbl and pd.notna(r0["p_band"]) else "")
            + "."
        )
    ranked = f" for the band [{band[0]:.3g}, {band[1]:.3g}], ranked by the probability of landing in it" if band else ""
    sec.blocks.append(
        Table(
            f"Top {len(tbl)} maps from psp.recommend{ranked}: predicted score (fraction of max), its uncertainty "
            "(y_std) and the probability of landing in the band (p_band).",
            tbl,
            {"y_pred": ".3f", "y_std": ".3f", "p_band": ".2f"},
            key="recommend",
        )
    )
    return facts


def _fallback_blocks(sec: Section, inp: ReportInputs, player_id: str, band, top: int, why) -> None:
    """The fit run's held-out predictions for the player, saying why live recommendations are missing."""
    fb, cfg = _fallback_predictions(inp, player_id)
    sec.blocks.append(
        Note(f"Live recommendations unavailable ({why}); showing the fit run's held-out predictions instead.")
    )
    if fb is None:
        sec.blocks.append(Note("This player has no held-out predictions in the fit run."))
        return
    if band is not None:
        fb = fb.assign(in_band=(fb["y_pred"] >= band[0]) & (fb["y_pred"] <= band[1]))
    sec.blocks.append(
        Table(
            f"Held-out maps for {player_id}, predicted by {cfg} (best model of the run): "
            "mean prediction over seeds, sd over seeds (uncertainty), and the true score.",
            fb.head(max(top, 20)),
            {"y_pred": ".3f", "y_std": ".3f", "y_true": ".3f"},
            key="heldout",
        )
    )


def main_rule_words(synthetic: dict[str, pd.DataFrame]) -> str:
    """How the main rows of the synthetic tables (the rows ``Q.main_rows`` keeps) chose among candidates, from their
    ``selection`` column: "skill-matched of 32", "best of 32", or one per source where they differ."""
    words = {src: selection_words(Q.main_selection(g), Q.MAIN["n_traj"]) for src, g in synthetic.items() if len(g)}
    if len(set(words.values())) <= 1:
        return next(iter(words.values()), selection_words("best", Q.MAIN["n_traj"]))
    return ", ".join(f"{w} ({src})" for src, w in words.items())


def _agent_vs_real_frame(inp: ReportInputs, player_id: str) -> tuple[pd.DataFrame, list[str]]:
    """Map by map: the player's mean real score beside each synthetic source's main-row mean (maps with both)."""
    real = inp.human[inp.human["player_id"] == player_id].groupby("map_id")["score"].mean().rename("human")
    parts = [real]
    for src, g in inp.synthetic.items():
        mine = Q.main_rows(g[g["player_id"] == player_id])
        parts.append(mine.groupby("map_id")["score"].mean().rename(f"Robo-Saber {src}"))
    both = pd.concat(parts, axis=1).dropna(subset=["human"]).reset_index()
    syn_cols = [c for c in both.columns if c.startswith("Robo-Saber")]
    return both.dropna(subset=syn_cols, how="all"), syn_cols


def _agent_section(inp: ReportInputs, player_id: str):
    """How the player's Robo-Saber agent compares with their real scores, map by map."""
    sec = Section("How does this player's Robo-Saber agent compare with their real scores?", key="agent")
    if inp.human is None or not inp.synthetic:
        sec.blocks.append(Note("Omitted: needs human scores and Robo-Saber synthetic scores."))
        return sec, []
    both, syn_cols = _agent_vs_real_frame(inp, player_id)
    if not len(both):
        sec.blocks.append(Note("No map has both a real and a synthetic score for this player."))
        return sec, []
    diffs = {c: float((both[c] - both["human"]).mean()) for c in syn_cols}
    facts = [
        "Agent − real score: "
        + ", ".join(f"{c.replace('Robo-Saber ', '')} {d:+.3f}" for c, d in diffs.items() if math.isfinite(d))
        + f" (mean over {len(both)} maps)."
    ]
    sec.blocks.append(
        Paragraph(
            "Mean agent − real score: "
            + "; ".join(f"{c}: {d:+.3f}" for c, d in diffs.items() if math.isfinite(d))
            + f" over {len(both)} maps."
        )
    )
    sec.blocks.append(
        FigureBlock(
            f"{player_id}: real score against the agent's score on the same maps "
            f"(dashed: y = x; Robo-Saber's main rows: own exemplars, N_ref 5, "
            f"{main_rule_words({src: g[g['player_id'] == player_id] for src, g in inp.synthetic.items()})} "
            "candidates).",
            _agent_vs_real(both),
            key="agent_vs_real",
        )
    )
    sec.blocks.append(Table("Map by map.", both, {c: ".3f" for c in ["human", *syn_cols]}, key="agent_table"))
    return sec, facts


def _accuracy_section(inp: ReportInputs, player_id: str):
    """Held-out accuracy of the fit run's models for this player only."""
    sec = Section("How accurate were the predictions for this player?", key="accuracy")
    if inp.predictions is None or not (inp.predictions["player_id"] == player_id).any():
        sec.blocks.append(Note("Omitted: no fit predictions for this player."))
        return sec, []
    mine = inp.predictions[inp.predictions["player_id"] == player_id]
    st = describe_predictions(mine, None, n_boot=100)
    sec.blocks.append(
        Table(
            "Held-out accuracy for this player only (few pairs: wide uncertainty).",
            st.summary[["config", "mse", "mse_se", "r", "n_pairs", "n_seeds"]],
            {"mse": ".4g", "mse_se": ".2g", "r": ".3f"},
            key="player_accuracy",
        )
    )
    best = st.summary.iloc[0]["config"]
    facts = [
        f"Held-out accuracy for this player: {best} MSE {st.summary.iloc[0]['mse']:.4g} over "
        f"{int(st.summary.iloc[0]['n_pairs'])} maps."
    ]
    t, p = st.density[best]
    sec.blocks.append(
        FigureBlock(
            f"Predicted vs true for {player_id} ({best}).",
            density.density(t, p, title=best, gridsize=15),
            key="player_density",
        )
    )
    return sec, facts
