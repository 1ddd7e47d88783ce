"""``load_recording``: pick the reader by the file's magic bytes (extension only as a tie-break)."""

from __future__ import annotations

import struct
from pathlib import Path

from generator.errors import ReplayError
from generator.replay._cursor import read_bounded
from generator.replay.bsor_reader import BSOR_MAGIC, parse_bsor
from generator.replay.types import Recording
from generator.replay.xror_reader import parse_xror

_BSON_TYPES = frozenset((0x01, 0x02, 0x03, 0x04, 0x05, 0x07, 0x08, 0x09, 0x0A, 0x10, 0x11, 0x12, 0x13))  # first element


def sniff(data: bytes) -> str | None:
    """'bsor', 'xror' or None from the first bytes."""
    if len(data) >= 4 and struct.unpack_from("<I", data)[0] == BSOR_MAGIC:
        return "bsor"
    if len(data) >= 5 and struct.unpack_from("<i", data)[0] == len(data) and data[4] in _BSON_TYPES:
        return "xror"
    return None


def load_recording(path: str | Path) -> Recording:
    """Read a BSOR or XROR replay, whatever its extension."""
    path = Path(path)
    data = read_bounded(path)
    kind = sniff(data)
    if kind is None:  # e.g. a truncated XROR fails the size check: let the extension pick whose error to give
        kind = {".bsor": "bsor", ".xror": "xror"}.get(path.suffix.lower())
    if kind == "bsor":
        return parse_bsor(data, str(path))
    if kind == "xror":
        return parse_xror(data, str(path))
    raise ReplayError("not a BSOR (magic 0x442d3d69) or XROR (BSON document) file", file=path, field="magic")
