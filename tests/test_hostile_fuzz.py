"""Property-based fuzz of every reader (issue 28): ≥ 10 000 cases per reader under ``-m fuzz`` (``make fuzz``).

Readers: map difficulty files v2, v3, v4 (``load_beatmap`` on the shared maps' Easy files, mutated as JSON trees
and as bytes), BSOR (``parse_bsor``: header field edits, byte edits, truncation, insertion on a synthetic file and
a real one), XROR (``parse_xror``: byte edits, truncation with the size field fixed, edited documents), map zips
(``extract_zip`` + ``read_map`` on zips built from hostile member lists, and byte-mutated good zips) and score
tables (``load_scores`` on CSV text from hostile cells, with an oracle: a table whose cells are all valid must
load, one with any invalid cell must be refused). Every case must succeed or raise a PspError subclass; anything
else escaping is a bug. Hypothesis runs derandomised without a database, so every run sees the same cases.

``PSP_FUZZ_EXAMPLES=N`` sets the cases per reader of the fuzz tests (default 10 000); the ``*_smoke`` tests run
the same bodies on 5 cases each in the default suite. Readers that need the shared data skip without it.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import struct
import warnings
import zipfile

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from bson_fixtures import encode_bson, trimmed_xror_doc  # noqa: E402
from conftest import real_data_dir  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from test_hostile_replays import bsor as synthetic_bsor  # noqa: E402

from generator.beatmap.load import load_beatmap  # noqa: E402
from generator.errors import PspError, TableError  # noqa: E402
from generator.ingest.maps import FoundMap, extract_zip, read_map  # noqa: E402
from generator.replay.bsor_reader import parse_bsor  # noqa: E402
from generator.replay.xror_reader import parse_xror  # noqa: E402
from psp.tables import load_scores  # noqa: E402

FUZZ_EXAMPLES = int(os.environ.get("PSP_FUZZ_EXAMPLES", "10000"))
SMOKE_EXAMPLES = 5
MAPS = {
    "v2": ("naughty-little-demon", "EasyStandard.dat"),
    "v3": ("i-bet-youll-forget", "EasyStandard.dat"),
    "v4": ("test-track-v4", "EasyStandard.dat"),
}
V4_EXTRA = ("AudioData.dat", "Lightshow.dat")


def _settings(n: int):
    return settings(
        max_examples=n, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck)
    )


def psp_only(fn, *args, **kw):
    """fn's result, or None when it raised a PspError (with a message); any other exception fails the test."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fn(*args, **kw)
    except PspError as exc:
        assert str(exc)
        return None


# ---------------------------------------------------------------- shared mutation strategies

HOSTILE_NUMBERS = [
    0,
    -1,
    1,
    2**31,
    -(2**31) - 1,
    2**63,
    10**30,
    1e308,
    -1e308,
    1e-320,
    0.5,
    -0.0,
    float("nan"),
    float("inf"),
    float("-inf"),
]
json_leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.sampled_from(HOSTILE_NUMBERS),
    st.integers(-5, 12),
    st.floats(allow_nan=True),
    st.text(max_size=8),
)
json_value = st.recursive(
    json_leaf,
    lambda c: st.one_of(st.lists(c, max_size=3), st.dictionaries(st.text(max_size=4), c, max_size=3)),
    max_leaves=6,
)


def _nodes(tree, path=()):
    yield path, tree
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _nodes(v, path + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _nodes(v, path + (i,))


@st.composite
def mutated_tree(draw, tree):
    """A deep copy of ``tree`` with 1-4 edits: a node replaced, deleted, or a list element duplicated."""
    tree = json.loads(json.dumps(tree))
    for _ in range(draw(st.integers(1, 4))):
        nodes = [p for p, _ in _nodes(tree) if p]
        if not nodes:
            break
        path = nodes[draw(st.integers(0, len(nodes) - 1))]
        parent = tree
        for k in path[:-1]:
            parent = parent[k]
        op = draw(st.sampled_from(["replace", "replace", "delete", "dup"]))
        if op == "replace":
            parent[path[-1]] = draw(json_value)
        elif op == "delete":
            del parent[path[-1]]
        elif isinstance(parent, list):
            parent.insert(path[-1], json.loads(json.dumps(parent[path[-1]])))
    return tree


@st.composite
def mutated_bytes(draw, data: bytes):
    """Byte edits, a truncation, or an insertion of ``data``."""
    b = bytearray(data)
    kind = draw(st.sampled_from(["edit", "edit", "truncate", "insert"]))
    if kind == "truncate":
        return bytes(b[: draw(st.integers(0, len(b) - 1))])
    if kind == "insert":
        at = draw(st.integers(0, len(b)))
        return bytes(b[:at]) + draw(st.binary(min_size=1, max_size=16)) + bytes(b[at:])
    for _ in range(draw(st.integers(1, 8))):
        b[draw(st.integers(0, len(b) - 1))] = draw(st.integers(0, 255))
    return bytes(b)


# ---------------------------------------------------------------- maps v2 / v3 / v4


@pytest.fixture(scope="module")
def map_templates(real_data, tmp_path_factory):
    out = {}
    for version, (folder, diff) in MAPS.items():
        src = real_data / "maps" / folder
        dst = tmp_path_factory.mktemp(f"fuzz-{version}")
        for name in ("Info.dat", diff) + (V4_EXTRA if version == "v4" else ()):
            if (src / name).exists():
                shutil.copy(src / name, dst / name)
        raw = (dst / diff).read_bytes()
        assert load_beatmap(dst, "Easy").notes is not None  # the template itself loads
        out[version] = (dst, diff, raw, json.loads(raw))
    return out


def map_case(map_templates, version, data):
    folder, diff, raw, tree = map_templates[version]
    if data.draw(st.booleans()):
        body = json.dumps(data.draw(mutated_tree(tree)), allow_nan=True).encode()
    else:
        body = data.draw(mutated_bytes(raw))
    (folder / diff).write_bytes(body)
    bm = psp_only(load_beatmap, folder, "Easy")
    if bm is not None:
        assert np.isfinite(bm.notes.time).all()
    (folder / diff).write_bytes(raw)


# ---------------------------------------------------------------- BSOR


@pytest.fixture(scope="module")
def bsor_inputs():
    out = [synthetic_bsor(n_frames=30)]
    small = real_data_dir() / "replays" / "naughty-little-demon-easy.bsor"
    if small.exists():
        out.append(small.read_bytes())
    return out


def bsor_case(bsor_inputs, data):
    base = bsor_inputs[data.draw(st.integers(0, len(bsor_inputs) - 1))]
    if data.draw(st.integers(0, 3)) == 0:  # a header field: any int32 at any 4-byte-aligned spot
        b = bytearray(base)
        at = data.draw(st.integers(0, min(len(b), 400) - 4))
        struct.pack_into("<i", b, at, data.draw(st.sampled_from([-1, 0, 2**31 - 1, 2**30, 10**9, 92, 16])))
        case = bytes(b)
    else:
        case = data.draw(mutated_bytes(base))
    rec = psp_only(parse_bsor, case, "fuzz.bsor")
    if rec is not None:
        assert rec.poses.shape == (rec.n_frames, 3, 7) and np.isfinite(rec.poses).all()


# ---------------------------------------------------------------- XROR


@pytest.fixture(scope="module")
def xror_input(real_data):
    doc = trimmed_xror_doc(real_data / "replays" / "jungle-fury-expertplus.xror", 60, 4)
    return doc, encode_bson(doc)


def xror_case(xror_input, data):
    doc, raw = xror_input
    kind = data.draw(st.integers(0, 2))
    if kind == 0:
        case = data.draw(mutated_bytes(raw))
    elif kind == 1:  # truncated, the size field rewritten to match
        b = bytearray(raw[: data.draw(st.integers(5, len(raw) - 1))] + b"\0")
        struct.pack_into("<i", b, 0, len(b))
        case = bytes(b)
    else:
        meta = {k: v for k, v in doc.items() if not isinstance(v, (bytes, bytearray))}
        edited = data.draw(mutated_tree(json.loads(json.dumps(meta, default=str))))
        case = encode_bson(
            {**{k: v for k, v in doc.items() if isinstance(v, (bytes, bytearray))}, **edited}
            if isinstance(edited, dict)
            else doc
        )
    rec = psp_only(parse_xror, case, "fuzz.xror")
    if rec is not None:
        assert np.isfinite(rec.poses).all()


# ---------------------------------------------------------------- zips

INFO = json.dumps(
    {
        "_version": "2.0.0",
        "_songName": "x",
        "_beatsPerMinute": 120,
        "_difficultyBeatmapSets": [
            {
                "_beatmapCharacteristicName": "Standard",
                "_difficultyBeatmaps": [
                    {
                        "_difficulty": "Easy",
                        "_difficultyRank": 1,
                        "_beatmapFilename": "EasyStandard.dat",
                        "_noteJumpMovementSpeed": 10,
                    }
                ],
            }
        ],
    }
).encode()
EASY = b'{"_version":"2.0.0","_notes":[{"_time":1,"_lineIndex":1,"_lineLayer":0,"_type":0,"_cutDirection":1}]}'
NAMES = [
    "Info.dat",
    "info.dat",
    "EasyStandard.dat",
    "easystandard.dat",
    "../x.dat",
    "/abs.dat",
    "a/../../b.dat",
    "C:/w.dat",
    "..\\w.dat",
    "sub/Info.dat",
    "sub/EasyStandard.dat",
    "song.egg",
    "cover.jpg",
    "d/",
    "x" * 300 + ".dat",
    "Info.dat/x.dat",
    "ünïcode.dat",
    "a//b.dat",
    "./Info.dat",
    " .dat",
]


@st.composite
def zip_bytes(draw):
    if draw(st.integers(0, 3)) == 0:  # a good zip, byte-mutated
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("Info.dat", INFO)
            zf.writestr("EasyStandard.dat", EASY)
        return draw(mutated_bytes(buf.getvalue()))
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with zipfile.ZipFile(buf, "w") as zf:
            for _ in range(draw(st.integers(0, 6))):
                zi = zipfile.ZipInfo("x")
                zi.filename = draw(st.sampled_from(NAMES))
                zi.compress_type = draw(
                    st.sampled_from([zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA])
                )
                if draw(st.integers(0, 9)) == 0:
                    zi.external_attr = 0o120777 << 16  # a symlink
                body = draw(st.sampled_from([INFO, EASY, b"", b"{", b"\0" * 64, b"[]"]))
                zf.writestr(zi, body)
    return buf.getvalue()


def zip_case(tmp, data):
    z = tmp / "f.zip"
    z.write_bytes(data.draw(zip_bytes()))
    scratch = tmp / "scratch"
    folder = psp_only(extract_zip, z, scratch)
    if folder is not None:
        assert scratch.resolve() in [folder.resolve(), *folder.resolve().parents]
        psp_only(read_map, FoundMap(z, folder, "f"))
    outside = {p.name for p in tmp.iterdir()} - {"f.zip", "scratch"}
    assert not outside, f"extraction wrote outside the scratch folder: {outside}"
    shutil.rmtree(scratch, ignore_errors=True)


# ---------------------------------------------------------------- score tables

GOOD_IDS = ["p1", "007", "76561198000000001", "ü-ñ", "NA", "None", "a b", "x,y", 'q"t']
BAD_IDS = ["", "   ", "a" * 300, "a\x01b", "t\tab"]
GOOD_SCORES = ["0.5", "1", "0", "1e-3", "0.999999", "1.0", "0.25"]
BAD_SCORES = ["nan", "NaN", "inf", "-inf", "-0.1", "1.5", "abc", "", "True", "0x1", "1e400", "2"]
GOOD_SOURCES = ["human", "K", "P"]
BAD_SOURCES = ["robot", "", "Human", "oracle"]


@st.composite
def table_text(draw):
    """(CSV text, whether it must load)."""
    n = draw(st.integers(1, 12))
    bad_at = draw(st.one_of(st.none(), st.integers(0, n - 1)))
    bad_col = draw(st.integers(0, 3))
    rows = []
    for i in range(n):
        cells = [
            draw(st.sampled_from(GOOD_IDS)),
            draw(st.sampled_from(GOOD_IDS)),
            draw(st.sampled_from(GOOD_SCORES)),
            draw(st.sampled_from(GOOD_SOURCES)),
        ]
        if i == bad_at:
            pool = (BAD_IDS, BAD_IDS, BAD_SCORES, BAD_SOURCES)[bad_col]
            cells[bad_col] = draw(st.sampled_from(pool))
        rows.append(cells)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["player_id", "map_id", "score", "source"])
    w.writerows(rows)
    return buf.getvalue(), bad_at is None


def table_case(tmp, data):
    text, valid = data.draw(table_text())
    path = tmp / "t.csv"
    if data.draw(st.integers(0, 4)) == 0:  # raw bytes mutated: anything but a crash is fine
        path.write_bytes(data.draw(mutated_bytes(text.encode())))
        t = psp_only(load_scores, path)
    else:
        path.write_text(text, encoding="utf-8")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t = load_scores(path)
        except TableError as exc:
            assert not valid, f"a valid table was refused: {exc}\n{text}"
            return
        assert valid, f"a table with an invalid cell loaded:\n{text}"
    if t is not None:
        f = t.frame
        assert f.score.between(0, 1).all() and np.isfinite(f.score).all()
        assert (f.player_id.str.len() > 0).all() and not f.duplicated(["player_id", "map_id", "source"]).any()


# ---------------------------------------------------------------- the tests


def _kinds():
    def maps(version):
        def body(map_templates, data):
            map_case(map_templates, version, data)

        return body, "map_templates"

    return {
        "map_v2": maps("v2"),
        "map_v3": maps("v3"),
        "map_v4": maps("v4"),
        "bsor": (bsor_case, "bsor_inputs"),
        "xror": (xror_case, "xror_input"),
        "zip": (zip_case, "tmp_path_factory"),
        "table": (table_case, "tmp_path_factory"),
    }


def _make(body, fixture: str, n: int):
    if fixture == "tmp_path_factory":

        @_settings(n)
        @given(data=st.data())
        def test(tmp_path_factory, data):
            tmp = tmp_path_factory.getbasetemp() / "fuzz-case"
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir()
            body(tmp, data)

        return test

    @_settings(n)
    @given(data=st.data())
    def test(request, data):
        body(request.getfixturevalue(fixture), data)

    return test


for _name, (_body, _fixture) in _kinds().items():
    globals()[f"test_fuzz_{_name}"] = pytest.mark.fuzz(
        pytest.mark.slow(pytest.mark.timeout(7200)(_make(_body, _fixture, FUZZ_EXAMPLES)))
    )
    globals()[f"test_fuzz_{_name}_smoke"] = _make(_body, _fixture, SMOKE_EXAMPLES)
del _name, _body, _fixture
