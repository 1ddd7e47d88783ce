"""Property tests: truncated or byte-mutated BSOR/XROR files raise ReplayError and nothing else.

Small files keep this fast: a BSOR cut down from a real one (first 60 frames, first 6 notes) and an
XROR re-encoded from the real jungle-fury XROR (first 120 frames, its event tables trimmed).
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from bson_fixtures import encode_bson, trimmed_xror_doc  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from generator.errors import ReplayError  # noqa: E402
from generator.replay import normalise, pose_features, read_bsor, resample  # noqa: E402
from generator.replay.bsor_reader import parse_bsor  # noqa: E402
from generator.replay.load import sniff  # noqa: E402
from generator.replay.xror_reader import parse_xror  # noqa: E402

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


# ---------------------------------------------------------------- small real-derived files


def small_bsor(path, n_frames=60, n_notes=6) -> bytes:
    data = path.read_bytes()
    rec = read_bsor(path)
    off = rec.metadata["section_offsets"]
    frames = data[off["frames"] + 5 : off["frames"] + 5 + 92 * n_frames]
    pos = off["notes"] + 5
    for ty in rec.events.event_type[:n_notes]:
        pos += 16 + (72 if ty <= 1 else 0)
    notes = data[off["notes"] + 5 : pos]
    return (
        data[: off["frames"]]
        + b"\x01"
        + struct.pack("<i", n_frames)
        + frames
        + b"\x02"
        + struct.pack("<i", n_notes)
        + notes
        + data[off["walls"] :]
    )


def small_xror(path, n_frames=120, n_events=4) -> bytes:
    doc = trimmed_xror_doc(path, n_frames, n_events)
    return encode_bson(doc)


@pytest.fixture(scope="module")
def bsor_small(real_data):
    return small_bsor(real_data / "replays" / "naughty-little-demon-easy.bsor")


@pytest.fixture(scope="module")
def xror_small(real_data):
    return small_xror(real_data / "replays" / "jungle-fury-expertplus.xror")


def test_small_files_are_valid(bsor_small, xror_small):
    b = parse_bsor(bsor_small, "small.bsor")
    assert (b.n_frames, len(b.events)) == (59, 6)  # frame 0 is the untracked one, dropped
    x = parse_xror(xror_small, "small.xror")
    assert x.n_frames == 119 and len(x.events) == 4 + 2 + 2  # gc, bc, m tables trimmed to ≤ 4 rows
    assert sniff(bsor_small) == "bsor" and sniff(xror_small) == "xror"


def _only_replay_errors(parse, data: bytes, name: str) -> None:
    try:
        rec = parse(data, name)
    except ReplayError as e:
        assert e.file == name and str(e)
        return
    # a mutation that still parses must still give a well-formed recording
    assert rec.poses.shape == (rec.n_frames, 3, 7) and np.isfinite(rec.poses).all()
    assert np.isfinite(rec.times).all()
    try:  # and everything downstream of a reader also fails only with ReplayError
        out = resample(rec)
        pose_features(normalise(out) if rec.height > 0 else out)
    except ReplayError:
        pass


# ---------------------------------------------------------------- BSOR


@SETTINGS
@given(cut=st.integers(min_value=0))
def test_bsor_truncation(bsor_small, cut):
    cut %= len(bsor_small)
    with pytest.raises(ReplayError):  # every strict prefix is missing required sections
        parse_bsor(bsor_small[:cut], "t.bsor")


@SETTINGS
@given(edits=st.lists(st.tuples(st.integers(min_value=0), st.integers(0, 255)), min_size=1, max_size=8))
def test_bsor_byte_mutations(bsor_small, edits):
    data = bytearray(bsor_small)
    for pos, val in edits:
        data[pos % len(data)] = val
    _only_replay_errors(parse_bsor, bytes(data), "m.bsor")


@SETTINGS
@given(pos=st.integers(min_value=0), chunk=st.binary(min_size=1, max_size=16))
def test_bsor_insertions(bsor_small, pos, chunk):
    pos %= len(bsor_small)
    _only_replay_errors(parse_bsor, bsor_small[:pos] + chunk + bsor_small[pos:], "i.bsor")


# ---------------------------------------------------------------- XROR


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(min_value=0))
def test_xror_truncation(xror_small, cut):
    cut %= len(xror_small)
    with pytest.raises(ReplayError):
        parse_xror(xror_small[:cut], "t.xror")


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.integers(min_value=0), st.integers(0, 255)), min_size=1, max_size=8))
def test_xror_byte_mutations(xror_small, edits):
    data = bytearray(xror_small)
    for pos, val in edits:
        data[pos % len(data)] = val
    _only_replay_errors(parse_xror, bytes(data), "m.xror")


@settings(max_examples=50, deadline=None)
@given(data=st.binary(max_size=300))
def test_random_bytes(data):
    _only_replay_errors(parse_bsor, data, "r.bsor")
    _only_replay_errors(parse_xror, data, "r.xror")
