"""Reading JSON map files with errors that name the file, the field and what was expected.

Every reader in this package goes through these helpers so that any malformed input becomes a
``MapError(problem, file=..., field="_notes[12]._time")`` and nothing else escapes. Columns of
objects are pulled with one list comprehension and converted to numpy in one go; the slow
per-element scan only runs when that fast path fails, to find the first bad element.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from generator.errors import MapError

_MISSING = object()
INT_LIMIT = 2**31  # lane/layer/colour/direction values must fit in int32 (mapping extensions use ±1000s)
MAX_FILE_BYTES = 256 * 1024 * 1024


def describe(value: Any) -> str:
    """Short ``repr`` of a found value for error messages."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"


def load_json(path: Path) -> Any:
    """Parse a JSON file; unreadable or invalid files raise MapError with the line and column."""
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise MapError(f"file is larger than {MAX_FILE_BYTES // 2**20} MiB", file=path)
        raw = path.read_bytes()
    except MapError:
        raise
    except (OSError, ValueError) as exc:
        raise MapError(f"cannot read file ({getattr(exc, 'strerror', None) or exc})", file=path) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MapError(f"not UTF-8 text (byte {exc.start})", file=path) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise MapError(f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", file=path) from None
    except (ValueError, RecursionError) as exc:  # e.g. over-long integer literals, absurd nesting
        raise MapError(f"invalid JSON: {type(exc).__name__}: {str(exc)[:80]}", file=path) from None


def is_number(v: Any) -> bool:
    """A JSON number that is finite (bools, strings, null, NaN, inf and absurd integers are not)."""
    if type(v) is int:
        return abs(v) < 10**300
    return type(v) is float and math.isfinite(v)


def is_integral(v: Any) -> bool:
    return is_number(v) and float(v).is_integer() and abs(v) < INT_LIMIT


def obj(value: Any, file: Path, field: str) -> dict:
    if not isinstance(value, dict):
        raise MapError(f"expected a JSON object, found {describe(value)}", file=file, field=field or None)
    return value


def get(d: dict, key: str, file: Path, field: str, kind: str, default: Any = _MISSING) -> Any:
    """One scalar field: kind is 'number', 'int', 'str', 'list', 'dict' or 'bool'."""
    path = f"{field}.{key}" if field else key
    if key not in d or (d[key] is None and default is not _MISSING):
        if default is _MISSING:
            raise MapError(f"missing field (expected {_EXPECT[kind]})", file=file, field=path)
        return default
    v = d[key]
    ok = {
        "number": is_number,
        "int": is_integral,
        "str": lambda x: isinstance(x, str),
        "list": lambda x: isinstance(x, list),
        "dict": lambda x: isinstance(x, dict),
        "bool": lambda x: isinstance(x, bool),
    }[kind](v)
    if not ok:
        raise MapError(f"expected {_EXPECT[kind]}, found {describe(v)}", file=file, field=path)
    return int(v) if kind == "int" else (float(v) if kind == "number" else v)


_EXPECT = {
    "number": "a finite number",
    "int": "an integer",
    "str": "a string",
    "list": "a JSON array",
    "dict": "a JSON object",
    "bool": "true or false",
}


def items(d: dict, key: str, file: Path, field: str = "", required: bool = False) -> list:
    """A list of objects under ``key`` (missing → empty unless required); every element must be an object."""
    path = f"{field}.{key}" if field else key
    if key not in d or d[key] is None:
        if required:
            raise MapError("missing field (expected a JSON array)", file=file, field=path)
        return []
    v = d[key]
    if not isinstance(v, list):
        raise MapError(f"expected a JSON array, found {describe(v)}", file=file, field=path)
    for i, e in enumerate(v):
        if not isinstance(e, dict):
            raise MapError(f"expected a JSON object, found {describe(e)}", file=file, field=f"{path}[{i}]")
    return v


def column(rows: list, key: str, file: Path, path: str, kind: str = "number", default: Any = _MISSING) -> np.ndarray:
    """Field ``key`` of every object in ``rows`` as a float64 (kind 'number') or int64 (kind 'int') array.

    ``rows`` must already be a list of dicts (see :func:`items`). A missing key takes ``default`` when
    one is given, otherwise raises; a non-number (bool, string, null, NaN, inf) always raises.
    """
    try:
        if default is _MISSING:
            vals = [r[key] for r in rows]
        else:
            vals = [r.get(key, default) for r in rows]
        if all(type(v) is float or type(v) is int for v in vals):
            arr = np.array(vals, dtype=np.float64) if vals else np.zeros(0, dtype=np.float64)
            good = np.isfinite(arr)
            if kind == "int":
                good &= np.abs(arr) < INT_LIMIT
                good &= arr == np.floor(np.where(good, arr, 0.0))
            if good.all():
                return arr.astype(np.int64) if kind == "int" else arr
    except (KeyError, OverflowError, ValueError, TypeError):
        pass
    # slow path: locate the first bad element
    check = is_integral if kind == "int" else is_number
    for i, r in enumerate(rows):
        if key not in r:
            if default is _MISSING:
                raise MapError(f"missing field (expected {_EXPECT[kind]})", file=file, field=f"{path}[{i}].{key}")
            v = default
        else:
            v = r[key]
        if not check(v):
            raise MapError(f"expected {_EXPECT[kind]}, found {describe(v)}", file=file, field=f"{path}[{i}].{key}")
    raise MapError("could not read numeric column", file=file, field=f"{path}[].{key}")  # pragma: no cover


def check_range(arr: np.ndarray, lo: float, hi: float, file: Path, path: str, key: str, what: str) -> None:
    """Raise on the first element outside [lo, hi]."""
    bad = np.flatnonzero((arr < lo) | (arr > hi))
    if bad.size:
        i = int(bad[0])
        raise MapError(f"expected {what}, found {arr[i]!r}", file=file, field=f"{path}[{i}].{key}")
