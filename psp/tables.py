"""Score tables: load and validate ``player_id, map_id, score, source`` rows (CSV or Parquet).

A :class:`ScoreTable` is the one validated form of score rows that the rest of ``psp`` accepts. Validation
errors are :class:`~generator.errors.TableError` values naming the file, the column and the first bad row
(1-based data-row number plus the line in a CSV file), so a user can fix their own table. Repeated attempts
of the same (player, map, source) are averaged with a warning, as the paper averages repeated attempts.

Synthetic tables (``WS/synthetic/<source>.csv``) may hold several generator variants side by side (columns
``n_ref, n_traj, selection, exemplars``). :func:`select_synthetic` is the one rule for which of them are the
source's prediction rows; :func:`load_synthetic` selects first and validates after, so variants are never
averaged together.

Untrusted tables (issue 28): a score that is NaN, ±inf, negative, above 1, a boolean or text, an ID that is
empty, longer than ``MAX_ID_CHARS``, holds control characters or is a float that cannot be a whole-number ID,
is a TableError naming the row and column; nothing is skipped silently. CSV files may start with a UTF-8 or
UTF-16 BOM and may be delimited by ``;`` (then ``0,85`` decimal commas are read too), tab or ``|`` instead of
``,``: the delimiter is detected from the header and a warning says which was used. A table of more than
``MAX_TABLE_ROWS`` rows is refused before it is parsed (a streaming line count; Parquet: its metadata), which
bounds the memory a table can take (pandas holds ≈ 200 bytes a row: 5 M rows ≈ 1 GB) at about 3× a
paper-scale world's human table (70 000 players × ≈ 21 plays ≈ 1.5 M rows).
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import TableError
from generator.rollout.selection import prediction_selection

REQUIRED = ("player_id", "map_id", "score", "source")
HUMAN = "human"
# The sources a score table of human play may hold (``psp fit --scores FILE``: human rows plus K and P rows made
# elsewhere; never a diagnostic source). Not a list of synthetic sources: those are psp.sources.registry's, and a
# synthetic table is read for the one source its caller names (load_synthetic). The order is the FM's source flags'.
SOURCES = (HUMAN, "K", "P")
DEFAULT_N_REF = 5  # style exemplars of the rows that count as a synthetic source's predictions
KEY = ["player_id", "map_id", "source"]
MAX_TABLE_ROWS = 5_000_000  # see the module docstring
MAX_ID_CHARS = 256  # Steam ids are 17 digits, map ids a slug + difficulty + characteristic
DELIMITERS = {",": "comma", ";": "semicolon", "\t": "tab", "|": "pipe"}
_CONTROL = r"[\x00-\x1f\x7f]"
# pandas' default missing-value strings (pandas._libs.parsers.STR_NA_VALUES), kept for every column but the IDs
NA_STRINGS = (
    "",
    "#N/A",
    "#N/A N/A",
    "#NA",
    "-1.#IND",
    "-1.#QNAN",
    "-NaN",
    "-nan",
    "1.#IND",
    "1.#QNAN",
    "<NA>",
    "N/A",
    "NA",
    "NULL",
    "NaN",
    "None",
    "n/a",
    "nan",
    "null",
)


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

    def only(self, *sources: str) -> ScoreTable:
        """The rows whose source is one of ``sources``."""
        return ScoreTable(self.frame[self.frame["source"].isin(sources)].reset_index(drop=True), self.file)

    @property
    def human(self) -> ScoreTable:
        return self.only(HUMAN)

    @staticmethod
    def from_frame(
        frame: pd.DataFrame,
        file: str | Path | None = None,
        sources: Iterable[str] = SOURCES,
        default_source: str | None = None,
    ) -> ScoreTable:
        """Validate a DataFrame (see :func:`validate`) and wrap it."""
        return ScoreTable(
            validate(frame, file=file, sources=sources, default_source=default_source),
            None if file is None else str(file),
        )

    @staticmethod
    def concat(tables: Iterable[ScoreTable]) -> ScoreTable:
        """Stack tables (already valid); duplicates across tables are averaged like within one."""
        frames = [t.frame for t in tables]
        if not frames:
            return ScoreTable(pd.DataFrame({c: pd.Series(dtype=object if c != "score" else float) for c in REQUIRED}))
        return ScoreTable(_average_repeats(pd.concat(frames, ignore_index=True), None))


def _where(index: int, file) -> str:
    """Human wording of a row position: data row n (and the CSV line, header being line 1)."""
    text = f"row {index + 1}"
    if file is not None and str(file).lower().endswith(".csv"):
        text += f" (line {index + 2})"
    return text


def validate(
    frame: pd.DataFrame,
    file: str | Path | None = None,
    sources: Iterable[str] = SOURCES,
    default_source: str | None = None,
) -> pd.DataFrame:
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
        raise TableError(
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"found {', '.join(map(str, df.columns)) or 'none'}",
            file=file,
            field=missing[0],
            hint="a score table needs the columns player_id,map_id,score,source",
        )
    df = df.reset_index(drop=True)
    for col in ("player_id", "map_id", "source"):
        df[col] = _id_column(df[col], col, file)
    df["score"] = _score_column(df["score"], file)
    unknown = ~df["source"].isin(sources)
    if unknown.any():
        i = int(np.flatnonzero(unknown.to_numpy())[0])
        raise TableError(
            f"{_where(i, file)}: unknown source {df['source'].iloc[i]!r}; allowed: {', '.join(sources)}",
            file=file,
            field="source",
        )
    df = df[list(REQUIRED) + [c for c in df.columns if c not in REQUIRED]]
    return _average_repeats(df, file)


def _first(bad, what: str, file, col: str, hint: str | None = None) -> None:
    """Raise TableError for the first True of ``bad`` (``what`` formats the offending row index)."""
    bad = np.asarray(bad, bool)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TableError(f"{_where(i, file)}: {what.format(i=i)}", file=file, field=col, hint=hint)


def _id_column(raw: pd.Series, col: str, file) -> pd.Series:
    """IDs as stripped strings; empty, overlong, control characters or non-integral floats are TableErrors."""
    if pd.api.types.is_float_dtype(raw):  # e.g. a Parquet column of numbers: 7.0 must read as "7", not "7.0"
        v = raw.to_numpy(float)
        _first(np.isinf(v), "ID is infinite", file, col)
        frac = np.isfinite(v) & ((v != np.round(v)) | (np.abs(v) > 2.0**53))
        if frac.any():
            _first(
                frac,
                f"ID stored as the floating-point number {v[int(np.argmax(frac))]!r}, which is not a "
                "whole number below 2**53 (digits lost?)",
                file,
                col,
                hint="store IDs as text",
            )
        raw = raw.map(lambda x: x if pd.isna(x) else str(int(x)))
    text = raw.astype(str).str.strip()
    _first(raw.isna().to_numpy() | (text == "").to_numpy(), "empty value", file, col)
    _first((text.str.len() > MAX_ID_CHARS).to_numpy(), f"value longer than {MAX_ID_CHARS} characters", file, col)
    _first(text.str.contains(_CONTROL, regex=True).to_numpy(), "value holds control characters", file, col)
    return text


def _score_column(raw: pd.Series, file) -> pd.Series:
    """Scores as floats in [0, 1]; text, booleans, NaN, ±inf and values outside [0, 1] are TableErrors."""
    if pd.api.types.is_bool_dtype(raw):
        _first(np.ones(len(raw), bool), "expected a number, got a boolean", file, "score")
    if raw.dtype == object:
        isbool = raw.map(lambda x: isinstance(x, (bool, np.bool_))).to_numpy(bool)
        _first(isbool, "expected a number, got a boolean", file, "score")
    score = pd.to_numeric(raw, errors="coerce")
    bad = (score.isna() & raw.notna()).to_numpy()
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TableError(f"{_where(i, file)}: expected a number, got {raw.iloc[i]!r}", file=file, field="score")
    _first(score.isna().to_numpy(), "score is NaN/empty", file, "score")
    score = score.astype(float)
    v = score.to_numpy()
    _first(~np.isfinite(v), "score is not finite", file, "score")
    out = (v < 0) | (v > 1)
    if out.any():
        i = int(np.flatnonzero(out)[0])
        raise TableError(
            f"{_where(i, file)}: score {float(v[i])!r} outside [0, 1]",
            file=file,
            field="score",
            hint="scores are fractions of the map's maximum score",
        )
    return score


def _average_repeats(df: pd.DataFrame, file) -> pd.DataFrame:
    """Average rows sharing (player, map, source); extra numeric columns are averaged, others keep the first."""
    dup = df.duplicated(KEY, keep=False)
    if not dup.any():
        return df.reset_index(drop=True)
    n_groups = int(df[dup].groupby(KEY).ngroups)
    warnings.warn(
        f"{file or 'score table'}: averaged {int(dup.sum())} repeated rows into {n_groups} "
        f"(player, map, source) entries",
        UserWarning,
        stacklevel=3,
    )
    extra = [c for c in df.columns if c not in REQUIRED]
    agg = {"score": "mean"}
    for c in extra:
        agg[c] = "mean" if pd.api.types.is_numeric_dtype(df[c]) else "first"
    out = df.groupby(KEY, sort=False, as_index=False).agg(agg)
    return out[list(REQUIRED) + extra].reset_index(drop=True)


def _encoding(path: Path) -> str:
    """utf-16 or utf-8-sig when the file starts with that BOM, else utf-8."""
    with open(path, "rb") as f:
        head = f.read(4)
    if head[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return "utf-16"
    return "utf-8-sig"  # reads plain UTF-8 too


def _count_lines(path: Path, limit: int) -> int:
    """Newlines in the file (an upper bound on its rows), streamed in 1 MiB chunks; stops past ``limit``."""
    n = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            n += chunk.count(b"\n")
            if n > limit:
                break
    return n


def _header(path: Path, encoding: str) -> tuple[str, list[str]]:
    """(delimiter, column names): ``,`` unless the header has no comma but splits on ``;``, tab or ``|`` into a
    required column name."""
    try:
        with open(path, encoding=encoding, newline="") as f:
            header = f.readline(1 << 16)
    except UnicodeDecodeError:
        return ",", []  # pandas reports it with the line
    sep = ","
    if "," not in header:
        for cand in (";", "\t", "|"):
            if cand in header and any(c.strip().strip('"') in REQUIRED for c in header.split(cand)):
                sep = cand
                break
    cols = next(csv.reader([header.rstrip("\r\n")], delimiter=sep), [])
    return sep, [c.strip() for c in cols]


def _too_many_rows(n: int, path: Path) -> TableError:
    return TableError(
        f"more than {MAX_TABLE_ROWS:,} rows ({n:,}{'+' if n > MAX_TABLE_ROWS else ''}): larger "
        "than psp reads in one table",
        file=path,
        hint="a paper-scale world has ≈ 1.5 M rows; split the table (limit psp.tables.MAX_TABLE_ROWS)",
    )


def _read_csv(path: Path, dtypes: dict) -> pd.DataFrame:
    lines = _count_lines(path, MAX_TABLE_ROWS + 1)
    if lines > MAX_TABLE_ROWS + 1:
        raise _too_many_rows(lines - 1, path)
    encoding = _encoding(path)
    sep, columns = _header(path, encoding)
    if sep != ",":
        warnings.warn(
            f"{path}: read as a {DELIMITERS[sep]}-delimited table"
            + (" (decimal commas accepted)" if sep == ";" else ""),
            UserWarning,
            stacklevel=4,
        )
    # only an empty cell is a missing ID: a player called "NA", "None" or "null" keeps the name
    na = {c: [""] if c in dtypes else list(NA_STRINGS) for c in columns}
    frame = pd.read_csv(
        path,
        dtype=dtypes,
        keep_default_na=not columns,
        na_values=na or None,
        sep=sep,
        encoding=encoding,
        decimal="," if sep == ";" else ".",
        nrows=MAX_TABLE_ROWS + 1,
    )
    if len(frame) > MAX_TABLE_ROWS:
        raise _too_many_rows(len(frame), path)
    return frame


def _read_parquet(path: Path) -> pd.DataFrame:
    try:
        import pyarrow.parquet as pq  # noqa: PLC0415 - optional: only Parquet tables need it
    except ImportError:
        raise TableError(
            "reading Parquet needs pyarrow", file=path, hint="pip install pyarrow, or save the table as CSV"
        ) from None
    n = pq.ParquetFile(path).metadata.num_rows
    if n > MAX_TABLE_ROWS:
        raise _too_many_rows(n, path)
    return pd.read_parquet(path)


def read_table(path: Path) -> pd.DataFrame:
    """The raw rows of a CSV or Parquet table (IDs, source and variant flags read as strings), unvalidated.

    CSV: UTF-8/UTF-16 BOMs and ``;``/tab/``|`` delimiters are detected (a warning names the delimiter); a table
    past MAX_TABLE_ROWS is refused before it is parsed."""
    path = Path(path)
    if not path.exists():
        raise TableError("file not found", file=path)
    if path.is_dir():
        raise TableError("is a folder, not a table", file=path)
    dtypes = {"player_id": str, "map_id": str, "source": str, "selection": str, "exemplars": str}
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            return _read_parquet(path)
        return _read_csv(path, dtypes)
    except TableError:
        raise
    except (
        pd.errors.ParserError,
        pd.errors.EmptyDataError,
        UnicodeError,
        OSError,
        ValueError,
        TypeError,
        OverflowError,
        MemoryError,
    ) as exc:
        raise TableError(f"cannot read table: {exc}", file=path) from None
    except Exception as exc:  # noqa: BLE001 - pyarrow's ArrowInvalid etc.: a corrupt file, not a psp bug
        if type(exc).__module__.startswith("pyarrow"):
            raise TableError(f"cannot read Parquet table: {exc}", file=path) from None
        raise


def load_scores(path: str | Path, sources: Iterable[str] = SOURCES, default_source: str | None = None) -> ScoreTable:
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


def select_synthetic(
    frame: pd.DataFrame,
    n_ref: int = DEFAULT_N_REF,
    file: str | Path | None = None,
    exemplars: str = "own",
    selection: str | None = None,
) -> pd.DataFrame:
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
        raise TableError(
            f"no rows with exemplars {exemplars!r}: the table has no exemplars column",
            file=file,
            field="exemplars",
            hint="agent rows come with psp generate --agents-per-map, expert rows with psp generate --experts N",
        )
    if not len(df) or not any(c in df.columns for c in ("exemplars", "selection", "n_ref", "n_traj")):
        return df
    keep = np.ones(len(df), bool)
    for col, want, hint in (
        (
            "exemplars",
            exemplars,
            "'elite' rows are a diagnostic, never a player's prediction; "
            "'agent' rows come with psp generate --agents-per-map, "
            "'expert' rows with psp generate --experts N",
        ),
        (
            "selection",
            selection,
            "'argmax' rows are a diagnostic; predictions keep the best or the skill-matched one of n_traj candidates",
        ),
    ):
        if col in df.columns:
            vals = _variant_column(df, col, file, numeric=False)
            if want is None:
                want = prediction_selection(vals[keep]) or "best"
            if not (keep & (vals == want).to_numpy()).any():
                raise TableError(
                    f"no rows with {col} {want!r}; values present: {_values(vals[keep])}",
                    file=file,
                    field=col,
                    hint=hint,
                )
            keep &= (vals == want).to_numpy()
    if "n_ref" in df.columns:
        vals = _variant_column(df, "n_ref", file, numeric=True)
        hit = keep & (vals == int(n_ref)).to_numpy()
        if not hit.any():
            raise TableError(
                f"no rows with n_ref {int(n_ref)}; n_ref values present: {_values(vals[keep])}",
                file=file,
                field="n_ref",
                hint="choose one of those with --n-ref, or generate rows with that many exemplars",
            )
        keep = hit
    if "n_traj" in df.columns:
        vals = _variant_column(df, "n_traj", file, numeric=True)
        keep &= (vals == int(vals[keep].max())).to_numpy()
    return df[keep].reset_index(drop=True)


def load_synthetic(
    path: str | Path, source: str, n_ref: int = DEFAULT_N_REF, exemplars: str = "own", selection: str | None = None
) -> ScoreTable:
    """Read ``WS/synthetic/<source>.csv``: :func:`select_synthetic` first (``exemplars``: whose rows), then
    validate (every row's source must be ``source``; repeats of the selected variant, e.g. seeds, are averaged).
    ``source`` is whichever source the caller is (psp.sources.registry knows the names; this module knows none),
    so a newly registered source's table reads like K's."""
    path = Path(path)
    frame = select_synthetic(read_table(path), n_ref=n_ref, file=path, exemplars=exemplars, selection=selection)
    return ScoreTable.from_frame(frame, file=path, sources=(source,))


def synthetic_meta(table: ScoreTable | pd.DataFrame) -> dict:
    """What a selected synthetic table holds: ``{"rows", "n_ref", "n_traj", "selection"}`` (None where it has no
    such column)."""
    frame = table.frame if isinstance(table, ScoreTable) else table
    out = {"rows": int(len(frame))}
    for col in ("n_ref", "n_traj", "selection"):
        vals = (
            sorted({v if col == "selection" else int(v) for v in frame[col].dropna()}) if col in frame.columns else []
        )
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


def planted_tables(
    n_players: int = 200,
    n_maps: int = 100,
    rank: int = 4,
    density: float = 0.3,
    noise: float = 0.05,
    offsets: dict | None = None,
    synth_noise: float = 0.03,
    seed: int = 0,
) -> tuple[ScoreTable, ScoreTable]:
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
    ids = dict(
        player_id=np.array([f"p{i:04d}" for i in range(n_players)])[pi],
        map_id=np.array([f"m{j:04d}" for j in range(n_maps)])[mi],
    )
    human = pd.DataFrame(
        dict(ids, score=np.clip(truth + rng.normal(0, noise, len(pi)), 0, 1), source=HUMAN, truth=truth)
    )
    syn = [
        pd.DataFrame(
            dict(ids, score=np.clip(truth + off + rng.normal(0, synth_noise, len(pi)), 0, 1), source=src, truth=truth)
        )
        for src, off in offsets.items()
    ]
    synthetic = pd.concat(syn, ignore_index=True) if syn else human.iloc[:0]
    return ScoreTable(human), ScoreTable(synthetic)


def leaderboard_table(
    n_maps: int = 200,
    top: int = 10,
    population: int = 4000,
    activity: float = 0.04,
    base: float = 0.78,
    player_sd: float = 0.05,
    map_sd: float = 0.03,
    interaction: float = 0.03,
    rank: int = 4,
    noise: float = 0.005,
    seed: int = 0,
) -> ScoreTable:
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
        boards.append(
            pd.DataFrame(
                dict(player_id=names[who[best]], map_id=f"m{j:04d}", score=score[best], source=HUMAN, truth=truth[best])
            )
        )
    return ScoreTable(pd.concat(boards, ignore_index=True))


def top_per_map(table: ScoreTable | pd.DataFrame, top: int = 10) -> ScoreTable:
    """The ``top`` best human rows of each map: a leaderboard cut from a full table (e.g. the world's)."""
    frame = table.frame if isinstance(table, ScoreTable) else table
    frame = frame[frame.source == HUMAN] if "source" in frame.columns else frame.assign(source=HUMAN)
    best = frame.sort_values(["map_id", "score"], ascending=[True, False], kind="stable").groupby("map_id").head(top)
    return ScoreTable(best.reset_index(drop=True))
