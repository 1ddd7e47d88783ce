"""Bounds-checked little-endian reader over bytes: every read failure becomes a ReplayError.

Counts read from a file are checked against the bytes that remain before anything is allocated,
so a corrupted count can never ask for gigabytes; a file is read only when it is at most MAX_REPLAY_BYTES
(256 MiB: the shared 5-minute 90 Hz BSOR is 2.7 MB, so the limit holds ≈ 8 hours of play at that rate).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from generator.errors import ReplayError
from generator.replay.validate import read_replay_bytes

MAX_REPLAY_BYTES = 256 << 20

_I32 = struct.Struct("<i")
_I64 = struct.Struct("<q")
_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")


def read_bounded(path: str | Path) -> bytes:
    """The replay file's bytes, refused (ReplayError) before reading when larger than MAX_REPLAY_BYTES."""
    try:
        size = os.stat(path).st_size
    except (OSError, ValueError) as e:
        raise ReplayError(f"cannot read replay: {getattr(e, 'strerror', None) or e}", file=path) from None
    if size > MAX_REPLAY_BYTES:
        raise ReplayError(
            f"file is {size / 2**20:.0f} MiB, more than any replay's ({MAX_REPLAY_BYTES >> 20} MiB)", file=path
        )
    return read_replay_bytes(path)


class Cursor:
    """Sequential reader over ``data`` naming ``file`` in every error."""

    def __init__(self, data: bytes, file: str, start: int = 0, end: int | None = None):
        self.data = memoryview(data)
        self.file = file
        self.pos = start
        self.end = len(data) if end is None else end

    @property
    def remaining(self) -> int:
        return self.end - self.pos

    def fail(self, problem: str, field: str, hint: str | None = None) -> ReplayError:
        return ReplayError(problem, file=self.file, field=field, hint=hint)

    def need(self, n: int, field: str) -> None:
        if n < 0 or n > self.remaining:
            raise self.fail(f"file truncated: needs {n} bytes at offset {self.pos}, {self.remaining} left", field)

    def _unpack(self, st: struct.Struct, field: str):
        self.need(st.size, field)
        v = st.unpack_from(self.data, self.pos)[0]
        self.pos += st.size
        return v

    def u8(self, field: str) -> int:
        self.need(1, field)
        v = self.data[self.pos]
        self.pos += 1
        return int(v)

    def bool(self, field: str) -> bool:
        return self.u8(field) != 0

    def i32(self, field: str) -> int:
        return self._unpack(_I32, field)

    def i64(self, field: str) -> int:
        return self._unpack(_I64, field)

    def f32(self, field: str) -> float:
        return self._unpack(_F32, field)

    def f64(self, field: str) -> float:
        return self._unpack(_F64, field)

    def raw(self, n: int, field: str) -> bytes:
        self.need(n, field)
        b = bytes(self.data[self.pos : self.pos + n])
        self.pos += n
        return b

    def peek_i32(self) -> int | None:
        if self.remaining < 4:
            return None
        return _I32.unpack_from(self.data, self.pos)[0]

    def count(self, field: str, item_size: int, limit: int | None = None) -> int:
        """An int32 element count, checked to be ≥ 0, at most ``limit`` and to fit in the remaining bytes."""
        n = self.i32(field)
        if n < 0:
            raise self.fail(f"negative count {n}", field)
        if limit is not None and n > limit:
            raise self.fail(f"count {n} is more than any replay holds ({limit}; corrupted file)", field)
        if item_size > 0 and n * item_size > self.remaining:
            raise self.fail(
                f"count {n} needs {n * item_size} bytes but only {self.remaining} remain (truncated or corrupted file)",
                field,
            )
        return n

    def array(self, dtype: np.dtype, n: int, field: str) -> np.ndarray:
        dtype = np.dtype(dtype)
        self.need(n * dtype.itemsize, field)
        a = np.frombuffer(self.data, dtype=dtype, count=n, offset=self.pos).copy()
        self.pos += n * dtype.itemsize
        return a

    def string(self, field: str, max_len: int = 1 << 20) -> str:
        n = self.i32(field)
        if n < 0 or n > max_len:
            raise self.fail(f"impossible string length {n}", field)
        return self.raw(n, field).decode("utf-8", errors="replace")
