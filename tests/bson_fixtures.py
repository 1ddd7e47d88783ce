"""BSON encoding for test fixtures (the library only decodes): edited XROR documents are re-encoded with it."""

from __future__ import annotations

import math
import struct


def encode_bson(doc: dict) -> bytes:
    """A small BSON encoder: int32/int64/double by size, strings, bytes, documents, arrays, null."""

    def elem(k: str, v) -> bytes:
        key = k.encode("utf-8", "surrogatepass") + b"\x00"
        if isinstance(v, bool):
            return b"\x08" + key + (b"\x01" if v else b"\x00")
        if isinstance(v, int):
            if -(2**31) <= v < 2**31:
                return b"\x10" + key + struct.pack("<i", v)
            if -(2**63) <= v < 2**63:
                return b"\x12" + key + struct.pack("<q", v)
            return (
                b"\x01" + key + struct.pack("<d", float(v) if abs(v) < 10**308 else (math.inf if v > 0 else -math.inf))
            )
        if isinstance(v, float):
            return b"\x01" + key + struct.pack("<d", v)
        if isinstance(v, str):
            s = v.encode("utf-8", "surrogatepass") + b"\x00"
            return b"\x02" + key + struct.pack("<i", len(s)) + s
        if isinstance(v, (bytes, bytearray)):
            return b"\x05" + key + struct.pack("<i", len(v)) + b"\x00" + bytes(v)
        if isinstance(v, dict):
            return b"\x03" + key + encode_bson(v)
        if isinstance(v, list):
            return b"\x04" + key + encode_bson({str(i): x for i, x in enumerate(v)})
        if v is None:
            return b"\x0a" + key
        raise TypeError(type(v))

    body = b"".join(elem(str(k), v) for k, v in doc.items())
    return struct.pack("<i", len(body) + 5) + body + b"\x00"


def plain(v):
    import datetime as dt

    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, list):
        return [plain(x) for x in v]
    if isinstance(v, dt.datetime):
        return int(v.timestamp())
    return v


def trimmed_xror_doc(path, n_frames: int, n_events: int) -> dict:
    """An XROR recording's document cut to its first ``n_frames`` frames and ``n_events`` events per event
    stream (a small, valid fixture made from a real file)."""
    import fpzip
    import numpy as np

    from generator.replay.bson_lite import decode_bson

    doc = plain(decode_bson(open(path, "rb").read()))
    fr = fpzip.decompress(doc["frames"])[0, 0, :n_frames]
    doc["frames"] = fpzip.compress(np.ascontiguousarray(fr, np.float32))
    for ev in doc["events"]:
        if "floatData" in ev:
            a = fpzip.decompress(ev["floatData"])[0, 0, :n_events]
            ev["floatData"] = fpzip.compress(np.ascontiguousarray(a, np.float32))
            if "otherData" in ev:
                ev["otherData"] = ev["otherData"][:n_events]
    return doc
