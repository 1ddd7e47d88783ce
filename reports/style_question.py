"""Q3's second half, style recognition: does a generated trajectory move like its player?

Reads the oracle player classifier's answer (``psp report --style`` writes it: ``psp.style``): a small
Transformer over 15 Hz motion segments with an MLP head over the held-out players, trained on their real
segments on maps not held out, then asked who plays their real plays on the held-out maps and the K rollouts
generated for them there with N_ref 0, 1, 5. Per set: top-k accuracy, k = 1…10, per segment and per trajectory
(the mean log-probability over its segments), against chance (k / players). Tests, per trajectory (segments of
one trajectory are not independent): a one-sided binomial test of the top-k hits against chance, and Fisher's
exact test of N_ref 5 against N_ref 0 at the same selection rule (k = 1 and 5).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats as _st

from reports.questions import Answer, _fmt

STYLE_COMMAND = "psp report --workspace WS --style"
TEST_K = (1, 5)


def _acc(d: dict | None, k: int) -> float:
    if not d:
        return math.nan
    v = d.get(str(k), d.get(k))
    return float(v) if v is not None else math.nan


def _rows(doc: dict) -> pd.DataFrame:
    chance = doc.get("chance", {})
    out = []
    for s in doc.get("sets", []):
        n_traj = int(s.get("trajectories", 0))
        for k in range(1, 11):
            acc_t = _acc(s.get("topk_trajectory"), k)
            row = {
                "set": s["set"],
                "kind": s.get("kind", ""),
                "n_ref": s.get("n_ref"),
                "selection": s.get("selection"),
                "k": k,
                "segments": int(s.get("segments", 0)),
                "trajectories": n_traj,
                "acc_segment": _acc(s.get("topk"), k),
                "acc_trajectory": acc_t,
                "chance": _acc(chance, k),
                "p_vs_chance": math.nan,
            }
            if n_traj and math.isfinite(acc_t) and 0 < row["chance"] < 1:
                hits = int(round(acc_t * n_traj))
                row["p_vs_chance"] = float(_st.binomtest(hits, n_traj, row["chance"], alternative="greater").pvalue)
            out.append(row)
    return pd.DataFrame(out)


def _nref_tests(tbl: pd.DataFrame) -> pd.DataFrame:
    rows = []
    gen = tbl[tbl["kind"] == "generated"]
    for sel, g in gen.groupby("selection", dropna=False):
        for k in TEST_K:
            a, b = g[(g["n_ref"] == 5) & (g["k"] == k)], g[(g["n_ref"] == 0) & (g["k"] == k)]
            if not (len(a) and len(b)):
                continue
            a, b = a.iloc[0], b.iloc[0]
            ha = int(round(a["acc_trajectory"] * a["trajectories"]))
            hb = int(round(b["acc_trajectory"] * b["trajectories"]))
            table = [[ha, int(a["trajectories"]) - ha], [hb, int(b["trajectories"]) - hb]]
            odds, p = _st.fisher_exact(table, alternative="greater")
            rows.append(
                {
                    "selection": sel,
                    "k": k,
                    "acc_nref5": a["acc_trajectory"],
                    "acc_nref0": b["acc_trajectory"],
                    "trajectories_5": int(a["trajectories"]),
                    "trajectories_0": int(b["trajectories"]),
                    "odds_ratio": float(odds),
                    "p_one_sided": float(p),
                }
            )
    return pd.DataFrame(rows)


def q3_style(inp) -> Answer:
    a = Answer(
        "q3_style", "Style recognition: top-k accuracy of the oracle player classifier on real and generated segments"
    )
    doc = getattr(inp, "style", None)
    if not doc:
        a.notes.append(f"not run: {STYLE_COMMAND} (needs the trained player model and K runs with trajectories)")
        return a
    tbl = _rows(doc)
    if not len(tbl):
        a.notes.append("The style recognition file holds no evaluated set.")
        return a
    tests = _nref_tests(tbl)
    a.tables = {"topk": tbl, **({"nref_tests": tests} if len(tests) else {})}
    a.plot = {"topk": tbl}
    a.numbers = {
        "players": int(doc.get("players", 0)),
        "train_segments": int(doc.get("train_segments", 0)),
        "config": doc.get("config", {}),
    }
    top = tbl[tbl["k"] == 5].set_index("set")
    words = ", ".join(f"{s} {_fmt(r['acc_trajectory'], '.2f')}" for s, r in top.iterrows() if r["kind"] != "train")
    a.headline = (
        f"Q3 style: the oracle classifier over {a.numbers['players']} held-out players names the player "
        f"among its top 5 (chance {_fmt(top['chance'].iloc[0], '.2f')}) per trajectory: {words}."
    )
    return a


TRACES_COMMAND = "psp report --workspace WS --traces"
WHO = ("elite", "novice")


def q3_traces(inp) -> Answer:
    """Qualitative: an elite and a novice player's rollouts on one held-out map beside their real plays (hand
    heights and speeds over time); numbers: each trace's mean and 95th-percentile hand speed and hand travel."""
    a = Answer(
        "q3_traces",
        "An elite and a novice player's exemplars on one held-out map: hand paths and swing speed, generated and real",
    )
    tr = getattr(inp, "traces", None)
    if not tr:
        a.notes.append(f"not run: {TRACES_COMMAND} (needs K runs with trajectories)")
        return a
    rows = []
    for who in WHO:
        for kind in ("generated", "real", "tracked"):
            key = f"{who}_{kind}"
            if f"{key}_speed" not in tr:
                continue
            speed, pos = np.asarray(tr[f"{key}_speed"], float), np.asarray(tr[f"{key}_pos"], float)
            travel = np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum(0)
            rows.append(
                {
                    "player": who,
                    "player_id": str(tr[who]),
                    "kind": kind,
                    "seconds": len(speed) / 60.0,
                    "mean_speed": float(np.nanmean(speed)),
                    "p95_speed": float(np.nanpercentile(speed, 95)),
                    "travel_m": float(np.nansum(travel)),
                }
            )
    if not rows:
        a.notes.append("The traces file holds no trace.")
        return a
    a.tables = {"traces": pd.DataFrame(rows)}
    a.plot = {"traces": tr}
    skill = np.asarray(tr.get("skill", [np.nan, np.nan]), float)
    a.numbers = {
        "map_id": str(tr["map_id"]),
        "elite": str(tr["elite"]),
        "novice": str(tr["novice"]),
        "skill": {"elite": float(skill[0]), "novice": float(skill[1])},
    }
    t = a.tables["traces"].set_index(["player", "kind"])["mean_speed"]
    a.headline = (
        f"Q3 traces on {a.numbers['map_id']}: mean hand speed "
        + ", ".join(f"{w} {k} {v:.2f} m/s" for (w, k), v in t.items())
        + "."
    )
    return a
