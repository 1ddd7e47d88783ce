"""The paper's four questions, answered from a workspace's tables (numbers only; figures live in ``structure``).

* **Q1** Does elite Robo-Saber play like a strong human? Its percentile among the human scores on the same map.
  The paper's protocol (psp.elite, ``psp generate --elite paper``; rows ``exemplars == "elite"`` of the split's
  held-out players) is the headline: the top 5 % of held-out players (by R score), one fixed exemplar set each,
  on the most-played maps of each level, per N_ref 0, 1, 5 and level — the median percentile, the Wilcoxon
  signed-rank of percentile − 50 and N_ref 5 against 0 paired on (player, map). psp's extra (``--elite``: an
  elite *training* player's exemplars, one row per N map) stands beside it under its old keys.
* **Q2** Does choosing among candidates help? Best of N_traj against argmax (the network's most likely chunk):
  the paper's protocol on Q1's maps and exemplars per N_ref, and the N pairs with own exemplars (N_ref 5, N_traj
  1, 4, 16, 32) under the old keys; paired Wilcoxon signed-rank against argmax with the matched-pairs
  rank-biserial effect.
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

import json
import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from generator.io import json_safe
from generator.rollout.selection import prediction_selection
from psp.workspace import Workspace
from reports import metrics as M
from reports import stats as S

PAIR = ["player_id", "map_id"]
# The main rows of K.csv; "selection": None stands for the table's prediction selection (skill-matched where
# it has such rows, else best: generator.rollout.selection, the rule psp fit follows).
MAIN = {"n_ref": 5, "n_traj": 32, "selection": None, "exemplars": "own"}
N_TRAJ = (1, 4, 16, 32)
N_REFS = (0, 1, 5)
ORACLE = "oracle"
DIAGNOSTIC_TAGS = (ORACLE, "shortcut")  # psp.sources registers both as diagnostics
Q4_MODELS = ("fm:K", "fm:none", "player_sim:K", "biases", "mean", "fm:oracle", "player_sim:oracle")
CALIBRATION_BOOT = 2000
# the paper's Q1/Q2 protocol rows (psp.elite): elite held-out players, fixed exemplars, most-played maps a level
Q1_PAPER_COMMAND = "psp generate --workspace WS --synthetic K --grid N --selection best --elite paper --no-trajectories"
Q1_EXTRA_COMMAND = "psp generate --workspace WS --synthetic K --grid N --elite"
SCHEMA = 1


DIFF_ORDER = ("Easy", "Normal", "Hard", "Expert", "ExpertPlus")


def order_difficulty(values) -> list:
    """Distinct difficulties in the game's order (unknown names after, alphabetically)."""
    vals = list(dict.fromkeys(values))
    return sorted(vals, key=lambda v: (DIFF_ORDER.index(v) if v in DIFF_ORDER else len(DIFF_ORDER), str(v)))


def is_diagnostic(name: str) -> bool:
    """Oracle and shortcut sources and models are diagnostics (the world's upper bound; Q3's baseline that reads
    the player's skill quantile off the agent panel), never results."""
    return any(tag in str(name) for tag in DIAGNOSTIC_TAGS)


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


def paper_record(inp) -> dict | None:
    """The paper protocol's record in the workspace's synthetic/K.json (``q1_paper``: its elite players, maps and
    exemplars, written by ``psp generate --elite paper``), or None when there is none."""
    root = getattr(inp, "workspace", None)
    path = Workspace.at(root).synthetic_meta("K") if root is not None else None
    if path is None or not path.exists():
        return None
    try:
        rec = json.loads(path.read_text()).get("q1_paper")
    except (OSError, json.JSONDecodeError, AttributeError):
        return None
    return rec if isinstance(rec, dict) else None


def paper_mask(k: pd.DataFrame, split, record: dict | None) -> np.ndarray:
    """Which K rows are the paper's Q1/Q2 protocol (psp.elite): the elite rows of the players its ``record``
    names, held-out players of the split. psp's extra ``--elite`` rows are training players', never these."""
    if record is None or "exemplars" not in k.columns:
        return np.zeros(len(k), dtype=bool)
    players = {str(p) for p in record.get("players", [])}
    if split is not None:
        players &= {str(p) for p in split.holdout_players}
    elite = k["exemplars"].astype(str).str.strip().str.lower() == "elite"
    return (elite & k["player_id"].astype(str).isin(players)).to_numpy()


def _difficulty(frame: pd.DataFrame, maps: pd.DataFrame | None) -> pd.Series:
    """Each row's map difficulty from the map table (``unknown`` where the table or the map is missing)."""
    if maps is not None and "difficulty" in maps.columns:
        table = maps.drop_duplicates("map_id")
        diff = pd.Series(table["difficulty"].astype(str).to_numpy(), index=table["map_id"].astype(str))
        return frame["map_id"].astype(str).map(diff).fillna("unknown")
    return pd.Series("unknown", index=frame.index)


def q1_elite(inp) -> Answer:
    """Q1: the paper's protocol (held-out elite players, fixed exemplars, the most-played maps of each level,
    N_ref 0, 1, 5) first where K holds its rows; psp's extra (an elite training player per N map) beside it."""
    a = Answer("q1", "Elite Robo-Saber's percentile among the human scores on the same map")
    k = inp.synthetic.get("K")
    if k is None:
        a.notes.append("Omitted: no Robo-Saber K scores (synthetic/K.csv).")
        a.notes.append(f"Paper protocol not run: {Q1_PAPER_COMMAND}")
        return a
    record = paper_record(inp)
    mask = paper_mask(k, getattr(inp, "split", None), record)
    _q1_extra(a, k[~mask], inp, paper=bool(mask.any()))
    extra_headline, a.headline = a.headline, ""
    _q1_paper(a, k[mask], inp, record)
    a.headline = " ".join(h for h in (a.headline, extra_headline) if h)
    return a


def _q1_extra(a: Answer, k: pd.DataFrame, inp, paper: bool = False) -> None:
    """psp's extra Q1 into ``a``: one elite row per N map (an elite *training* player's exemplars, drawn per
    job), its percentile per map and by difficulty (keys ``n_maps``, ``median_percentile``, ``by_difficulty``,
    ``per_map``); labelled as psp's extra when the paper's rows stand beside it (``paper``)."""
    elite = elite_rows(k)
    if not len(elite):
        a.notes.append(
            f"psp extra (an elite training player per N map) not run: {Q1_EXTRA_COMMAND}"
            if paper
            else "Omitted: synthetic/K.csv has no elite rows (exemplars = elite)."
        )
        return
    if inp.human is None:
        a.notes.append("Omitted: no human scores to rank the elite agent against.")
        return
    per_map = elite.groupby("map_id", as_index=False).agg(
        elite_player=("player_id", lambda s: ",".join(sorted(set(map(str, s))))), score=("score", "mean")
    )
    per_map["percentile"] = M.percentile_vs_humans(per_map, inp.human).to_numpy()
    hum = inp.human.groupby("map_id")["score"].agg(["size", "median"])
    per_map["n_humans"] = per_map["map_id"].map(hum["size"]).fillna(0).astype(int)
    per_map["human_median"] = per_map["map_id"].map(hum["median"])
    per_map["difficulty"] = _difficulty(per_map, inp.maps).astype(str)
    if inp.maps is None or "difficulty" not in inp.maps.columns:
        a.notes.append("No map table with difficulty: the by-difficulty breakdown has one group, 'unknown'.")
    missing = int(per_map["percentile"].isna().sum())
    if missing:
        a.notes.append(f"{missing} elite map(s) have no human score and are left out.")
    per_map = per_map.dropna(subset=["percentile"])
    if not len(per_map):
        a.notes.append("Omitted: no elite map has human scores.")
        return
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
        ("psp extra (an elite training player per N map): " if paper else "Q1: ")
        + f"elite Robo-Saber's median percentile among humans on the same map is {med:.0f} "
        f"({len(per_map)} maps; by difficulty: "
        + ", ".join(f"{r.difficulty} {r.median_percentile:.0f}" for r in by.itertuples())
        + ")."
    )


def paper_percentiles(rows: pd.DataFrame, human: pd.DataFrame, maps: pd.DataFrame | None) -> pd.DataFrame:
    """One percentile per rollout of the paper's protocol: each (elite player, map, N_ref) at best of the
    largest N_traj (the pair's rows over seeds averaged), ranked among the human scores of its map (mid-rank);
    columns player_id, map_id, n_ref, difficulty, score, percentile (NaN: no human on the map)."""
    best = variant_rows(rows, exemplars="elite", selection="best", n_ref=None, n_traj=None)
    if not len(best):
        return pd.DataFrame(columns=["player_id", "map_id", "n_ref", "difficulty", "score", "percentile"])
    if "n_traj" in best.columns:
        best = best[pd.to_numeric(best["n_traj"]) == pd.to_numeric(best["n_traj"]).max()]
    g = best.groupby(["player_id", "map_id", "n_ref"], as_index=False)["score"].mean()
    g["n_ref"] = pd.to_numeric(g["n_ref"]).astype(int)
    g["difficulty"] = _difficulty(g, maps).astype(str)
    g["percentile"] = M.percentile_vs_humans(g, human).to_numpy()
    return g[["player_id", "map_id", "n_ref", "difficulty", "score", "percentile"]]


def _levels(frame: pd.DataFrame) -> list:
    return [*order_difficulty(frame["difficulty"]), "all"]


def paper_by_level(frame: pd.DataFrame) -> pd.DataFrame:
    """Per N_ref and level (and ``all``): rollouts, maps, players, the median percentile with its quartiles, the
    share above the median human, and the two-sided Wilcoxon signed-rank of percentile − 50 (effect > 0: above
    the median human; p_adj: Benjamini–Hochberg over the table)."""
    out = []
    for n in sorted(frame["n_ref"].unique()):
        for lv in _levels(frame):
            g = frame[(frame["n_ref"] == n) & ((frame["difficulty"] == lv) | (lv == "all"))]
            if not len(g):
                continue
            p = g["percentile"]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", M.DegenerateWarning)
                t = S.wilcoxon_signed_rank(p.to_numpy(float) - 50.0)
            out.append(
                {
                    "n_ref": int(n),
                    "difficulty": lv,
                    "rollouts": int(len(g)),
                    "maps": int(g["map_id"].nunique()),
                    "players": int(g["player_id"].nunique()),
                    "median_percentile": float(p.median()),
                    "q25": float(p.quantile(0.25)),
                    "q75": float(p.quantile(0.75)),
                    "share_above_median_human": float((p > 50).mean()),
                    "W": t.statistic,
                    "p": t.p,
                    "effect_rb": t.effect,
                    "n_tested": t.n,
                }
            )
    return S.with_p_adj(pd.DataFrame(out))


def paper_nref_test(frame: pd.DataFrame, hi: int = 5, lo: int = 0) -> pd.DataFrame:
    """Per level (and ``all``): N_ref ``hi`` against ``lo`` on the same (elite player, map) — medians, the mean
    percentile difference, the two-sided Wilcoxon signed-rank (effect > 0: more exemplars rank higher; p_adj:
    BH over levels)."""
    wide = frame.pivot_table(index=["player_id", "map_id", "difficulty"], columns="n_ref", values="percentile")
    if hi not in wide.columns or lo not in wide.columns:
        return pd.DataFrame()
    wide = wide[[lo, hi]].dropna().reset_index()
    out = []
    for lv in _levels(wide):
        g = wide if lv == "all" else wide[wide["difficulty"] == lv]
        if not len(g):
            continue
        d = (g[hi] - g[lo]).to_numpy(float)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.DegenerateWarning)
            t = S.wilcoxon_signed_rank(d)
        out.append(
            {
                "difficulty": lv,
                "pairs": int(len(g)),
                f"median_nref{lo}": float(g[lo].median()),
                f"median_nref{hi}": float(g[hi].median()),
                "diff": float(d.mean()),
                "W": t.statistic,
                "p": t.p,
                "effect_rb": t.effect,
                "n_tested": t.n,
            }
        )
    tbl = pd.DataFrame(out)
    S.with_p_adj(tbl)
    return tbl


def _q1_paper(a: Answer, rows: pd.DataFrame, inp, record: dict | None = None) -> None:
    """The paper's Q1 into ``a`` (keys ``paper``, ``paper_by_level``, ``paper_nref5_vs_nref0``,
    ``paper_per_map``; the headline), or a ``not run`` note when K holds none of its rows; ``record``: K.json's
    ``q1_paper`` (its exemplar counts and map rule go into the notes)."""
    if not len(rows):
        a.notes.append(f"Paper protocol not run: {Q1_PAPER_COMMAND}")
        return
    if record:
        ex = [len(v) for v in (record.get("exemplars") or {}).values()]
        a.notes.append(
            f"Paper protocol: {len(record.get('players', []))} of the {len(record.get('elite', []))} elite held-out "
            f"players (top {100 * float(record.get('share', 0.05)):.0f} % by R score) play; exemplars per player "
            f"{min(ex, default=0)}–{max(ex, default=0)}; maps: {record.get('maps_rule', '?')}."
        )
    if inp.human is None:
        a.notes.append("Paper protocol: no human scores to rank its rollouts against.")
        return
    frame = paper_percentiles(rows, inp.human, inp.maps)
    if frame["percentile"].isna().any():
        a.notes.append(f"Paper protocol: {int(frame['percentile'].isna().sum())} rollouts on maps without humans.")
    frame = frame.dropna(subset=["percentile"])
    if not len(frame):
        a.notes.append("Paper protocol: no best-of-N_traj rollout on a map with human scores.")
        return
    by, test = paper_by_level(frame), paper_nref_test(frame)
    per_map = frame.groupby(["map_id", "difficulty", "n_ref"], as_index=False).agg(
        players=("player_id", "nunique"), score=("score", "mean"), percentile=("percentile", "median")
    )
    hum = inp.human.groupby(inp.human["map_id"].astype(str))["score"].agg(["size", "median"])
    per_map["n_humans"] = per_map["map_id"].astype(str).map(hum["size"]).fillna(0).astype(int)
    per_map["human_median"] = per_map["map_id"].astype(str).map(hum["median"])
    a.tables.update(paper_by_level=by, paper_nref5_vs_nref0=test, paper_per_map=per_map)
    overall = by[by["difficulty"] == "all"].set_index("n_ref")
    a.numbers["paper"] = {
        "players": int(frame["player_id"].nunique()),
        "maps": int(frame["map_id"].nunique()),
        "median_percentile": {f"N_ref {n}": float(r["median_percentile"]) for n, r in overall.iterrows()},
        "p_vs_median_human": {f"N_ref {n}": float(r["p"]) for n, r in overall.iterrows()},
    }
    a.plot["paper_percentiles"] = frame.assign(variant=[f"N_ref {n}" for n in frame["n_ref"]])
    a.headline = _q1_paper_headline(by, test, a.numbers["paper"])


def _q1_paper_headline(by: pd.DataFrame, test: pd.DataFrame, nums: dict) -> str:
    top = int(by["n_ref"].max())
    allrows = by[by["difficulty"] == "all"].set_index("n_ref")
    levels = by[(by["n_ref"] == top) & (by["difficulty"] != "all")]
    text = (
        f"Q1 (paper protocol: {nums['players']} elite held-out player(s), one exemplar set each, on the "
        f"{nums['maps']} most-played maps, {len(levels)} level(s)): elite Robo-Saber's median percentile among "
        "humans is "
        + ", ".join(f"{allrows.loc[n, 'median_percentile']:.0f} at N_ref {n}" for n in allrows.index)
        + f" (Wilcoxon against 50 at N_ref {top}: p = {_fmt(allrows.loc[top, 'p'], '.2g')}; by level at N_ref "
        f"{top}: " + ", ".join(f"{r.difficulty} {r.median_percentile:.0f}" for r in levels.itertuples()) + ")"
    )
    if len(test):
        t = test[test["difficulty"] == "all"].iloc[0]
        text += (
            f"; N_ref 5 − N_ref 0: {_fmt(t['diff'], '+.1f')} percentile points on {int(t['pairs'])} "
            f"(player, map) pairs (Wilcoxon p = {_fmt(t['p'], '.2g')})"
        )
    return text + "."


# --------------------------------------------------------------------------- Q2


def q2_selection(inp) -> Answer:
    """Q2: best of N_traj against argmax — the paper's protocol (its elite players' fixed exemplars on its maps,
    per N_ref) first where K holds its rows, and the own-exemplar N pairs (N_traj 1, 4, 16, 32) beside it."""
    a = Answer("q2", "Mean TorchSaber score by number of candidates (best kept) against argmax, same pairs")
    k = inp.synthetic.get("K")
    if k is None:
        a.notes.append("Omitted: no Robo-Saber K scores (synthetic/K.csv).")
        a.notes.append(f"Paper protocol not run: {Q1_PAPER_COMMAND}")
        return a
    _q2_own(a, k, inp)
    own_headline, a.headline = a.headline, ""
    _q2_paper(a, k[paper_mask(k, getattr(inp, "split", None), paper_record(inp))])
    if a.headline:  # the paper's first; the own-exemplar N pairs' beside it
        own_headline = own_headline.replace("Q2: ", "Own exemplars on N (N_ref 5): ", 1)
    a.headline = " ".join(h for h in (a.headline, own_headline) if h)
    return a


def _q2_own(a: Answer, k: pd.DataFrame, inp) -> None:
    """Q2 on the N pairs with their own exemplars (N_ref 5): keys ``n_pairs``, ``variants``,
    ``best32_vs_argmax`` of ``a``."""
    variants = [(f"best of {n}", "best", n, variant_rows(k, n_traj=n, selection="best")) for n in N_TRAJ]
    variants.append(("argmax", "argmax", 1, variant_rows(k, selection="argmax", n_traj=None)))
    present = [(lab, sel, n, per_pair(g)) for lab, sel, n, g in variants if len(g)]
    if len(present) < 2:
        a.notes.append(
            "Omitted: synthetic/K.csv has no selection variants (N_traj 1/4/16 or argmax rows "
            "with N_ref 5, own exemplars)."
        )
        return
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
        return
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
    S.with_p_adj(tbl)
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


def paper_selection(rows: pd.DataFrame) -> pd.DataFrame:
    """Per N_ref of the paper's protocol rows: best of the largest N_traj against argmax on the same (elite player,
    map) — means, the paired mean difference, the two-sided Wilcoxon signed-rank with the rank-biserial effect
    (> 0: best of N higher; p_adj: BH over the N_ref values)."""
    best = variant_rows(rows, exemplars="elite", selection="best", n_ref=None, n_traj=None)
    arg = variant_rows(rows, exemplars="elite", selection="argmax", n_ref=None, n_traj=None)
    if not len(best) or not len(arg):
        return pd.DataFrame()
    top = int(pd.to_numeric(best["n_traj"]).max()) if "n_traj" in best.columns else MAIN["n_traj"]
    best = best[pd.to_numeric(best["n_traj"]) == top] if "n_traj" in best.columns else best
    out = []
    for n in sorted(set(pd.to_numeric(best["n_ref"]).astype(int)) & set(pd.to_numeric(arg["n_ref"]).astype(int))):
        b = per_pair(best[pd.to_numeric(best["n_ref"]) == n], "best")
        g = b.merge(per_pair(arg[pd.to_numeric(arg["n_ref"]) == n], "argmax"), on=PAIR)
        d = (g["best"] - g["argmax"]).to_numpy(float)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.DegenerateWarning)
            t = S.wilcoxon_signed_rank(d)
        out.append(
            {
                "n_ref": n,
                "variant": f"best of {top}",
                "pairs": int(len(g)),
                "mean_best": float(g["best"].mean()) if len(g) else math.nan,
                "mean_argmax": float(g["argmax"].mean()) if len(g) else math.nan,
                "diff_vs_argmax": float(d.mean()) if d.size else math.nan,
                "W": t.statistic,
                "p": t.p,
                "effect_rb": t.effect,
                "n_tested": t.n,
            }
        )
    return S.with_p_adj(pd.DataFrame(out))


def _q2_paper(a: Answer, rows: pd.DataFrame) -> None:
    """The paper's Q2 into ``a`` (keys ``paper``, ``paper_variants``; the headline), or a ``not run`` note."""
    tbl = paper_selection(rows) if len(rows) else pd.DataFrame()
    if not len(tbl):
        what = "not run" if not len(rows) else "has no best-of-N and argmax rows on the same pairs; run"
        a.notes.append(
            f"Paper protocol (the elite held-out players' exemplars on the Q1 maps) {what}: {Q1_PAPER_COMMAND}"
        )
        return
    a.tables["paper_variants"] = tbl
    m = tbl.iloc[-1]  # the largest N_ref (the paper's 5)
    a.numbers["paper"] = {
        "n_ref": int(m["n_ref"]),
        "pairs": int(m["pairs"]),
        "mean_best": m["mean_best"],
        "mean_argmax": m["mean_argmax"],
        "diff": m["diff_vs_argmax"],
        "p": m["p"],
        "effect_rb": m["effect_rb"],
    }
    a.plot["paper_selection"] = tbl
    a.headline = (
        f"Q2 (paper protocol: elite held-out players' fixed exemplars on the Q1 maps, N_ref {int(m['n_ref'])}): "
        f"{m['variant']} scores {_fmt(m['mean_best'])} against argmax's {_fmt(m['mean_argmax'])} on the same "
        f"{int(m['pairs'])} (player, map) pairs (difference {_fmt(m['diff_vs_argmax'], '+.3f')}, Wilcoxon p = "
        f"{_fmt(m['p'], '.2g')}, rank-biserial {_fmt(m['effect_rb'], '+.2f')})."
    )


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
    S.with_p_adj(tbl)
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
