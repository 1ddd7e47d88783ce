"""Read a user's leaderboard tables (scores, per-note outcomes) from CSV text, strictly and with line numbers.

A leaderboard export comes from many tools, so the reader is lenient in form and strict in content:

* encoding: UTF-8 with or without a byte-order mark, or UTF-16 with its mark (what spreadsheet programs save);
* delimiter: ``,``, ``;``, tab or ``|``, chosen by the header line (the one that yields the required columns);
* column names: case, spaces, ``_`` and ``-`` are ignored, so ``playerId``, ``Player ID`` and ``player_id`` are
  one column; ``baseScore`` is ``base_score``.

Content errors are :class:`~generator.errors.TableError` values naming the file, the line (the header is line 1)
and the column: a missing column, a row with the wrong number of fields, an empty id, a value that is not a
number, an unknown difficulty name. A score *outside its range* is not a malformed file: that row is kept here
with its value and the ingest skips it with a reason (:mod:`psp.leaderboard.ingest`).
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from generator.beatmap.info import DIFFICULTIES
from generator.errors import TableError

DELIMITERS = (",", ";", "\t", "|")  # what spreadsheets and leaderboard scrapers write (; where , is the decimal)
# the score columns a table may carry, in the order one is chosen when several are present: a fraction of the
# maximum first, then the game's accuracy (what leaderboards show), then the raw base score (needs the map's max)
SCORE_COLUMNS = ("score", "accuracy", "base_score")
# normalised header spellings → column: BeatLeader's and ScoreSaber's API field names (playerId, baseScore, acc)
ALIASES = {
    "playerid": "player_id",
    "mapid": "map_id",
    "score": "score",
    "accuracy": "accuracy",
    "acc": "accuracy",
    "basescore": "base_score",
    "difficulty": "difficulty",
    "characteristic": "characteristic",
    "t": "t",
    "time": "t",
    "good": "good",
}
DIFFICULTY_NAMES = {d.lower(): d for d in DIFFICULTIES} | {"expert+": "ExpertPlus"}  # "Expert+": the game's label
GOOD_VALUES = {"1": 1, "0": 0, "true": 1, "false": 0}  # 1/0 as the format; true/false as pandas writes bools


@dataclass(frozen=True)
class RawScores:
    """A score table as read: ``frame`` has player_id, map_id, value (float, NaN never), line (int), and
    difficulty / characteristic (str or None). ``column`` names the score column used, ``columns`` those present;
    ``scale`` is 1 or 100 (accuracy in per cent, decided by the column's maximum)."""

    frame: pd.DataFrame
    file: str
    column: str
    columns: tuple[str, ...]
    scale: float
    has_difficulty: bool


def _key(name: str) -> str:
    return re.sub(r"[\s_\-]+", "", name.strip().lstrip("\ufeff")).lower()


def decode(path: Path) -> str:
    """The file's text: UTF-8 (an optional BOM dropped) or UTF-16 with a BOM; TableError otherwise."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise TableError("file not found", file=path) from None
    except OSError as exc:
        raise TableError(f"cannot read the file ({exc.strerror or exc})", file=path) from None
    try:
        if data.startswith((b"\xff\xfe", b"\xfe\xff")):
            text = data.decode("utf-16")
        else:
            text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TableError(
            f"not UTF-8 text (byte {exc.start})", file=path, hint="save the table as CSV in UTF-8"
        ) from None
    if "\x00" in text:
        raise TableError("the file holds NUL characters: not a text table", file=path)
    if not text.strip():
        raise TableError("the file is empty", file=path)
    return text


def _rows(text: str, path: Path, required: tuple[str, ...]) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """(normalised header, [(line, fields)]) with the delimiter that gives the header the ``required`` columns."""
    first = next(line for line in text.splitlines() if line.strip())
    best = None
    for d in DELIMITERS:
        header = [ALIASES.get(_key(h), _key(h)) for h in next(csv.reader([first], delimiter=d))]
        if all(r in header for r in required):
            best = d
            break
    if best is None:
        split = max(DELIMITERS, key=lambda d: len(next(csv.reader([first], delimiter=d))))  # the likeliest one
        found = [ALIASES.get(_key(h), _key(h)) for h in next(csv.reader([first], delimiter=split))]
        missing = [r for r in required if r not in found]
        raise TableError(
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; found {', '.join(found) or 'none'}",
            file=path,
            field=missing[0],
            hint=f"the header needs {', '.join(required)} (delimited by , ; tab or |)",
        )
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=best, strict=True)
    out: list[tuple[int, list[str]]] = []
    header: list[str] | None = None
    try:
        for fields in reader:
            if not any(f.strip() for f in fields):
                continue
            if header is None:
                header = [ALIASES.get(_key(h), _key(h)) for h in fields]
                continue
            out.append((reader.line_num, fields))
    except csv.Error as exc:
        raise TableError(f"line {reader.line_num}: not valid CSV ({exc})", file=path) from None
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise TableError(f"column {dup[0]!r} appears more than once", file=path, field=dup[0])
    for line, fields in out:
        if len(fields) != len(header):
            raise TableError(
                f"line {line}: {len(fields)} fields, the header has {len(header)}",
                file=path,
                hint="a field holding the delimiter must be quoted",
            )
    return header, out


def _text(fields: list[str], i: int, line: int, path: Path, name: str) -> str:
    v = fields[i].strip()
    if not v:
        raise TableError(f"line {line}: empty value", file=path, field=name)
    return v


def _number(fields: list[str], i: int, line: int, path: Path, name: str) -> float:
    raw = fields[i].strip()
    try:
        v = float(raw)
    except ValueError:
        raise TableError(
            f"line {line}: expected a number, got {raw!r}",
            file=path,
            field=name,
            hint="decimals take a point (0.95), not a comma" if "," in raw else None,
        ) from None
    if math.isnan(v):
        raise TableError(f"line {line}: the value is NaN", file=path, field=name)
    return v


def difficulty_name(raw: str, line: int, path: Path) -> str:
    """The game's name of a difficulty (Easy … ExpertPlus), any case; TableError naming the line otherwise."""
    name = DIFFICULTY_NAMES.get(raw.strip().lower())
    if name is None:
        raise TableError(
            f"line {line}: unknown difficulty {raw!r}; expected one of {', '.join(DIFFICULTIES)}",
            file=path,
            field="difficulty",
        )
    return name


def read_scores(path: str | Path) -> RawScores:
    """Read a score table (see the module docstring); errors name the file, line and column."""
    path = Path(path)
    text = decode(path)
    header, rows = _rows(text, path, ("player_id", "map_id"))
    present = tuple(c for c in SCORE_COLUMNS if c in header)
    if not present:
        raise TableError(
            f"no score column; expected one of {', '.join(SCORE_COLUMNS)}, found {', '.join(header)}",
            file=path,
            field="score",
            hint="score in 0-1, accuracy in 0-1 or 0-100, or base_score",
        )
    column = present[0]
    ip, im, iv = header.index("player_id"), header.index("map_id"), header.index(column)
    idf = header.index("difficulty") if "difficulty" in header else None
    ich = header.index("characteristic") if "characteristic" in header else None
    recs = []
    for line, f in rows:
        recs.append(
            {
                "player_id": _text(f, ip, line, path, "player_id"),
                "map_id": _text(f, im, line, path, "map_id"),
                "value": _number(f, iv, line, path, column),
                "line": line,
                "difficulty": None
                if idf is None
                else difficulty_name(_text(f, idf, line, path, "difficulty"), line, path),
                "characteristic": "Standard" if ich is None else _text(f, ich, line, path, "characteristic"),
            }
        )
    if not recs:
        raise TableError("no data rows below the header", file=path)
    frame = pd.DataFrame(recs)
    scale = 1.0
    if column == "accuracy":
        finite = frame["value"][frame["value"].abs() < math.inf]
        scale = 100.0 if len(finite) and float(finite.max()) > 1.0 else 1.0
    return RawScores(frame, str(path), column, present, scale, idf is not None)


def read_notes(path: str | Path) -> pd.DataFrame:
    """Per-note outcomes ``map_id, player_id, t, good`` [, difficulty, characteristic]: one row per note of a
    play, t in song seconds (finite, ≥ 0), good 1 (good cut) or 0 (miss or bad cut). Columns: map_id, player_id,
    t, good, line, difficulty (None when absent), characteristic."""
    path = Path(path)
    header, rows = _rows(decode(path), path, ("map_id", "player_id", "t", "good"))
    ix = {c: header.index(c) for c in ("map_id", "player_id", "t", "good")}
    idf = header.index("difficulty") if "difficulty" in header else None
    ich = header.index("characteristic") if "characteristic" in header else None
    recs = []
    for line, f in rows:
        t = _number(f, ix["t"], line, path, "t")
        if not (0.0 <= t < math.inf):
            raise TableError(f"line {line}: t {t!r} is not a finite time ≥ 0 s", file=path, field="t")
        g = GOOD_VALUES.get(_text(f, ix["good"], line, path, "good").lower())
        if g is None:
            raise TableError(
                f"line {line}: good must be 1 or 0, got {f[ix['good']].strip()!r}", file=path, field="good"
            )
        recs.append(
            {
                "map_id": _text(f, ix["map_id"], line, path, "map_id"),
                "player_id": _text(f, ix["player_id"], line, path, "player_id"),
                "t": t,
                "good": g,
                "line": line,
                "difficulty": None
                if idf is None
                else difficulty_name(_text(f, idf, line, path, "difficulty"), line, path),
                "characteristic": "Standard" if ich is None else _text(f, ich, line, path, "characteristic"),
            }
        )
    if not recs:
        raise TableError("no data rows below the header", file=path)
    return pd.DataFrame(recs)
