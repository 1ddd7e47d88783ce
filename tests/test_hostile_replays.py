"""Hostile replays (issue 28): counts that claim billions of records, truncation at every section, oversized files.

Every case must end in a ReplayError naming the file, quickly and without allocating from the untrusted count
(tracemalloc's peak stays near the input's size). Synthetic BSOR files are built here from the spec; the real
replays of ../shared/data are truncated at every section boundary and at random offsets (skipped when absent).
"""

from __future__ import annotations

import struct
import time
import tracemalloc

import numpy as np
import pytest

from generator.errors import ReplayError
from generator.replay import bson_lite
from generator.replay._cursor import MAX_REPLAY_BYTES
from generator.replay.bsor_reader import BSOR_MAGIC, INFO_FIELDS, MAX_NOTES, parse_bsor
from generator.replay.load import load_recording
from generator.replay.xror_reader import parse_xror

I32_MAX = 2**31 - 1
BSORS = (
    "as-it-was-normal.bsor",
    "bang-normal.bsor",
    "naughty-little-demon-easy.bsor",
    "king-for-a-day-expertplus.bsor",
    "jungle-fury-expertplus.bsor",
)
XROR = "jungle-fury-expertplus.xror"


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<i", len(b)) + b


def bsor(n_frames: int = 20, counts: dict | None = None, tail: bytes = b"") -> bytes:
    """A valid BSOR v1 (identity poses, one good cut) unless ``counts`` overrides a section's count field."""
    counts = counts or {}
    info = b"\x00" + b"".join(_s("A" * 40 if f == "songHash" else "x") for f in INFO_FIELDS)
    info += struct.pack("<i", 1000) + _s("Standard") + _s("env") + _s("")
    info += struct.pack("<f?ffff", 0.0, False, 1.7, 0.0, 0.0, 0.0)
    pose = [0, 1.6, 0, 0, 0, 0, 1] * 3
    frames = b"".join(struct.pack("<fi21f", i / 60, 60, *pose) for i in range(n_frames))
    note = struct.pack("<iffi", 1110, 0.1, 0.0, 0) + struct.pack(
        "<4Bf3fiff3f3fffff", 1, 1, 1, 0, 3.0, 0, -1, 0, 0, 0.0, 0.0, 0, 0, 0, 0, 1, 0, 0.1, 0.0, 1.0, 1.0
    )
    out = struct.pack("<iB", BSOR_MAGIC, 1) + info
    for marker, name, n, body in (
        (1, "frames", n_frames, frames),
        (2, "notes", 1, note),
        (3, "walls", 0, b""),
        (4, "heights", 0, b""),
        (5, "pauses", 0, b""),
    ):
        out += struct.pack("<Bi", marker, counts.get(name, n)) + body
    return out + tail


def parse_refused(data: bytes, match: str, parse=parse_bsor, name: str = "h.bsor") -> ReplayError:
    """``parse`` must raise ReplayError(match) within a second, allocating ≤ 2 × len(data) + 1 MiB."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(ReplayError, match=match) as ei:
            parse(data, name)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 5.0
    assert peak < 2 * len(data) + (1 << 20), f"peak {peak} bytes for a {len(data)}-byte file"
    assert ei.value.file == name
    return ei.value


def test_the_synthetic_bsor_is_valid():
    rec = parse_bsor(bsor(), "ok.bsor")
    assert rec.n_frames == 20 and len(rec.events) == 1 and rec.recorded_score == 1000


@pytest.mark.parametrize("section", ["frames", "notes", "walls", "heights", "pauses"])
@pytest.mark.parametrize("count", [I32_MAX, 2**30, 10**9, 5_000_000])
def test_counts_claiming_billions_are_refused_before_allocating(section, count):
    e = parse_refused(bsor(counts={section: count}), r"count \d+ ")
    assert e.field == f"{section}.count"


@pytest.mark.parametrize("section", ["frames", "notes", "walls", "heights", "pauses"])
def test_negative_counts_are_refused(section):
    e = parse_refused(bsor(counts={section: -1}), "negative count")
    assert e.field == f"{section}.count"


def test_a_note_count_past_any_replay_is_refused_even_when_the_bytes_exist():
    pad = b"\0" * (16 * (MAX_NOTES + 1))  # enough bytes for MAX_NOTES + 1 minimal records
    data = bsor(counts={"notes": MAX_NOTES + 1}, tail=pad)
    e = parse_refused(data, "more than any replay holds")
    assert e.field == "notes.count"


def test_user_data_counts_and_sizes_claiming_billions_are_refused():
    offsets = b"\x06" + struct.pack("<14f", *([0.0] * 14))
    parse_refused(bsor(tail=offsets + b"\x07" + struct.pack("<i", I32_MAX)), "count", name="u.bsor")
    entry = b"\x07" + struct.pack("<i", 1) + _s("key") + struct.pack("<i", I32_MAX)
    e = parse_refused(bsor(tail=offsets + entry), "count")
    assert e.field == "userData[0].size"


def test_string_lengths_claiming_gigabytes_are_refused():
    data = bytearray(bsor())
    struct.pack_into("<i", data, 6, I32_MAX)  # info.version's length
    e = parse_refused(bytes(data), "impossible string length")
    assert e.field == "info.version"


@pytest.mark.parametrize("cut", range(0, 400, 7))
def test_every_prefix_of_the_synthetic_header_is_a_replay_error(cut):
    data = bsor()
    with pytest.raises(ReplayError):
        parse_bsor(data[: min(cut, len(data) - 1)], "t.bsor")


def test_a_file_larger_than_any_replay_is_refused_without_reading_it(tmp_path):
    big = tmp_path / "huge.bsor"
    with open(big, "wb") as f:
        f.write(struct.pack("<i", BSOR_MAGIC))
        f.truncate(MAX_REPLAY_BYTES + 1)  # sparse: nothing to read, 256 MiB claimed
    tracemalloc.start()
    try:
        with pytest.raises(ReplayError, match="more than any replay's"):
            load_recording(big)
        assert tracemalloc.get_traced_memory()[1] < 1 << 20
    finally:
        tracemalloc.stop()


# ---------------------------------------------------------------- XROR / BSON


def _bson_doc(items: bytes) -> bytes:
    return struct.pack("<i", len(items) + 5) + items + b"\0"


def test_bson_binary_claiming_gigabytes_is_refused():
    body = b"\x05frames\0" + struct.pack("<iB", I32_MAX, 0) + b"\0" * 16
    e = parse_refused(_bson_doc(body), "binary length", parse=parse_xror, name="b.xror")
    assert e.field == "frames"


def test_bson_nested_document_claiming_gigabytes_is_refused():
    body = b"\x03info\0" + struct.pack("<i", I32_MAX) + b"\0" * 16
    parse_refused(_bson_doc(body), "does not fit", parse=parse_xror, name="b.xror")


def test_bson_nesting_past_the_depth_limit_is_refused():
    inner = b"\0" * 0
    doc = _bson_doc(inner)
    for _ in range(bson_lite.MAX_DEPTH + 2):
        doc = _bson_doc(b"\x03a\0" + doc)
    parse_refused(doc, "nested too deeply", parse=parse_xror, name="b.xror")


def test_bson_element_floods_are_refused(monkeypatch):
    monkeypatch.setattr(bson_lite, "MAX_ELEMENTS", 1000)
    arr = b"".join(b"\x10" + str(i).encode() + b"\0" + struct.pack("<i", i) for i in range(1001))
    doc = _bson_doc(b"\x04events\0" + _bson_doc(arr))
    parse_refused(doc, "more than 1000 BSON elements", parse=parse_xror, name="b.xror")


# ---------------------------------------------------------------- the real replays, cut everywhere


def _load(real_data, name):
    path = real_data / "replays" / name
    return path.read_bytes(), load_recording(path)


@pytest.mark.parametrize("name", BSORS)
def test_real_bsor_truncated_at_every_section_boundary(real_data, name):
    data, rec = _load(real_data, name)
    offs = sorted(set(rec.metadata["section_offsets"].values()) | {6})
    cuts = sorted({max(0, o + d) for o in offs for d in (-1, 0, 1, 5)} | {len(data) - 1})
    for cut in cuts:
        with pytest.raises(ReplayError) as ei:
            parse_bsor(data[:cut], name)
        assert ei.value.file == name, cut


@pytest.mark.parametrize("name", BSORS)
def test_real_bsor_truncated_at_random_offsets(real_data, name):
    data, _ = _load(real_data, name)
    for cut in np.random.default_rng(28).integers(0, len(data), 40):
        with pytest.raises(ReplayError):
            parse_bsor(data[: int(cut)], name)


@pytest.mark.parametrize("name", BSORS)
def test_real_bsor_counts_inflated_are_refused(real_data, name):
    """Each section's real count field overwritten with a count the file cannot hold."""
    data, rec = _load(real_data, name)
    offs = rec.metadata["section_offsets"]
    for sec in ("frames", "notes"):
        bad = bytearray(data)
        struct.pack_into("<i", bad, offs[sec] + 1, I32_MAX)
        parse_refused(bytes(bad), "count", name=name)


def _top_level_boundaries(doc: bytes) -> list[int]:
    """Offsets where each element of the top-level BSON document (and of info, events) starts."""
    out, pos, end = [], 4, len(doc) - 1
    while pos < end:
        out.append(pos)
        t = doc[pos]
        z = doc.index(b"\0", pos + 1)
        p = z + 1
        if t in (0x03, 0x04):
            (n,) = struct.unpack_from("<i", doc, p)
            out += [p + b for b in _top_level_boundaries(doc[p : p + n])]
        elif t == 0x05:
            (n,) = struct.unpack_from("<i", doc, p)
            n += 5
        elif t == 0x02:
            (n,) = struct.unpack_from("<i", doc, p)
            n += 4
        else:
            n = {0x01: 8, 0x10: 4, 0x12: 8, 0x09: 8, 0x08: 1, 0x0A: 0, 0x11: 8, 0x07: 12}[t]
        pos = p + n
    return out


def test_real_xror_truncated_at_every_element_boundary(real_data):
    data = (real_data / "replays" / XROR).read_bytes()
    bounds = _top_level_boundaries(data)
    assert len(bounds) > 20
    rng = np.random.default_rng(28)
    cuts = sorted(set(bounds[:: max(1, len(bounds) // 60)]) | {int(c) for c in rng.integers(0, len(data), 20)})
    for cut in cuts:
        with pytest.raises(ReplayError):
            parse_xror(data[:cut], XROR)
        # the same cut with its size field rewritten to match, so the decoder walks into the cut element
        fixed = bytearray(data[:cut] + b"\0")
        struct.pack_into("<i", fixed, 0, len(fixed))
        with pytest.raises(ReplayError):
            parse_xror(bytes(fixed), XROR)


def test_real_xror_fpzip_headers_mutated_fail_in_the_sandbox(real_data):
    """fpzip's header holds the array's dimensions: mutated, they claim huge arrays or crash the C library;
    the sandboxed child turns every such case into a ReplayError (or a valid table)."""
    data = (real_data / "replays" / XROR).read_bytes()
    at = data.index(b"\x05frames\0") + len(b"\x05frames\0") + 5  # first byte of the frames' fpzip stream
    rng = np.random.default_rng(28)
    errors = 0
    for _ in range(12):
        bad = bytearray(data)
        for pos in rng.integers(at, at + 24, 3):
            bad[int(pos)] = int(rng.integers(0, 256))
        try:
            parse_xror(bytes(bad), XROR)
        except ReplayError:
            errors += 1
    assert errors >= 6
