"""Map inputs for ingest: find map folders and BeatSaver zips, extract zips safely, compute BeatSaver hashes.

BeatSaver's map hash is the SHA-1 of the Info file's bytes followed by every difficulty file's bytes, in the
order Info lists them (the hash a replay records as its song hash). Zips and map folders are untrusted: a member
whose path is absolute, climbs out with ``..``, is a link, repeats another member's name (case-insensitively), is
compressed by anything but stored/deflate, or the archive's sizes or member count are beyond any map's, makes the
whole zip refused with a MapError before anything is written; only ``.dat``/``.json`` members are extracted (audio and
covers are not needed to score), each streamed in 1 MiB chunks into the caller's scratch folder while its inflated
bytes are counted against its declared size and the limits (a zip bomb stops at the limit, memory stays at one
chunk).

Limits, and why: BeatSaver refuses uploads over 15 MB (the mapping guides' "15MB limit on Beat Saver", e.g.
TzurS11/noodle-guide wiki "Map Structure"); map JSON deflates at most ≈ 21× (zlib level 9 on the shared maps:
journey 20-21×, werewolf-howls 17×), so even an upload that were all JSON inflates to ≤ 15 MB × 21 ≈ 315 MB, and a
real one (a few MB of audio) to less. ``MAX_ZIP_BYTES`` (384 MiB of .dat/.json in one zip) is above that bound;
``MAX_FILE_BYTES`` (64 MiB for one Info or difficulty file, zip member or folder file) is ~200× the largest
difficulty file of the shared maps (310 kB) and keeps one file's JSON parse in about a gigabyte of memory;
``MAX_ZIP_MEMBERS`` (2 000) is far above a map's dozen files (Info, ≤ 5 difficulties × a few characteristics,
BPMInfo/AudioData, lightshows, audio, cover).
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from generator.beatmap.info import MapInfo, read_info
from generator.errors import MapError

MAX_ZIP_MEMBERS = 2000
MAX_ZIP_BYTES = 384 << 20  # uncompressed .dat/.json bytes of one map zip (see the module's docstring)
MAX_FILE_BYTES = 64 << 20  # one Info/difficulty file, in a zip or a folder
CHUNK = 1 << 20  # bytes inflated, hashed or written at a time
ZIP_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}  # what BeatSaver zips use
MAX_SCAN_DEPTH = 8
KEEP_SUFFIXES = (".dat", ".json")
INFO_NAMES = ("Info.dat", "info.dat")


@dataclass(frozen=True)
class FoundMap:
    """One map candidate: a folder, or a zip (``origin``) extracted into ``folder``."""

    origin: Path  # what the user gave: the folder or the zip file
    folder: Path  # a readable map folder (for zips: the extraction)
    name: str  # readable stem (folder or zip name)


@dataclass(frozen=True)
class MapEntry:
    """A map that read and hashed."""

    origin: Path
    folder: Path
    name: str
    song_hash: str  # 40 hex digits, upper case
    info: MapInfo

    def files(self) -> list[str]:
        """Info + difficulty (+ audio data) file names to copy into a workspace, in Info order, no repeats."""
        names = [self.info.info_file.name] + [d.filename for d in self.info.difficulties]
        if self.info.audio_data_file:
            names.append(self.info.audio_data_file)
        return list(dict.fromkeys(names))


def _check_size(path: Path, field: str | None = None) -> None:
    """MapError when ``path`` is not a regular file of at most MAX_FILE_BYTES (a link to one is followed)."""
    try:
        st = path.stat()
    except (OSError, ValueError) as exc:
        raise MapError(f"cannot read file ({getattr(exc, 'strerror', None) or exc})", file=path, field=field) from None
    if not stat.S_ISREG(st.st_mode):
        raise MapError("not a regular file", file=path, field=field)
    if st.st_size > MAX_FILE_BYTES:
        raise MapError(
            f"file is {st.st_size / 2**20:.0f} MiB, more than any map's ({MAX_FILE_BYTES >> 20} MiB)",
            file=path,
            field=field,
        )


def _hash_file(h, path: Path, field: str | None = None) -> None:
    """Feed the file's bytes to ``h`` in CHUNK pieces (size checked first)."""
    _check_size(path, field)
    try:
        with open(path, "rb") as f:
            while chunk := f.read(CHUNK):
                h.update(chunk)
    except OSError as exc:
        raise MapError(f"file cannot be read ({exc.strerror or exc})", file=path, field=field) from None


def beatsaver_hash(info: MapInfo) -> str:
    """SHA-1 (upper-case hex) of the Info file's bytes then each difficulty file's bytes in Info order."""
    h = hashlib.sha1()
    _hash_file(h, info.info_file)
    for d in info.difficulties:
        _hash_file(h, info.map_dir / d.filename, f"{d.characteristic}/{d.difficulty}")
    return h.hexdigest().upper()


def read_map(found: FoundMap) -> MapEntry:
    """Read Info and hash the map; MapError when it is not a map (or a file in it is larger than any map's)."""
    for n in INFO_NAMES:
        if (Path(found.folder) / n).is_file():
            _check_size(Path(found.folder) / n)
            break
    info = read_info(found.folder)
    return MapEntry(found.origin, found.folder, found.name, beatsaver_hash(info), info)


def _has_info(d: Path) -> bool:
    return any((d / n).is_file() for n in INFO_NAMES)


def find_map_inputs(roots: list[Path]) -> tuple[list[Path], list[Path], list[tuple[Path, str]]]:
    """(map folders, zip files, missing roots with a reason) under each root (a folder, a map, or a zip)."""
    folders: list[Path] = []
    zips: list[Path] = []
    bad: list[tuple[Path, str]] = []
    for root in roots:
        root = Path(root)
        if root.is_file():
            if root.suffix.lower() == ".zip":
                zips.append(root)
            elif root.name in INFO_NAMES:
                folders.append(root.parent)
            else:
                bad.append((root, "not a map folder or .zip"))
            continue
        if not root.is_dir():
            bad.append((root, "not found"))
            continue
        base_depth = len(root.parts)
        for dirpath, dirnames, filenames in os.walk(root):
            d = Path(dirpath)
            dirnames.sort()
            if len(d.parts) - base_depth >= MAX_SCAN_DEPTH:
                dirnames[:] = []
            if any(n in filenames for n in INFO_NAMES):
                folders.append(d)
                dirnames[:] = []  # a map folder's subfolders are not maps
            zips.extend(d / f for f in sorted(filenames) if f.lower().endswith(".zip"))
    return list(dict.fromkeys(folders)), list(dict.fromkeys(zips)), bad


def _member_path(name: str) -> PurePosixPath | None:
    """The member's relative path, or None when it is absolute or escapes the folder."""
    n = name.replace("\\", "/")
    if not n or "\x00" in n or n.startswith("/") or re.match(r"^[A-Za-z]:", n):
        return None
    p = PurePosixPath(n)
    if ".." in p.parts:
        return None
    return p


def _open_zip(zpath: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(zpath)
    except (zipfile.BadZipFile, OSError, ValueError, NotImplementedError, EOFError) as exc:
        raise MapError(f"not a readable zip ({exc})", file=zpath) from None


def _zip_plan(zf: zipfile.ZipFile, zpath: Path) -> list[tuple[zipfile.ZipInfo, PurePosixPath]]:
    """The members to extract, every member checked first: MapError for an unsafe or oversized zip."""
    members = zf.infolist()
    if len(members) > MAX_ZIP_MEMBERS:
        raise MapError(f"{len(members)} members: more than any map zip's ({MAX_ZIP_MEMBERS})", file=zpath)
    plan: list[tuple[zipfile.ZipInfo, PurePosixPath]] = []
    seen: set[str] = set()
    total = 0
    for m in members:
        p = _member_path(m.filename)
        if p is None:
            raise MapError(
                f"unsafe zip: member path {m.filename!r} is absolute or escapes the folder",
                file=zpath,
                field=m.filename,
            )
        mode = (m.external_attr >> 16) & 0xFFFF
        if stat.S_ISLNK(mode):
            raise MapError(f"unsafe zip: member {m.filename!r} is a symbolic link", file=zpath, field=m.filename)
        if m.is_dir() or not p.name.lower().endswith(KEEP_SUFFIXES):
            continue
        key = str(p).lower()
        if key in seen:
            raise MapError(
                f"unsafe zip: member {m.filename!r} appears twice (names compared ignoring case)",
                file=zpath,
                field=m.filename,
            )
        seen.add(key)
        if m.compress_type not in ZIP_METHODS:
            raise MapError(
                f"zip member {m.filename!r} uses compression method {m.compress_type}; map zips use stored or deflate",
                file=zpath,
                field=m.filename,
            )
        if m.file_size > MAX_FILE_BYTES:
            raise MapError(
                f"zip member {m.filename!r} inflates to {m.file_size / 2**20:.0f} MiB, more than any "
                f"map file's ({MAX_FILE_BYTES >> 20} MiB)",
                file=zpath,
                field=m.filename,
            )
        total += m.file_size
        if total > MAX_ZIP_BYTES:
            raise MapError(f"uncompressed map files exceed {MAX_ZIP_BYTES >> 20} MiB: not a map zip", file=zpath)
        plan.append((m, p))
    return plan


def _extract_member(zf: zipfile.ZipFile, m: zipfile.ZipInfo, out: Path, zpath: Path) -> None:
    """Stream one member into ``out`` in CHUNK pieces, never past its declared size or MAX_FILE_BYTES."""
    limit = min(m.file_size, MAX_FILE_BYTES)
    try:  # a name too long for the file system; a member that is a folder, or whose folder is a file
        out.parent.mkdir(parents=True, exist_ok=True)
        dst = open(out, "xb")
    except OSError as exc:
        raise MapError(
            f"zip member {m.filename!r} cannot be extracted ({exc.strerror or exc})", file=zpath, field=m.filename
        ) from None
    with dst:
        written = 0
        try:
            with zf.open(m) as src:
                while chunk := src.read(CHUNK):
                    written += len(chunk)
                    if written > limit:
                        raise MapError(
                            f"zip member {m.filename!r} inflates past its declared {m.file_size} bytes (a zip bomb?)",
                            file=zpath,
                            field=m.filename,
                        )
                    dst.write(chunk)
        except MapError:
            raise
        except (
            zipfile.BadZipFile,
            OSError,
            ValueError,
            EOFError,
            NotImplementedError,
            RuntimeError,
            zlib.error,
        ) as exc:  # RuntimeError: an encrypted member; BadZipFile: a bad CRC, a bomb cut short
            raise MapError(f"zip member {m.filename!r} cannot be read ({exc})", file=zpath, field=m.filename) from None
    if written != m.file_size:
        raise MapError(
            f"zip member {m.filename!r} holds {written} bytes, its header says {m.file_size}",
            file=zpath,
            field=m.filename,
        )


def extract_zip(zpath: Path, dest: Path) -> Path:
    """Extract a map zip's .dat/.json members under ``dest`` (a scratch folder); the folder holding Info.dat.

    Every member is checked (paths, links, repeats, methods, declared sizes) before anything is written; then
    members stream in bounded chunks. MapError when the zip is unsafe, oversized or broken."""
    with _open_zip(zpath) as zf:
        plan = _zip_plan(zf, zpath)
        dest.mkdir(parents=True, exist_ok=True)
        root = dest.resolve()
        for m, p in plan:
            out = (dest / Path(*p.parts)).resolve()
            if root != out and root not in out.parents:  # belt and braces after the path check
                raise MapError(
                    f"unsafe zip: member path {m.filename!r} escapes the folder", file=zpath, field=m.filename
                )
            _extract_member(zf, m, out, zpath)
    for d in [dest] + sorted(p for p in dest.rglob("*") if p.is_dir()):
        if _has_info(d):
            return d
    raise MapError("no Info.dat or info.dat in the zip", file=zpath)


def slug(text: str, max_len: int = 48) -> str:
    """A readable, file-name-safe id part: lower case letters, digits and single dashes."""
    s = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    return s[:max_len].strip("-")
