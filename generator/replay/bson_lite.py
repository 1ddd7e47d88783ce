"""Minimal bounds-checked BSON decoder (bsonspec.org 1.1) for XROR files.

Supports the element types XROR writers use: double, string, document, array, binary, ObjectId,
bool, UTC datetime, null, int32, timestamp, int64, decimal128 (kept as raw bytes). Any malformed
byte → ReplayError naming the dotted path of the element (e.g. ``info.software.activity.score``).
Every length is checked against the bytes of its enclosing document before it is used, and a document of more
than MAX_ELEMENTS elements is refused while decoding (each becomes a Python object of ~100 bytes: the shared
5-minute XROR holds 8 386, so the limit is ≈ 240 times that).
"""

from __future__ import annotations

import datetime as _dt
import struct

from generator.errors import ReplayError

MAX_DEPTH = 64
MAX_ELEMENTS = 2_000_000
_I32 = struct.Struct("<i")


class _Decoder:
    def __init__(self, data: bytes, file: str | None):
        self.b = memoryview(data)
        self.file = file
        self.elements = 0

    def fail(self, problem: str, path: str) -> ReplayError:
        return ReplayError(problem, file=self.file, field=path or "bson")

    def cstring(self, pos: int, end: int, path: str) -> tuple[str, int]:
        z = bytes(self.b[pos:end]).find(b"\x00")
        if z < 0:
            raise self.fail("unterminated key/cstring (truncated or corrupted)", path)
        return bytes(self.b[pos : pos + z]).decode("utf-8", errors="replace"), pos + z + 1

    def i32(self, pos: int, end: int, path: str) -> int:
        if pos + 4 > end:
            raise self.fail("truncated BSON element", path)
        return _I32.unpack_from(self.b, pos)[0]

    def document(self, pos: int, end: int, path: str, depth: int, as_list: bool = False):
        if depth > MAX_DEPTH:
            raise self.fail("BSON nested too deeply", path)
        size = self.i32(pos, end, path)
        if size < 5 or pos + size > end:
            raise self.fail(f"BSON document size {size} does not fit in {end - pos} bytes", path)
        dend = pos + size - 1
        if self.b[dend] != 0:
            raise self.fail("BSON document not NUL-terminated", path)
        out: dict = {}
        p = pos + 4
        while p < dend:
            self.elements += 1
            if self.elements > MAX_ELEMENTS:
                raise self.fail(f"more than {MAX_ELEMENTS} BSON elements: more than any replay holds", path)
            t = self.b[p]
            key, p = self.cstring(p + 1, dend, path)
            kp = f"{path}.{key}" if path else key
            val, p = self.element(t, p, dend, kp, depth)
            out[key] = val
        if p != dend:
            raise self.fail("BSON element overruns its document", path)
        return list(out.values()) if as_list else out

    def element(self, t: int, p: int, end: int, path: str, depth: int):
        def need(n: int) -> None:
            if n < 0 or p + n > end:
                raise self.fail(f"truncated BSON value (type {t:#04x})", path)

        if t == 0x01:
            need(8)
            return struct.unpack_from("<d", self.b, p)[0], p + 8
        if t in (0x02, 0x0D, 0x0E):  # string, JS code, symbol
            n = self.i32(p, end, path)
            if n < 1 or p + 4 + n > end or self.b[p + 3 + n] != 0:
                raise self.fail(f"bad BSON string length {n}", path)
            return bytes(self.b[p + 4 : p + 3 + n]).decode("utf-8", errors="replace"), p + 4 + n
        if t in (0x03, 0x04):
            size = self.i32(p, end, path)
            if size < 5 or p + size > end:
                raise self.fail(f"BSON {'array' if t == 4 else 'document'} size {size} does not fit", path)
            return self.document(p, p + size, path, depth + 1, as_list=(t == 0x04)), p + size
        if t == 0x05:
            n = self.i32(p, end, path)
            if n < 0 or p + 5 + n > end:
                raise self.fail(f"BSON binary length {n} does not fit in {end - p - 5} bytes", path)
            return bytes(self.b[p + 5 : p + 5 + n]), p + 5 + n
        if t == 0x07:
            need(12)
            return bytes(self.b[p : p + 12]).hex(), p + 12
        if t == 0x08:
            need(1)
            return self.b[p] != 0, p + 1
        if t == 0x09:
            need(8)
            ms = struct.unpack_from("<q", self.b, p)[0]
            try:
                v = _dt.datetime(1970, 1, 1, tzinfo=_dt.UTC) + _dt.timedelta(milliseconds=ms)
            except OverflowError:
                v = ms
            return v, p + 8
        if t in (0x0A, 0x06, 0xFF, 0x7F):  # null, undefined, min/max key
            return None, p
        if t == 0x10:
            need(4)
            return _I32.unpack_from(self.b, p)[0], p + 4
        if t in (0x11, 0x12):
            need(8)
            return struct.unpack_from("<q" if t == 0x12 else "<Q", self.b, p)[0], p + 8
        if t == 0x13:
            need(16)
            return bytes(self.b[p : p + 16]), p + 16
        raise self.fail(f"unknown BSON element type {t:#04x}", path)


def decode_bson(data: bytes, file: str | None = None) -> dict:
    """Decode one BSON document that must span ``data`` exactly."""
    d = _Decoder(data, file)
    size = d.i32(0, len(data), "")
    if size != len(data):
        raise d.fail(f"BSON document size {size} != file size {len(data)} (truncated or corrupted)", "bson")
    return d.document(0, len(data), "", 0)
