"""Atomic file writing: outputs appear whole or not at all."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from generator.errors import STORAGE_ERRNOS, output_error


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    A storage failure (read-only folder, full disk, quota, file-size limit: ``STORAGE_ERRNOS``) while making,
    writing or renaming the temporary file raises an OutputError naming ``path``; the temporary file is removed
    and ``path`` keeps what it held."""
    path = Path(path)
    tmp_path = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:  # the folder cannot be made or written into
        if exc.errno in STORAGE_ERRNOS:
            raise output_error(exc, path) from exc
        raise
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():  # mkstemp makes 0600; give the file ordinary permissions
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp_path, 0o666 & ~umask)
        os.replace(tmp_path, path)
    except OSError as exc:
        # a write of the temporary file or its rename, not a failure to read some other file inside the block
        if exc.errno in STORAGE_ERRNOS and (exc.filename is None or str(exc.filename) in (str(tmp_path), str(path))):
            raise output_error(exc, path) from exc
        raise
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def json_safe(obj):
    """``obj`` with dict keys as strings, tuples as lists, numpy scalars as Python ones and every non-finite float
    (NaN, ±inf) or pandas NA/NaT as None: strict JSON (RFC 8259 has no NaN), so browsers and other tools read it."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is pd.NA or obj is pd.NaT:
        return None
    return obj


def write_json_atomic(path: str | Path, obj: Any) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def stored_json(path: str | Path, key: str, value: Any) -> dict | None:
    """The JSON object at ``path`` when its ``key`` equals ``value`` (an answer written for these very inputs, so
    a rerun can keep it), else None; a missing or unreadable file is None too."""
    try:
        stored = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return stored if isinstance(stored, dict) and stored.get(key) == value else None


def write_csv_atomic(path: str | Path, frame) -> None:
    """Write a pandas DataFrame as CSV atomically (no index)."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False)


def file_digest(path: str | Path, length: int = 12) -> str:
    """The first ``length`` hex digits of a file's SHA-256 (provenance, "was it the same file?")."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:length]


def write_npz_atomic(path: str | Path, arrays: dict) -> None:
    """Write numpy arrays as a compressed .npz atomically (built in memory, then renamed into place)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())


def remove_leftovers(folder: str | Path) -> None:
    """Delete what writers killed mid-write left in ``folder``: the hidden temporaries (".<name>.*") that
    :func:`atomic_path` and folder writers make. Call it only when no writer of ``folder`` is live."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for p in folder.glob(".*"):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
