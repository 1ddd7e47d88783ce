"""Score tables: load and validate ``player_id, map_id, score, source`` rows (CSV or Parquet).

A :class:`ScoreTable` is the one validated form of score rows that the rest of ``psp`` accepts. Validation
errors are :class:`~generator.errors.TableError` values naming the file, the column and the first bad row
(1-based data-row number plus the line in a CSV file), so a user can fix their own table. Repeated attempts
of the same (player, map, source) are averaged with a warning, as the paper averages repeated attempts.

Synthetic tables (``WS/synthetic/<source>.csv``) may hold several generator variants side by side (columns
``n_ref, n_traj, selection, exemplars``). :func:`select_synthetic` is the one rule for which of them are the
source's prediction rows; :func:`load_synthetic` selects first and validates after, so variants are never
averaged together.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from generator.errors import TableError
from generator.rollout.selection import prediction_selection

REQUIRED = ("player_id", "map_id", "score", "source")
HUMAN = "human"
SOURCES = (HUMAN, "K", "P")  # human play, Robo-Saber kinematic (K), Robo-Saber physics-tracked (P)
ORACLE = "oracle"  # diagnostic: the world's own motion model replaying the true player (an upper bound)
DIAGNOSTIC_SOURCES = (ORACLE,)  # synthetic sources that are never a prediction; not allowed in human tables
SYNTHETIC_SOURCES = ("K", "P", ORACLE)  # what WS/synthetic/<source>.csv may hold
DEFAULT_N_REF = 5  # style exemplars of the rows that count as K's predictions
KEY = ["player_id", "map_id", "source"]


@dataclass(frozen=True)
class ScoreTable:
    """Validated score rows: one row per (player, map, source); ``score`` in [0, 1]; IDs are strings.

    ``frame`` holds the required columns first, then any extra columns (e.g. ``difficulty``) as read.
    """

    frame: pd.DataFrame
    file: str | None = None

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def players(self) -> np.ndarray:
        return np.sort(self.frame["player_id"].unique())

    @property
    def maps(self) -> np.ndarray:
        return np.sort(self.frame["map_id"].unique())

    @property
    def sources(self) -> list[str]:
        return sorted(self.frame["source"].unique())

    def only(self, *sources: str) -> "ScoreTable":
        """The rows whose source is one of ``sources``."""
        return ScoreTable(self.frame[self.frame["source"].isin(sources)].reset_index(drop=True), self.file)

    @property
    def human(self) -> "ScoreTable":
        return self.only(HUMAN)

    @staticmethod
    def from_frame(frame: pd.DataFrame, file: str | Path | None = None, sources: Iterable[str] = SOURCES,
                   default_source: str | None = None) -> "ScoreTable":
        """Validate a DataFrame (see :func:`validate`) and wrap it."""
        return ScoreTable(validate(frame, file=file, sources=sources, default_source=default_source),
                          None if file is None else str(file))

    @staticmethod
    def concat(tables: Iterable["ScoreTable"]) -> "ScoreTable":
        """Stack tables (already valid); duplicates across tables are averaged like within one."""
        frames = [t.frame for t in tables]
        if not frames:
            return ScoreTable(pd.DataFrame({c: pd.Series(dtype=object if c != "score" else float)
                                            for c in REQUIRED}))
        return ScoreTable(_average_repeats(pd.concat(frames, ignore_index=True), None))


def _where(index: int, file) -> str:
    """Human wording of a row position: data row n (and the CSV line, header being line 1)."""
    text = f"row {index + 1}"
    if file is not None and str(file).lower().endswith(".csv"):
        text += f" (line {index + 2})"
    return text


def validate(frame: pd.DataFrame, file: str | Path | None = None, sources: Iterable[str] = SOURCES,
             default_source: str | None = None) -> pd.DataFrame:
    """Check columns, IDs, scores and sources; average repeats; return a clean copy.

    Raises TableError naming the first bad row and its column. ``default_source`` fills a missing ``source``
    column (for a user's own table of human scores); without it a missing column is an error.
    """
    sources = tuple(sources)
    df = frame.copy()
    if "source" not in df.columns and default_source is not None:
        df["source"] = default_source
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise TableError(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
                         f"found {', '.join(map(str, df.columns)) or 'none'}", file=file, field=missing[0],
                         hint="a score table needs the columns player_id,map_id,score,source")
    df = df.reset_index(drop=True)
    for col in ("player_id", "map_id", "source"):
        bad = df[col].isna() | (df[col].astype(str).str.strip() == "")
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise TableError(f"{_where(i, file)}: empty value", file=file, field=col)
        df[col] = df[col].astype(str).str.strip()
    score = pd.to_numeric(df["score"], errors="coerce")
    bad = score.isna() & df["score"].notna()
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise TableError(f"{_where(i, file)}: expected a number, got {df['score'].iloc[i]!r}", file=file,
                         field="score")
    if score.isna().any():
        i = int(np.flatnonzero(score.isna().to_numpy())[0])
        raise TableError(f"{_where(i, file)}: score is NaN/empty", file=file, field="score")
    out_of_range = (score < 0) | (score > 1)
    if out_of_range.any():
        i = int(np.flatnonzero(out_of_range.to_numpy())[0])
        raise TableError(f"{_where(i, file)}: score {float(score.iloc[i])!r} outside [0, 1]", file=file, field="score",
                         hint="scores are fractions of the map's maximum score")
    df["score"] = score.astype(float)
    unknown = ~df["source"].isin(sources)
    if unknown.any():
        i = int(np.flatnonzero(unknown.to_numpy())[0])
        raise TableError(f"{_where(i, file)}: unknown source {df['source'].iloc[i]!r}; allowed: "
                         f"{', '.join(sources)}", file=file, field="source")
    df = df[list(REQUIRED) + [c for c in df.columns if c not in REQUIRED]]
    return _average_repeats(df, file)


def _average_repeats(df: pd.DataFrame, file) -> pd.DataFrame:
    """Average rows sharing (player, map, source); extra numeric columns are averaged, others keep the first."""
    dup = df.duplicated(KEY, keep=False)
    if not dup.any():
        return df.reset_index(drop=True)
    n_groups = int(df[dup].groupby(KEY).ngroups)
    warnings.warn(f"{file or 'score table'}: averaged {int(dup.sum())} repeated rows into {n_groups} "
                  f"(player, map, source) entries", UserWarning, stacklevel=3)
    extra = [c for c in df.columns if c not in REQUIRED]
    agg = {"score": "mean"}
    for c in extra:
        agg[c] = "mean" if pd.api.types.is_numeric_dtype(df[c]) else "first"
    out = df.groupby(KEY, sort=False, as_index=False).agg(agg)
    return out[list(REQUIRED) + extra].reset_index(drop=True)


def read_table(path: Path) -> pd.DataFrame:
    """The raw rows of a CSV or Parquet table (IDs, source and variant flags read as strings), unvalidated."""
    if not path.exists():
        raise TableError("file not found", file=path)
    dtypes = {"player_id": str, "map_id": str, "source": str, "selection": str, "exemplars": str}
    suffix = path.suffix.lower()
    try:
        if suffix in (".parquet", ".pq"):
            try:
                return pd.read_parquet(path)
            except ImportError:
                raise TableError("reading Parquet needs pyarrow", file=path,
                                 hint="pip install pyarrow, or save the table as CSV") from None
        return pd.read_csv(path, dtype=dtypes, keep_default_na=True)
    except TableError:
        raise
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError, ValueError) as exc:
        raise TableError(f"cannot read table: {exc}", file=path) from None


def load_scores(path: str | Path, sources: Iterable[str] = SOURCES,
                default_source: str | None = None) -> ScoreTable:
    """Read a CSV or Parquet score table and validate it (errors name the file, row and column)."""
    path = Path(path)
    return ScoreTable.from_frame(read_table(path), file=path, sources=sources, default_source=default_source)


def _values(values) -> str:
    return ", ".join(str(v) for v in sorted(set(values), key=str)) or "none"


def _variant_column(df: pd.DataFrame, col: str, file, numeric: bool) -> pd.Series:
    """``df[col]`` checked (no empty values; integers where ``numeric``), as int or stripped str."""
    raw = df[col]
    empty = raw.isna() | (raw.astype(str).str.strip() == "")
    if empty.any():
        i = int(np.flatnonzero(empty.to_numpy())[0])
        raise TableError(f"{_where(i, file)}: empty value", file=file, field=col)
    if not numeric:
        return raw.astype(str).str.strip()
    num = pd.to_numeric(raw, errors="coerce")
    bad = num.isna() | (num != np.round(num))
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise TableError(f"{_where(i, file)}: expected a whole number, got {raw.iloc[i]!r}", file=file, field=col)
    return num.astype(np.int64)


def select_synthetic(frame: pd.DataFrame, n_ref: int = DEFAULT_N_REF, file: str | Path | None = None,
                     exemplars: str = "own", selection: str | None = None) -> pd.DataFrame:
    """The rows of a synthetic table that count as its source's predictions (one variant per pair).

    Keeps ``exemplars == exemplars`` (default ``own``: the pairs' own players; ``agent``: the population agents'
    rows, ``expert``: the expert reference players' rows, psp.agents; ``elite`` rows are a diagnostic), ``selection``
    (default: skill-matched rows where the table has them, else best-of-n — ``generator.rollout.grid.
    prediction_selection``; ``argmax`` rows are a diagnostic), ``n_ref == n_ref`` and then the largest ``n_traj``
    present. Each rule applies only where the table has that
    column, so an old table (``player_id, map_id, score, source``) passes through unchanged. Raises TableError
    (naming ``file`` and the field) when a rule leaves no rows of a non-empty table — for ``n_ref`` listing the
    values present — or a variant column holds an empty or malformed value. Call it before :func:`validate`,
    which would otherwise average the variants of a pair together.
    """
    df = frame.reset_index(drop=True)
    if exemplars != "own" and len(df) and "exemplars" not in df.columns:
        raise TableError(f"no rows with exemplars {exemplars!r}: the table has no exemplars column", file=file,
                         field="exemplars", hint="agent rows come with psp generate --agents-per-map, expert "
                                                 "rows with psp generate --experts N")
    if not len(df) or not any(c in df.columns for c in ("exemplars", "selection", "n_ref", "n_traj")):
        return df
    keep = np.ones(len(df), bool)
    for col, want, hint in (("exemplars", exemplars, "'elite' rows are a diagnostic, never a player's prediction; "
                                                     "'agent' rows come with psp generate --agents-per-map, "
                                                     "'expert' rows with psp generate --experts N"),
                            ("selection", selection, "'argmax' rows are a diagnostic; predictions keep the best or "
                                                     "the skill-matched one of n_traj candidates")):
        if col in df.columns:
            vals = _variant_column(df, col, file, numeric=False)
            if want is None:
                want = prediction_selection(vals[keep]) or "best"
            if not (keep & (vals == want).to_numpy()).any():
                raise TableError(f"no rows with {col} {want!r}; values present: {_values(vals[keep])}",
                                 file=file, field=col, hint=hint)
            keep &= (vals == want).to_numpy()
    if "n_ref" in df.columns:
        vals = _variant_column(df, "n_ref", file, numeric=True)
        hit = keep & (vals == int(n_ref)).to_numpy()
        if not hit.any():
            raise TableError(f"no rows with n_ref {int(n_ref)}; n_ref values present: {_values(vals[keep])}",
                             file=file, field="n_ref",
                             hint="choose one of those with --n-ref, or generate rows with that many exemplars")
        keep = hit
    if "n_traj" in df.columns:
        vals = _variant_column(df, "n_traj", file, numeric=True)
        keep &= (vals == int(vals[keep].max())).to_numpy()
    return df[keep].reset_index(drop=True)


def load_synthetic(path: str | Path, source: str, n_ref: int = DEFAULT_N_REF, exemplars: str = "own",
                   selection: str | None = None) -> ScoreTable:
    """Read ``WS/synthetic/<source>.csv``: :func:`select_synthetic` first (``exemplars``: whose rows), then
    validate (every row's source must be ``source``; repeats of the selected variant, e.g. seeds, are averaged)."""
    if source not in SYNTHETIC_SOURCES:
        raise TableError(f"unknown synthetic source {source!r}; expected one of {', '.join(SYNTHETIC_SOURCES)}",
                         file=path, field="source")
    path = Path(path)
    frame = select_synthetic(read_table(path), n_ref=n_ref, file=path, exemplars=exemplars, selection=selection)
    return ScoreTable.from_frame(frame, file=path, sources=(source,))


def synthetic_meta(table: ScoreTable | pd.DataFrame) -> dict:
    """What a selected synthetic table holds: ``{"rows", "n_ref", "n_traj", "selection"}`` (None where it has no
    such column)."""
    frame = table.frame if isinstance(table, ScoreTable) else table
    out = {"rows": int(len(frame))}
    for col in ("n_ref", "n_traj", "selection"):
        vals = sorted({v if col == "selection" else int(v) for v in frame[col].dropna()}) if col in frame.columns else []
        out[col] = vals[0] if len(vals) == 1 else (vals or None)
    return out


def load_map_features(path: str | Path, columns: Iterable[str] | None = None) -> pd.DataFrame:
    """Read optional numeric map features (``map_id`` + numeric columns, e.g. difficulty, n_notes, nps, njs).

    Returns a frame indexed by ``map_id`` with only numeric columns (``columns`` selects; all numeric if None).
    """
    path = Path(path)
    if not path.exists():
        raise TableError("file not found", file=path)
    frame = pd.read_csv(path, dtype={"map_id": str})
    if "map_id" not in frame.columns:
        raise TableError("missing column map_id", file=path, field="map_id")
    frame = frame.drop_duplicates("map_id").set_index("map_id")
    if columns is None:
        columns = [c for c in frame.columns if pd.api.types.is_numeric_dtype(frame[c])]
    columns = list(columns)
    for c in columns:
        if c not in frame.columns:
            raise TableError(f"missing column {c}", file=path, field=c)
        if not pd.api.types.is_numeric_dtype(frame[c]):
            raise TableError("expected a numeric column", file=path, field=c)
    return frame[columns].astype(float)


def planted_tables(n_players: int = 200, n_maps: int = 100, rank: int = 4, density: float = 0.3,
                   noise: float = 0.05, offsets: dict | None = None, synth_noise: float = 0.03,
                   seed: int = 0) -> tuple[ScoreTable, ScoreTable]:
    """A planted problem for tests and benchmarks: known player/map factors + noise.

    truth = 0.6 + b_player + b_map + <u_player, v_map> (clipped to [0, 1]); human = truth + N(0, noise²);
    synthetic source s = truth + offsets[s] + N(0, synth_noise²) on the same pairs. Both tables carry a
    ``truth`` column, so the noise floor of a test set is mean((score − truth)²).
    """
    offsets = {"K": 0.1, "P": -0.05} if offsets is None else offsets
    rng = np.random.default_rng(seed)
    u = rng.normal(0, 0.3, (n_players, rank)) / np.sqrt(rank / 4)
    v = rng.normal(0, 0.3, (n_maps, rank)) / np.sqrt(rank / 4)
    bp, bm = rng.normal(0, 0.08, n_players), rng.normal(0, 0.08, n_maps)
    pi, mi = np.nonzero(rng.random((n_players, n_maps)) < density)
    truth = np.clip(0.6 + bp[pi] + bm[mi] + 0.5 * (u[pi] * v[mi]).sum(1), 0, 1)
    ids = dict(player_id=np.array([f"p{i:04d}" for i in range(n_players)])[pi],
               map_id=np.array([f"m{j:04d}" for j in range(n_maps)])[mi])
    human = pd.DataFrame(dict(ids, score=np.clip(truth + rng.normal(0, noise, len(pi)), 0, 1), source=HUMAN,
                              truth=truth))
    syn = [pd.DataFrame(dict(ids, score=np.clip(truth + off + rng.normal(0, synth_noise, len(pi)), 0, 1),
                             source=src, truth=truth)) for src, off in offsets.items()]
    synthetic = pd.concat(syn, ignore_index=True) if syn else human.iloc[:0]
    return ScoreTable(human), ScoreTable(synthetic)


def leaderboard_table(n_maps: int = 200, top: int = 10, population: int = 4000, activity: float = 0.04,
                      base: float = 0.78, player_sd: float = 0.05, map_sd: float = 0.03, interaction: float = 0.03,
                      rank: int = 4, noise: float = 0.005, seed: int = 0) -> ScoreTable:
    """A planted leaderboard: the ``top`` scores of each map among a population that plays unevenly.

    Shaped after a real table kept out of the repo (the top 10 of 200 ranked maps: 2 000 rows, 333 players, half
    of them with ≤ 2 plays, scores 0.70–0.995, sd 0.04). Each of ``population`` players plays each map with a
    chance drawn from a Pareto tail (mean ``activity``), so a few players top many boards and most appear once
    or twice; truth = base + b_player + b_map + interaction·<u_player, v_map> (clipped to [0, 1]); a play scores
    truth + N(0, noise²); each map keeps its ``top`` plays. The defaults give 2 000 rows, ~320 players (~55 %
    with ≤ 2 plays), scores 0.78–0.99 with sd 0.034. ``interaction = 0.5`` gives a board with strong
    player × map structure. A ``truth`` column gives the noise floor."""
    rng = np.random.default_rng(seed)
    u = rng.normal(0, 0.3, (population, rank)) / np.sqrt(rank / 4)
    v = rng.normal(0, 0.3, (n_maps, rank)) / np.sqrt(rank / 4)
    bp, bm = rng.normal(0, player_sd, population), rng.normal(0, map_sd, n_maps)
    chance = rng.pareto(1.2, population) + 0.05
    chance = np.minimum(chance / chance.mean() * activity, 1.0)
    names = np.array([f"p{i:05d}" for i in range(population)])
    boards = []
    for j in range(n_maps):
        who = np.flatnonzero(rng.random(population) < chance)
        truth = np.clip(base + bp[who] + bm[j] + interaction * (u[who] * v[j]).sum(1), 0, 1)
        score = np.clip(truth + rng.normal(0, noise, len(who)), 0, 1)
        best = np.argsort(-score, kind="stable")[:top]
        boards.append(pd.DataFrame(dict(player_id=names[who[best]], map_id=f"m{j:04d}", score=score[best],
                                        source=HUMAN, truth=truth[best])))
    return ScoreTable(pd.concat(boards, ignore_index=True))


def top_per_map(table: ScoreTable | pd.DataFrame, top: int = 10) -> ScoreTable:
    """The ``top`` best human rows of each map: a leaderboard cut from a full table (e.g. the world's)."""
    frame = table.frame if isinstance(table, ScoreTable) else table
    frame = frame[frame.source == HUMAN] if "source" in frame.columns else frame.assign(source=HUMAN)
    best = frame.sort_values(["map_id", "score"], ascending=[True, False], kind="stable").groupby("map_id").head(top)
    return ScoreTable(best.reset_index(drop=True))
