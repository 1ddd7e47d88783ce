"""Hostile map zips and folders (issue 28): refused with a MapError before anything is written outside the scratch
folder, memory bounded. Every zip is built here in tmp_path (nothing hostile is stored in the repo)."""

from __future__ import annotations

import io
import stat
import struct
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import pytest

from generator.errors import MapError
from generator.ingest import maps as maps_mod
from generator.ingest.maps import FoundMap, extract_zip, read_map

INFO = (
    b'{"_version":"2.0.0","_songName":"x","_beatsPerMinute":120,"_difficultyBeatmapSets":'
    b'[{"_beatmapCharacteristicName":"Standard","_difficultyBeatmaps":[{"_difficulty":"Easy",'
    b'"_difficultyRank":1,"_beatmapFilename":"EasyStandard.dat","_noteJumpMovementSpeed":10}]}]}'
)
EASY = b'{"_version":"2.0.0","_notes":[{"_time":1,"_lineIndex":1,"_lineLayer":0,"_type":0,"_cutDirection":1}]}'


def make_zip(path: Path, members, method=zipfile.ZIP_DEFLATED) -> Path:
    """members: (name, bytes) or (ZipInfo, bytes)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # duplicate names
        with zipfile.ZipFile(path, "w", method) as zf:
            for name, data in members:
                zf.writestr(name, data)
    return path


def stream_zip(path: Path, name: str, size: int, fill: bytes = b"\0") -> Path:
    """A zip with one member of ``size`` bytes written through zf.open (never all in memory)."""
    block = fill * (1 << 20)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        zf.writestr("Info.dat", INFO)
        zi = zipfile.ZipInfo(name)
        zi.compress_type = zipfile.ZIP_DEFLATED
        with zf.open(zi, "w", force_zip64=True) as f:
            left = size
            while left:
                n = min(left, len(block))
                f.write(block[:n])
                left -= n
    return path


def patch_sizes(path: Path, name: str, file_size: int) -> None:
    """Rewrite ``name``'s uncompressed size in its local header and central directory entry (a lying zip)."""
    raw = bytearray(path.read_bytes())
    enc = name.encode()
    for sig, size_at, name_at in ((b"PK\x03\x04", 22, 30), (b"PK\x01\x02", 24, 46)):
        pos = 0
        while (pos := raw.find(sig, pos)) >= 0:
            (n,) = struct.unpack_from("<H", raw, pos + name_at - 4 if sig == b"PK\x03\x04" else pos + 28)
            if raw[pos + name_at : pos + name_at + n] == enc:
                struct.pack_into("<I", raw, pos + size_at, file_size)
            pos += 4
    path.write_bytes(bytes(raw))


def files_under(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def refuse(tmp_path: Path, z: Path, match: str) -> MapError:
    """extract_zip must raise MapError(match) and write nothing (the scratch folder stays absent)."""
    before = files_under(tmp_path)
    with pytest.raises(MapError, match=match) as ei:
        extract_zip(z, tmp_path / "scratch")
    assert ei.value.file == str(z)
    assert files_under(tmp_path) == before, "a refused zip wrote files"
    return ei.value


def test_a_good_zip_extracts_and_reads(tmp_path):
    z = make_zip(tmp_path / "ok.zip", [("Info.dat", INFO), ("EasyStandard.dat", EASY), ("song.egg", b"x" * 100)])
    folder = extract_zip(z, tmp_path / "scratch")
    assert sorted(p.name for p in folder.iterdir()) == ["EasyStandard.dat", "Info.dat"]  # audio not extracted
    entry = read_map(FoundMap(z, folder, "ok"))
    assert len(entry.song_hash) == 40


@pytest.mark.parametrize(
    "name",
    [
        "../evil.dat",
        "a/../../evil.dat",
        "/tmp/evil.dat",
        "C:/evil.dat",
        "..\\evil.dat",
        "a\\..\\..\\evil.dat",
        "../../../../etc/x.json",
    ],
)
def test_escaping_or_absolute_member_is_refused(tmp_path, name):
    z = tmp_path / "z.zip"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("Info.dat", INFO)
        zi = zipfile.ZipInfo("x")
        zi.filename = name  # bypass ZipInfo's sanitising: the name is stored as given
        zf.writestr(zi, b"{}")
    assert name in [m.filename for m in zipfile.ZipFile(z).infolist()]
    e = refuse(tmp_path, z, "unsafe zip")
    assert e.field == name
    assert not (tmp_path.parent / "evil.dat").exists()


def test_symlink_member_is_refused(tmp_path):
    z = tmp_path / "link.zip"
    zi = zipfile.ZipInfo("EasyStandard.dat")
    zi.create_system = 3
    zi.external_attr = (stat.S_IFLNK | 0o777) << 16
    make_zip(z, [("Info.dat", INFO), (zi, b"/etc/passwd")])
    refuse(tmp_path, z, "symbolic link")


def test_thousands_of_members_are_refused(tmp_path):
    z = make_zip(
        tmp_path / "many.zip",
        [("Info.dat", INFO)] + [(f"f{i:05d}.dat", b"{}") for i in range(2500)],
        zipfile.ZIP_STORED,
    )
    refuse(tmp_path, z, "2501 members: more than any map zip's")


def test_a_zip_with_hundreds_of_mb_declared_in_one_file_is_refused_before_inflating(tmp_path):
    z = make_zip(tmp_path / "big.zip", [("Info.dat", INFO), ("EasyStandard.dat", b"{}")])
    patch_sizes(z, "EasyStandard.dat", 300 << 20)  # the header claims 300 MiB
    refuse(tmp_path, z, "inflates to 300 MiB, more than any map file's")


def test_a_real_difficulty_file_past_the_per_file_limit_is_refused(tmp_path):
    z = stream_zip(tmp_path / "big.zip", "ExpertPlusStandard.dat", maps_mod.MAX_FILE_BYTES + 1, b" ")
    assert z.stat().st_size < 1 << 20  # a small file that inflates past the limit
    refuse(tmp_path, z, "more than any map file's")


def test_total_inflated_bytes_past_the_limit_are_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(maps_mod, "MAX_ZIP_BYTES", 3 << 20)
    z = make_zip(tmp_path / "sum.zip", [("Info.dat", INFO)] + [(f"D{i}.dat", b" " * (1 << 20)) for i in range(4)])
    refuse(tmp_path, z, "uncompressed map files exceed 3 MiB")


def test_a_zip_bomb_lying_about_its_size_stops_at_the_declared_size_in_bounded_memory(tmp_path):
    z = stream_zip(tmp_path / "bomb.zip", "EasyStandard.dat", 40 << 20)  # 40 MiB of zeros in ~40 kB
    patch_sizes(z, "EasyStandard.dat", 1000)  # ... declared as 1000 bytes
    tracemalloc.start()
    try:
        with pytest.raises(MapError, match="EasyStandard.dat") as ei:
            extract_zip(z, tmp_path / "scratch")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "cannot be read" in ei.value.problem or "inflates past" in ei.value.problem
    assert peak < 8 << 20, f"peak {peak / 2**20:.1f} MiB while refusing a bomb"
    out = tmp_path / "scratch" / "EasyStandard.dat"
    assert not out.exists() or out.stat().st_size <= 1000  # never more than declared, only in the scratch folder


def test_an_honest_large_member_extracts_in_bounded_memory(tmp_path):
    z = stream_zip(tmp_path / "large.zip", "EasyStandard.dat", 24 << 20, b" ")
    tracemalloc.start()
    try:
        folder = extract_zip(z, tmp_path / "scratch")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert (folder / "EasyStandard.dat").stat().st_size == 24 << 20
    assert peak < 8 << 20, f"peak {peak / 2**20:.1f} MiB for a 24 MiB member"


def test_repeated_names_are_refused(tmp_path):
    z = make_zip(tmp_path / "dup.zip", [("Info.dat", INFO), ("EasyStandard.dat", EASY), ("easystandard.DAT", b"{}")])
    refuse(tmp_path, z, "appears twice")


@pytest.mark.parametrize("method", [zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA])
def test_other_compression_methods_are_refused(tmp_path, method):
    z = make_zip(tmp_path / "m.zip", [("Info.dat", INFO)], method)
    refuse(tmp_path, z, "compression method")


def test_an_encrypted_member_is_a_map_error(tmp_path):
    z = make_zip(tmp_path / "enc.zip", [("Info.dat", INFO)], zipfile.ZIP_STORED)
    raw = bytearray(z.read_bytes())
    for sig, at in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):  # set the "encrypted" flag bit
        pos = raw.find(sig)
        struct.pack_into("<H", raw, pos + at, struct.unpack_from("<H", raw, pos + at)[0] | 1)
    z.write_bytes(bytes(raw))
    with pytest.raises(MapError, match="cannot be read"):
        extract_zip(z, tmp_path / "scratch")


@pytest.mark.parametrize("cut", [0, 10, 100, -22, -1])
def test_truncated_or_garbage_zip_is_a_map_error(tmp_path, cut):
    good = make_zip(tmp_path / "g.zip", [("Info.dat", INFO), ("EasyStandard.dat", EASY)]).read_bytes()
    z = tmp_path / "t.zip"
    z.write_bytes(good[:cut] if cut else b"not a zip at all")
    with pytest.raises(MapError):
        extract_zip(z, tmp_path / "scratch")


def test_a_map_folder_with_a_huge_difficulty_file_is_refused_without_reading_it(tmp_path):
    d = tmp_path / "map"
    d.mkdir()
    (d / "Info.dat").write_bytes(INFO)
    with open(d / "EasyStandard.dat", "wb") as f:
        f.truncate(300 << 20)  # sparse: 300 MiB claimed, nothing on disk
    with pytest.raises(MapError, match="300 MiB, more than any map's") as ei:
        read_map(FoundMap(d, d, "map"))
    assert ei.value.file.endswith("EasyStandard.dat") and ei.value.field == "Standard/Easy"


def test_a_map_folder_whose_info_is_huge_is_refused(tmp_path):
    d = tmp_path / "map"
    d.mkdir()
    with open(d / "Info.dat", "wb") as f:
        f.truncate(200 << 20)
    with pytest.raises(MapError, match="more than any map's"):
        read_map(FoundMap(d, d, "map"))


def test_a_difficulty_that_is_a_fifo_or_folder_is_refused(tmp_path):
    d = tmp_path / "map"
    d.mkdir()
    (d / "Info.dat").write_bytes(INFO)
    (d / "EasyStandard.dat").mkdir()
    with pytest.raises(MapError, match="not a regular file"):
        read_map(FoundMap(d, d, "map"))


def test_the_header_patch_really_lies(tmp_path):
    """The helper that patches headers really changes what zipfile reads (so the lying-zip tests test lies)."""
    z = make_zip(tmp_path / "p.zip", [("Info.dat", INFO)])
    patch_sizes(z, "Info.dat", 12345)
    with zipfile.ZipFile(io.BytesIO(z.read_bytes())) as zf:
        assert zf.getinfo("Info.dat").file_size == 12345


def test_psp_ingest_skips_hostile_zips_with_their_reason_and_writes_nothing_outside(tmp_path, capsys):
    import json

    from psp.cli import main

    maps, replays = tmp_path / "maps" / "deep", tmp_path / "replays"
    maps.mkdir(parents=True)
    replays.mkdir()
    zi = zipfile.ZipInfo("x")
    zi.filename = "../../evil.dat"
    make_zip(maps / "slip.zip", [("Info.dat", INFO), (zi, b"{}")])
    bomb = stream_zip(maps / "bomb.zip", "EasyStandard.dat", 8 << 20)
    patch_sizes(bomb, "EasyStandard.dat", 100)
    make_zip(maps / "many.zip", [(f"f{i}.dat", b"{}") for i in range(2100)], zipfile.ZIP_STORED)
    code = main(
        [
            "ingest",
            "--replays",
            str(replays),
            "--maps",
            str(tmp_path / "maps"),
            "--out",
            str(tmp_path / "ws"),
            "--json",
            "--no-progress",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 1  # nothing to ingest: a user error, not a crash
    reasons = {Path(r["file"]).name: r["reason"] for r in out["rows"]}
    assert "escapes the folder" in reasons["slip.zip"] and "Bad CRC" in reasons["bomb.zip"]
    assert "2100 members" in reasons["many.zip"]
    assert not [p for p in tmp_path.rglob("evil*")]
