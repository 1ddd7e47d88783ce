"""Fuzzing ``psp ingest`` (issue 13, "Bad input"): mutated replays, map JSONs and zips raise only psp's errors.

Real inputs from ``../shared/data`` are mutated by hypothesis and fed through ingest's own per-file functions
(``score_replay`` — read, check, match, score one replay —, ``read_map``/``read_info``/``load_beatmap`` for map
folders, ``extract_zip`` + ``read_map`` for zips) and, for a share of the examples, through the whole
``psp.ingest.ingest``. Every example must either succeed, return a skip reason, or raise a
``generator.errors.PspError`` subclass; anything else escaping is a bug. Full ingests must leave nothing
half-written (no temporary files; a manifest only beside the tables and play files it names).

The slow tests (``-m slow``) run ≥ 10 000 examples in all (see ``SLOW_EXAMPLES``); the ``*_smoke`` tests run
the same bodies on a few examples each in the default suite. Hypothesis runs derandomised with no example
database, so CI sees the same examples every run (``--hypothesis-show-statistics`` shows how far examples got:
refused, skipped with which reason, or scored). ``PSP_FUZZ_SMOKE=N`` runs N examples per smoke test instead of
7. Skips when the shared data is absent.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import struct
import tempfile
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from bson_fixtures import encode_bson, trimmed_xror_doc  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from generator.errors import PspError  # noqa: E402
from generator.ingest.maps import FoundMap, extract_zip, read_map  # noqa: E402

SMALL = "naughty-little-demon-easy.bsor"  # 21 notes: quick to score; its map is shared
SMALL_MAP = "naughty-little-demon"
MAP_SOURCES = {
    "naughty-little-demon": ("Info.dat", "EasyStandard.dat"),  # v2
    "i-bet-youll-forget": ("Info.dat", "EasyStandard.dat"),  # v3 difficulty
    "test-track-v4": ("Info.dat", "EasyStandard.dat"),
}  # v4 Info and difficulty

# examples per slow test; ≥ 10 000 in all
SLOW_EXAMPLES = {
    "bsor_bytes": 2000,
    "bsor_header": 1500,
    "xror_bytes": 800,
    "xror_doc": 800,
    "map_json": 2600,
    "zip": 2000,
    "full_ingest": 300,
}
SMOKE_EXAMPLES = int(os.environ.get("PSP_FUZZ_SMOKE", "7"))
assert sum(SLOW_EXAMPLES.values()) >= 10_000


def _settings(n: int):
    return settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        database=None,
        print_blob=True,
        suppress_health_check=list(HealthCheck),
    )


def _psp_only(fn, *args, **kw):
    """fn's result, or None when it raised a PspError; any other exception escapes (the test fails)."""
    try:
        return fn(*args, **kw)
    except PspError as exc:
        assert exc.problem and str(exc)
        return None


# ---------------------------------------------------------------- the real inputs, prepared once


def _small_xror(path: Path, song_hash: str, n_frames: int = 900, n_events: int = 40) -> dict:
    """The shared jungle-fury XROR cut to its first frames and events, retargeted at the small replay's map
    (song hash, Easy) so that mutated copies get past matching into scoring."""
    doc = trimmed_xror_doc(path, n_frames, n_events)
    act = doc["info"]["software"]["activity"]
    act.update(songHash=song_hash, difficulty="Easy", mode="Standard")
    return doc


def _bsor_spans(data: bytes, frames_at: int) -> list[tuple[str, int, int, str]]:
    """(field, offset, size, kind) of the BSOR info fields and the section counts; kind: str, i32, f32, u8."""
    from generator.replay.bsor_reader import INFO_FIELDS

    spans = [("magic", 0, 4, "i32"), ("version", 4, 1, "u8"), ("info.marker", 5, 1, "u8")]
    pos = 6

    def string(name):
        nonlocal pos
        (n,) = struct.unpack_from("<i", data, pos)
        spans.append((name, pos, 4 + n, "str"))
        pos += 4 + n

    for f in INFO_FIELDS:
        string(f"info.{f.rstrip('*')}")
    spans.append(("info.score", pos, 4, "i32"))
    pos += 4
    for f in ("mode", "environment", "modifiers"):
        string(f"info.{f}")
    spans.append(("info.jumpDistance", pos, 4, "f32"))
    spans.append(("info.leftHanded", pos + 4, 1, "u8"))
    pos += 5
    for f in ("height", "startTime", "failTime", "speed"):
        spans.append((f"info.{f}", pos, 4, "f32"))
        pos += 4
    assert pos == frames_at, (pos, frames_at)
    return spans


class Inputs:
    """Everything the examples read: bytes of real files and template map folders in a temp folder."""

    def __init__(self, real: Path, tmp: Path):
        from generator.replay.load import load_recording

        self.real, self.tmp = real, tmp
        self.bsor_path = real / "replays" / SMALL
        self.bsor = self.bsor_path.read_bytes()
        rec = load_recording(self.bsor_path)
        self.song_hash = rec.metadata["song_hash"]
        offs = rec.metadata["section_offsets"]
        self.bsor_anchors = sorted({0, 6, *(int(v) for v in offs.values()), len(self.bsor)})
        self.bsor_spans = _bsor_spans(self.bsor, int(offs["frames"]))
        for sec in ("frames", "notes", "walls", "heights", "pauses"):
            if sec in offs:
                self.bsor_spans.append((f"{sec}.marker", int(offs[sec]), 1, "u8"))
                self.bsor_spans.append((f"{sec}.count", int(offs[sec]) + 1, 4, "i32"))
        self.xror_doc = _small_xror(real / "replays" / "jungle-fury-expertplus.xror", self.song_hash)
        self.xror = encode_bson(self.xror_doc)
        # template map folders (copies, so examples can hard-link the files they leave alone)
        self.maps: dict[str, Path] = {}
        self.json: dict[tuple[str, str], object] = {}
        for name, files in MAP_SOURCES.items():
            dst = tmp / "maps" / name
            shutil.copytree(real / "maps" / name, dst)
            for p in dst.iterdir():
                p.chmod(0o644)
            self.maps[name] = dst
            for f in files:
                self.json[name, f] = json.loads((dst / f).read_text(encoding="utf-8"))
        self.small_map = self.maps[SMALL_MAP]
        self.catalog = {self.song_hash: str(self.small_map)}

    def write(self, data: bytes, suffix: str) -> Path:
        fd, p = tempfile.mkstemp(suffix=suffix, dir=self.tmp)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        return Path(p)

    def map_copy(self, name: str, changed: dict[str, bytes]) -> Path:
        """A new map folder: the template's files (hard links) with ``changed`` files replaced."""
        dst = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=self.tmp))
        for p in self.maps[name].iterdir():
            if p.name not in changed:
                os.link(p, dst / p.name)
        for f, b in changed.items():
            (dst / f).write_bytes(b)
        return dst


@pytest.fixture(scope="module")
def inputs(real_data, tmp_path_factory):
    return Inputs(real_data, tmp_path_factory.mktemp("fuzz"))


# ---------------------------------------------------------------- what every example checks


def check_replay(inputs: Inputs, data: bytes, suffix: str, catalog: dict[str, str] | None = None) -> dict | None:
    """Run one replay's bytes through ingest's per-file path; it may skip, never raise anything but PspError."""
    from psp.ingest import score_replay

    p = inputs.write(data, suffix)
    try:
        r = _psp_only(score_replay, str(p), inputs.catalog if catalog is None else catalog)
    finally:
        p.unlink()
    if r is None:
        hypothesis.event("replay: PspError")
        return None
    if "skip" in r:
        assert isinstance(r["skip"], str) and r["skip"]
        hypothesis.event(f"replay: skipped ({r['skip'].split(':')[0].split('(')[0].strip()[:40]})")
        return r
    hypothesis.event("replay: scored")
    # a play that is stored must be well formed: finite score and poses on a 60 Hz grid
    assert np.isfinite(r["score"]) and 0.0 <= r["score"] <= 1.0, r["score"]
    a = r["arrays"]
    assert a["poses"].ndim == 3 and a["poses"].shape[1:] == (3, 7) and np.isfinite(a["poses"]).all()
    assert a["times"].shape == a["poses"].shape[:1] and np.isfinite(a["times"]).all()
    assert a["outcome"].shape == a["swing"].shape == a["recorded"].shape
    return r


def check_map_folder(inputs: Inputs, folder: Path, replay: bool) -> None:
    """Read and hash a map folder as ingest does, load each difficulty, and (``replay``) score the small
    replay against it as if its hash matched."""
    from generator.beatmap import load_beatmap
    from generator.beatmap.info import read_info

    e = _psp_only(read_map, FoundMap(folder, folder, folder.name))
    hypothesis.event("map: not a map (MapError)" if e is None else "map: read and hashed")
    if e is None:
        return
    assert len(e.song_hash) == 40
    e.files()
    info = _psp_only(read_info, folder)
    if info is not None:
        for d in info.difficulties[:4]:
            bm = _psp_only(load_beatmap, folder, d.difficulty, d.characteristic)
            hypothesis.event("map: difficulty refused (MapError)" if bm is None else "map: difficulty loaded")
    if replay:
        p = inputs.bsor_path
        from psp.ingest import score_replay

        r = _psp_only(score_replay, str(p), {inputs.song_hash: str(folder)})
        if r is not None and "skip" not in r:
            assert np.isfinite(r["score"]) and 0.0 <= r["score"] <= 1.0, r["score"]


def check_zip(inputs: Inputs, z: Path, replay: bool) -> None:
    dest = Path(tempfile.mkdtemp(prefix="x-", dir=inputs.tmp))
    try:
        folder = _psp_only(extract_zip, z, dest)
        hypothesis.event("zip: refused (MapError)" if folder is None else "zip: extracted")
        if folder is not None:
            assert folder == dest or dest in folder.parents
            check_map_folder(inputs, folder, replay)
        # nothing was written outside the extraction folder
        for p in dest.rglob("*"):
            assert dest in p.resolve().parents
    finally:
        shutil.rmtree(dest, ignore_errors=True)


def check_full_ingest(inputs: Inputs, replays: list[Path], maps: list[Path]) -> None:
    """The whole ``ingest``: no error but psp's own, every input accounted for, nothing half-written."""
    import pandas as pd

    from psp.ingest import IngestRequest, ingest
    from psp.workspace import Workspace

    out = Path(tempfile.mkdtemp(prefix="ws-", dir=inputs.tmp)) / "ws"
    try:
        res = _psp_only(ingest, IngestRequest(replays, maps, out), progress=False)
        assert res is not None, "ingest raised a PspError for bad input files instead of skipping them"
        res.to_dict()
        hypothesis.event("ingest: plays ingested" if res.n_ingested else "ingest: nothing ingested")
        for r in res.rows:
            assert r.status in ("ingested", "present", "skipped") and (r.status != "skipped" or r.reason)
        assert {Path(r.file) for r in res.rows if r.kind == "replay"} >= set(replays)
        ws = Workspace.at(out)
        if out.exists():
            leftovers = [p for p in out.rglob("*") if p.name.endswith(".tmp") or p.name.startswith(".")]
            assert not leftovers, leftovers
        if not res.any_plays:
            assert not ws.manifest.exists()
        else:
            assert ws.manifest.exists() and ws.human_csv.exists() and ws.maps_csv.exists()
            index = pd.read_csv(ws.replay_index, dtype={"file_hash": str})
            assert len(index) == res.n_ingested
            for h in index["file_hash"]:
                assert (ws.replay_plays_dir / f"{h}.npz").is_file()
            for f in pd.read_csv(ws.maps_csv, dtype={"folder": str})["folder"]:
                assert (ws.replay_maps_dir / f).is_dir()
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)


# ---------------------------------------------------------------- mutation strategies


@st.composite
def byte_mutations(draw, data: bytes, anchors: list[int]) -> bytes:
    """Bit flips, byte sets, truncations, inserted / deleted / duplicated byte runs, near section borders or
    anywhere."""
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        if not b:
            break
        if draw(st.booleans()):
            pos = draw(st.sampled_from(anchors)) + draw(st.integers(-8, 64))
        else:
            pos = draw(st.integers(0, len(b) - 1))
        pos = min(max(pos, 0), len(b) - 1)
        # weighted towards edits that keep the layout, so that a good share still parses and gets scored
        op = draw(st.sampled_from(["flip"] * 4 + ["set"] * 2 + ["zero", "truncate", "insert", "delete", "dup"]))
        if op == "flip":
            b[pos] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            b[pos] = draw(st.integers(0, 255))
        elif op == "truncate":
            del b[pos:]
        elif op == "insert":
            b[pos:pos] = draw(st.binary(min_size=1, max_size=64))
        elif op == "delete":
            del b[pos : pos + draw(st.integers(1, 256))]
        elif op == "dup":
            n = draw(st.integers(1, 512))
            b[pos:pos] = b[pos : pos + n]
        else:
            n = draw(st.integers(1, 96))
            b[pos : pos + n] = bytes(len(b[pos : pos + n]))
    return bytes(b)


F32_EDGE = st.sampled_from(
    [0.0, -0.0, 1.0, -1.0, 0.5, 1.2, 5.0, 1e-45, -1e30, 1e30, 3.4e38, -3.4e38, math.nan, math.inf, -math.inf]
)
I32 = st.one_of(
    st.integers(-(2**31), 2**31 - 1), st.sampled_from([0, -1, 1, 2, 100, 101, 2**31 - 1, -(2**31), 2**20, 2**28])
)
WORDS = st.sampled_from(
    [
        "",
        "Easy",
        "Normal",
        "Hard",
        "Expert",
        "ExpertPlus",
        "Expert+",
        "easy",
        "Standard",
        "OneSaber",
        "NoArrows",
        "360Degree",
        "90Degree",
        "Lawless",
        "Legacy",
        "Lightshow",
        "FS",
        "SF",
        "SS",
        "NF",
        "DA,GN",
        "BE,IF",
        "DA,FS",
        ",,,",
        "custom_level_",
        "\x00",
        "..",
        "../../etc",
        "A" * 40,
        "z" * 41,
        "player-a",
        " ",
        "\u00e9\u4e2d\U0001f600",
    ]
)


@st.composite
def bsor_header_edits(draw, data: bytes, spans) -> bytes:
    """Edit 1–4 BSOR header fields or section counts: strings (text, junk, or just their length), ints,
    floats (NaN, ±inf, huge, negative), bools and markers."""
    chosen = draw(st.lists(st.sampled_from(range(len(spans))), min_size=1, max_size=4, unique=True))
    b = bytearray(data)
    for k in sorted(chosen, key=lambda k: -spans[k][1]):  # back to front: offsets stay valid
        name, off, size, kind = spans[k]
        if kind == "str":
            how = draw(st.sampled_from(["text", "word", "bytes", "length"]))
            if how == "length":
                new = struct.pack("<i", draw(I32)) + bytes(b[off + 4 : off + size])
            else:
                s = (
                    draw(st.text(max_size=60)).encode("utf-8", "surrogatepass")
                    if how == "text"
                    else draw(WORDS).encode()
                    if how == "word"
                    else draw(st.binary(max_size=60))
                )
                if name == "info.songHash" and draw(st.booleans()):
                    s = draw(st.sampled_from([b"custom_level_", b"", b"wip_"])) + s + bytes(b[off + 4 : off + size])
                new = struct.pack("<i", len(s)) + s
        elif kind == "i32":
            new = struct.pack("<i", draw(I32))
        elif kind == "f32":
            v = draw(st.one_of(F32_EDGE, st.floats(width=32)))
            new = struct.pack("<f", v)
        else:
            new = bytes([draw(st.integers(0, 255))])
        b[off : off + size] = new
    return bytes(b)


LEAF_JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=12),
    st.integers(-(2**70), 2**70),
    st.sampled_from(
        [
            0,
            -1,
            1,
            -1e308,
            1e308,
            2**63,
            -(2**63) - 1,
            10**400,
            -(10**400),
            1e-320,
            0.5,
            math.nan,
            math.inf,
            -math.inf,
            "",
            "NaN",
            "1e999",
            "Easy",
            "Standard",
            "..",
            "../x.dat",
            "/etc/passwd",
            "C:\\x",
            "Info.dat",
            "EasyStandard.dat",
            "a" * 300,
            "\x00",
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
)
JUNK = st.recursive(
    LEAF_JUNK, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=6), c, max_size=3), max_leaves=8
)


def _numeric_edit(draw, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return draw(LEAF_JUNK)
    try:
        f = float(v)
    except OverflowError:  # an int beyond floats' range (an earlier edit made it)
        f = math.inf if v > 0 else -math.inf
    big = int(f) * 10**30 if math.isfinite(f) else 10**400
    return draw(
        st.sampled_from(
            [
                -v,
                f * 1e12,
                f * 1e300 if f else 1e300,
                f + 0.5,
                big,
                math.nan,
                math.inf,
                -math.inf,
                -1,
                0,
                str(v),
                [v],
                {"v": v},
            ]
        )
    )


@st.composite
def tree_mutations(draw, tree, max_ops: int = 4):
    """1–max_ops edits at random paths of a JSON-like tree: drop a key or element, replace by a wrong type /
    huge / negative / NaN number / nested junk, empty or blow up a container (a copy; ``tree`` is kept)."""
    import copy

    t = copy.deepcopy(tree)
    for _ in range(draw(st.integers(1, max_ops))):
        parent, key, node = None, None, t
        for _depth in range(draw(st.integers(1, 6))):
            if isinstance(node, dict) and node:
                k = draw(st.sampled_from(sorted(node, key=str)))
            elif isinstance(node, list) and node:
                k = draw(st.integers(0, len(node) - 1))
            else:
                break
            parent, key, node = node, k, node[k]
        if parent is None:
            if draw(st.booleans()):
                t = draw(JUNK)
            continue
        op = draw(st.sampled_from(["drop", "junk", "number", "empty", "blow_up", "swap_type"]))
        if op == "drop":
            del parent[key]
        elif op == "junk":
            parent[key] = draw(JUNK)
        elif op == "number":
            parent[key] = _numeric_edit(draw, node)
        elif op == "empty":
            parent[key] = type(node)() if isinstance(node, (list, dict, str)) else None
        elif op == "blow_up":
            if isinstance(node, list) and node:
                parent[key] = node * draw(st.integers(2, 40))
            elif isinstance(node, str):
                parent[key] = node * draw(st.integers(2, 200))
            else:
                parent[key] = [node] * draw(st.integers(2, 50))
        else:
            parent[key] = (
                str(node)
                if not isinstance(node, str)
                else draw(st.sampled_from([0, 1.5, None, [node], {"x": node}, True]))
            )
    return t


def _dumps(obj) -> bytes:
    return json.dumps(obj, allow_nan=True, ensure_ascii=False).encode("utf-8", "surrogatepass")


@st.composite
def json_bytes(draw, tree) -> bytes:
    """A map JSON mutated as a tree, then (sometimes) as bytes: truncated, bit-flipped, BOM, UTF-16, junk."""
    b = _dumps(draw(tree_mutations(tree)))
    how = draw(st.sampled_from(["tree"] * 6 + ["truncate", "flip", "bom", "utf16", "garbage", "empty"]))
    if how == "truncate":
        b = b[: draw(st.integers(0, max(len(b) - 1, 0)))]
    elif how == "flip" and b:
        i = draw(st.integers(0, len(b) - 1))
        b = b[:i] + bytes([b[i] ^ (1 << draw(st.integers(0, 7)))]) + b[i + 1 :]
    elif how == "bom":
        b = b"\xef\xbb\xbf" + b
    elif how == "utf16":
        b = b.decode("utf-8", "surrogatepass").encode("utf-16", "surrogatepass")
    elif how == "garbage":
        b = draw(st.binary(max_size=200))
    elif how == "empty":
        b = b""
    return b


ZIP_NAMES = st.one_of(
    st.sampled_from(
        [
            "../escape.dat",
            "../../escape.dat",
            "/etc/evil.dat",
            "/Info.dat",
            "C:\\evil.dat",
            "C:/evil.dat",
            "..\\escape.dat",
            "sub/../../escape.dat",
            "sub/../Info.dat",
            "./Info.dat",
            "\\\\server\\share\\x.dat",
            "Info.dat",
            "info.dat",
            "EasyStandard.dat",
            "Info.dat/",
            "Info.dat/x.dat",
            "EasyStandard.dat/Info.dat",
            "song/Info.dat",
            "song/EasyStandard.dat",
            "a/b/c/d/e/f/g/h/i/Info.dat",
            "x" * 300 + ".dat",
            ("d" * 200 + "/") * 3 + "Info.dat",
            "cover.jpg",
            "song.egg",
            "sub/",
            "\u00e9\u4e2d.dat",
            " .dat",
            ".dat",
            "..",
            ".",
            "./",
            "a/./b.dat",
            "a//b.dat",
            "Info.dat\x00.jpg",
            "con.dat",
            "nul",
            "?*<>|.dat",
        ]
    ),
    st.text(st.characters(blacklist_categories=["Cs"]), min_size=1, max_size=30).map(lambda s: s + ".dat"),
)


@st.composite
def zip_bytes(draw, inputs: Inputs) -> bytes:
    """A zip made from a shared map folder with random member names (traversal attempts, duplicates, links,
    folders, long and odd names), then (sometimes) its central directory or headers corrupted."""
    import io

    src = inputs.maps[draw(st.sampled_from([SMALL_MAP, SMALL_MAP, "test-track-v4"]))]
    files = sorted(p.name for p in src.iterdir())
    if len(files) > 12:  # the v4 test track has 48 files: keep Info and a few
        files = ["Info.dat", "AudioData.dat"] + draw(st.lists(st.sampled_from(files), max_size=6, unique=True))
    prefix = draw(st.sampled_from(["", "", "", "song/", "a/b/", "./", "../"]))
    members = [(prefix + f, (src / f).read_bytes(), 0) for f in dict.fromkeys(files)]
    for _ in range(draw(st.integers(0, 5))):
        op = draw(st.sampled_from(["add", "rename", "drop", "dup", "link", "dir", "junk"]))
        if op == "add":
            members.append((draw(ZIP_NAMES), draw(st.binary(max_size=64)), 0))
        elif op == "rename" and members:
            i = draw(st.integers(0, len(members) - 1))
            members[i] = (draw(ZIP_NAMES),) + members[i][1:]
        elif op == "drop" and members:
            del members[draw(st.integers(0, len(members) - 1))]
        elif op == "dup" and members:
            name, _, _ = members[draw(st.integers(0, len(members) - 1))]
            members.append((name, draw(st.sampled_from([b"", b"{}", b"junk", b'{"_version":"2.0.0"}'])), 0))
        elif op == "link" and members:
            i = draw(st.integers(0, len(members) - 1))
            members[i] = (members[i][0], b"/etc/passwd", 0o120777)
        elif op == "dir":
            members.append((draw(ZIP_NAMES).rstrip("/") + "/", b"", 0o40755))
        elif members:
            i = draw(st.integers(0, len(members) - 1))
            members[i] = (members[i][0], draw(json_bytes({"_version": "2.0.0"})), 0)
    method = draw(st.sampled_from([zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED]))
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "Duplicate name": duplicates are what we want
        with zipfile.ZipFile(buf, "w", method) as zf:
            for name, data, mode in members:
                zi = zipfile.ZipInfo(name)
                zi.compress_type = method
                if mode:
                    zi.external_attr = mode << 16
                zf.writestr(zi, data)
    b = bytearray(buf.getvalue())
    how = draw(st.sampled_from(["none", "none", "cd", "cd", "eocd", "local", "truncate", "append"]))
    cd = b.find(b"PK\x01\x02")
    eocd = b.rfind(b"PK\x05\x06")
    if how == "cd" and cd >= 0:
        for _ in range(draw(st.integers(1, 6))):
            i = draw(st.integers(cd, len(b) - 1))
            b[i] = draw(st.integers(0, 255))
    elif how == "eocd" and eocd >= 0:
        # entries on disk, total entries, cd size, cd offset, comment length
        field = draw(st.sampled_from([(8, "<H"), (10, "<H"), (12, "<I"), (16, "<I"), (20, "<H")]))
        off, fmt = field
        struct.pack_into(fmt, b, eocd + off, draw(st.integers(0, 2 ** (8 * struct.calcsize(fmt)) - 1)))
    elif how == "local":
        locs = [i for i in range(len(b)) if b[i : i + 4] == b"PK\x03\x04"][:20]
        if locs:
            at = draw(st.sampled_from(locs)) + draw(st.integers(4, 40))
            if at < len(b):
                b[at] = draw(st.integers(0, 255))
    elif how == "truncate":
        del b[draw(st.integers(0, len(b))) :]
    elif how == "append":
        b += draw(st.binary(min_size=1, max_size=64))
    return bytes(b)


# ---------------------------------------------------------------- the examples


def _bsor_bytes(inputs, data):
    check_replay(inputs, data.draw(byte_mutations(inputs.bsor, inputs.bsor_anchors)), ".bsor")


def _bsor_header(inputs, data):
    check_replay(
        inputs,
        data.draw(bsor_header_edits(inputs.bsor, inputs.bsor_spans)),
        data.draw(st.sampled_from([".bsor", ".xror", ".BSOR", ".dat"])),
    )


def _xror_bytes(inputs, data):
    check_replay(inputs, data.draw(byte_mutations(inputs.xror, [0, 4, len(inputs.xror) - 1])), ".xror")


def _xror_doc(inputs, data):
    doc = data.draw(tree_mutations(inputs.xror_doc))
    if not isinstance(doc, dict):
        doc = {"x": doc}
    check_replay(inputs, encode_bson(doc), ".xror")


def _map_json(inputs, data):
    name = data.draw(st.sampled_from(sorted(MAP_SOURCES)))
    targets = MAP_SOURCES[name]
    changed = {}
    for f in data.draw(st.lists(st.sampled_from(targets), min_size=1, max_size=2, unique=True)):
        changed[f] = data.draw(json_bytes(inputs.json[name, f]))
    folder = inputs.map_copy(name, changed)
    try:
        check_map_folder(inputs, folder, replay=data.draw(st.integers(0, 3)) == 0)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _zip(inputs, data):
    z = inputs.write(data.draw(zip_bytes(inputs)), ".zip")
    try:
        check_zip(inputs, z, replay=data.draw(st.integers(0, 5)) == 0)
    finally:
        z.unlink()


def _full_ingest(inputs, data):
    """Mutated replays and maps (folders and zips), mixed with good ones, through the whole ingest."""
    made: list[Path] = []
    replays: list[Path] = []
    for _ in range(data.draw(st.integers(1, 3))):
        kind = data.draw(st.sampled_from(["bsor_bytes", "bsor_header", "xror_doc", "good"]))
        if kind == "bsor_bytes":
            b = data.draw(byte_mutations(inputs.bsor, inputs.bsor_anchors))
        elif kind == "bsor_header":
            b = data.draw(bsor_header_edits(inputs.bsor, inputs.bsor_spans))
        elif kind == "xror_doc":
            doc = data.draw(tree_mutations(inputs.xror_doc))
            b = encode_bson(doc if isinstance(doc, dict) else {"x": doc})
        else:
            b = inputs.bsor if data.draw(st.booleans()) else inputs.xror
        replays.append(inputs.write(b, ".xror" if kind == "xror_doc" else ".bsor"))
    maps: list[Path] = []
    for _ in range(data.draw(st.integers(1, 3))):
        kind = data.draw(st.sampled_from(["zip", "json", "good", "good_zip"]))
        if kind == "zip":
            maps.append(inputs.write(data.draw(zip_bytes(inputs)), ".zip"))
        elif kind == "json":
            f = data.draw(st.sampled_from(MAP_SOURCES[SMALL_MAP]))
            maps.append(inputs.map_copy(SMALL_MAP, {f: data.draw(json_bytes(inputs.json[SMALL_MAP, f]))}))
        elif kind == "good":
            maps.append(inputs.small_map)
            continue
        else:
            import io

            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w") as zf:
                for p in sorted(inputs.small_map.iterdir()):
                    zf.writestr(p.name, p.read_bytes())
            maps.append(inputs.write(buf.getvalue(), ".zip"))
        made.append(maps[-1])
    made.extend(replays)
    try:
        check_full_ingest(inputs, replays, maps)
    finally:
        for p in made:
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


BODIES = {
    "bsor_bytes": _bsor_bytes,
    "bsor_header": _bsor_header,
    "xror_bytes": _xror_bytes,
    "xror_doc": _xror_doc,
    "map_json": _map_json,
    "zip": _zip,
    "full_ingest": _full_ingest,
}


def _make(kind: str, n: int):
    body = BODIES[kind]

    @pytest.mark.filterwarnings("ignore:Generating overly large repr")  # the draws hold whole files
    @_settings(n)
    @given(data=st.data())
    def test(inputs, data):
        body(inputs, data)

    test.__name__ = f"test_fuzz_{kind}"
    test.__doc__ = body.__doc__
    return test


for _kind, _n in SLOW_EXAMPLES.items():
    globals()[f"test_fuzz_{_kind}"] = pytest.mark.slow(pytest.mark.timeout(3600)(_make(_kind, _n)))
    globals()[f"test_fuzz_{_kind}_smoke"] = _make(_kind, SMOKE_EXAMPLES)
del _kind, _n


# ---------------------------------------------------------------- regression tests for what the fuzzer found


def _zip_of(path: Path, members: list[tuple[str, bytes]]) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with zipfile.ZipFile(path, "w") as zf:
            for name, data in members:
                zf.writestr(name, data)
    return path


@pytest.mark.parametrize(
    "members",
    [
        [("x" * 300 + ".dat", b"{}")],  # a name longer than the file system allows
        [("EasyStandard.dat", b"{}"), ("EasyStandard.dat/Info.dat", b"{}")],  # a member's folder is a file
        [("Info.dat/x.dat", b"{}"), ("Info.dat", b"{}")],  # a member is a folder already made
    ],
)
def test_zip_member_that_cannot_be_written_is_a_map_error(tmp_path, members):
    """Found by the fuzzer: extract_zip let OSError (ENAMETOOLONG, a file where a folder goes) escape."""
    from generator.errors import MapError

    z = _zip_of(tmp_path / "m.zip", members)
    with pytest.raises(MapError, match="cannot be extracted"):
        extract_zip(z, tmp_path / "x")
