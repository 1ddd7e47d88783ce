"""Map inputs for ingest: find map folders and BeatSaver zips, extract zips safely, compute BeatSaver hashes.

BeatSaver's map hash is the SHA-1 of the Info file's bytes followed by every difficulty file's bytes, in the
order Info lists them (the hash a replay records as its song hash). Zips are untrusted: a member whose path is
absolute, climbs out with ``..``, is a link, or the archive's size or member count is beyond any map's, makes
the whole zip skipped with a reason; only ``.dat``/``.json`` members are extracted (audio and covers are not
needed to score).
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
MAX_ZIP_BYTES = 512 << 20        # uncompressed .dat/.json bytes of one map
MAX_SCAN_DEPTH = 8
KEEP_SUFFIXES = (".dat", ".json")
INFO_NAMES = ("Info.dat", "info.dat")


@dataclass(frozen=True)
class FoundMap:
    """One map candidate: a folder, or a zip (``origin``) extracted into ``folder``."""

    origin: Path     # what the user gave: the folder or the zip file
    folder: Path     # a readable map folder (for zips: the extraction)
    name: str        # readable stem (folder or zip name)


@dataclass(frozen=True)
class MapEntry:
    """A map that read and hashed."""

    origin: Path
    folder: Path
    name: str
    song_hash: str   # 40 hex digits, upper case
    info: MapInfo

    def files(self) -> list[str]:
        """Info + difficulty (+ audio data) file names to copy into a workspace, in Info order, no repeats."""
        names = [self.info.info_file.name] + [d.filename for d in self.info.difficulties]
        if self.info.audio_data_file:
            names.append(self.info.audio_data_file)
        return list(dict.fromkeys(names))


def beatsaver_hash(info: MapInfo) -> str:
    """SHA-1 (upper-case hex) of the Info file's bytes then each difficulty file's bytes in Info order."""
    h = hashlib.sha1(info.info_file.read_bytes())
    for d in info.difficulties:
        p = info.map_dir / d.filename
        try:
            h.update(p.read_bytes())
        except OSError:
            raise MapError(f"difficulty file {d.filename!r} named by Info cannot be read", file=p,
                           field=f"{d.characteristic}/{d.difficulty}") from None
    return h.hexdigest().upper()


def read_map(found: FoundMap) -> MapEntry:
    """Read Info and hash the map; MapError when it is not a map."""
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
                dirnames[:] = []   # a map folder's subfolders are not maps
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


def extract_zip(zpath: Path, dest: Path) -> Path:
    """Extract a map zip's .dat/.json members under ``dest``; the folder holding Info.dat. MapError when unsafe."""
    try:
        zf = zipfile.ZipFile(zpath)
    except (zipfile.BadZipFile, OSError, ValueError, NotImplementedError) as exc:
        raise MapError(f"not a readable zip ({exc})", file=zpath) from None
    with zf:
        members = zf.infolist()
        if len(members) > MAX_ZIP_MEMBERS:
            raise MapError(f"{len(members)} members: too many for a map zip", file=zpath)
        plan: list[tuple[zipfile.ZipInfo, PurePosixPath]] = []
        total = 0
        for m in members:
            p = _member_path(m.filename)
            if p is None:
                raise MapError(f"unsafe zip: member path {m.filename!r} is absolute or escapes the folder",
                               file=zpath, field=m.filename)
            mode = (m.external_attr >> 16) & 0xFFFF
            if stat.S_ISLNK(mode):
                raise MapError(f"unsafe zip: member {m.filename!r} is a symbolic link", file=zpath, field=m.filename)
            if m.is_dir() or not p.name.lower().endswith(KEEP_SUFFIXES):
                continue
            total += m.file_size
            if total > MAX_ZIP_BYTES:
                raise MapError("uncompressed map files exceed 512 MiB: not a map zip", file=zpath)
            plan.append((m, p))
        dest.mkdir(parents=True, exist_ok=True)
        root = dest.resolve()
        for m, p in plan:
            out = (dest / Path(*p.parts)).resolve()
            if root != out and root not in out.parents:   # belt and braces after the path check
                raise MapError(f"unsafe zip: member path {m.filename!r} escapes the folder", file=zpath,
                               field=m.filename)
            try:
                with zf.open(m) as src:
                    data = src.read(MAX_ZIP_BYTES + 1)
            except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, RuntimeError,
                    zlib.error) as exc:   # RuntimeError: an encrypted member
                raise MapError(f"zip member {m.filename!r} cannot be read ({exc})", file=zpath) from None
            if len(data) > m.file_size:
                raise MapError(f"zip member {m.filename!r} is larger than its header says", file=zpath)
            try:   # a name too long for the file system; a member that is a folder, or whose folder is a file
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_bytes(data)
            except OSError as exc:
                raise MapError(f"zip member {m.filename!r} cannot be extracted ({exc.strerror or exc})",
                               file=zpath, field=m.filename) from None
    for d in [dest] + sorted(p for p in dest.rglob("*") if p.is_dir()):
        if _has_info(d):
            return d
    raise MapError("no Info.dat or info.dat in the zip", file=zpath)


def slug(text: str, max_len: int = 48) -> str:
    """A readable, file-name-safe id part: lower case letters, digits and single dashes."""
    s = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    return s[:max_len].strip("-")
