"""Read a map folder's ``Info.dat`` (v2 ``_difficultyBeatmapSets`` or v4 ``difficultyBeatmaps``).

The Info file names every difficulty file; nothing here guesses file names. ``read_info`` accepts
the folder (``Info.dat`` or ``info.dat`` inside it) or the Info file itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any

from generator.errors import MapError

from ._fields import get, items, load_json, obj

DIFFICULTIES = ("Easy", "Normal", "Hard", "Expert", "ExpertPlus")
ROTATING_CHARACTERISTICS = ("360Degree", "90Degree")


@dataclass(frozen=True)
class DifficultyInfo:
    """One playable difficulty as listed by Info."""

    characteristic: str
    difficulty: str
    filename: str  # difficulty (beatmap) file, relative to the map folder
    njs: float  # noteJumpMovementSpeed as written (0 → the game's default)
    offset: float  # noteJumpStartBeatOffset, beats
    rank: int | None = None  # _difficultyRank (v2) when present
    label: str | None = None  # custom difficulty label when present
    lightshow_filename: str | None = None  # v4 lightshow file
    mappers: tuple[str, ...] = ()


@dataclass(frozen=True)
class MapInfo:
    """What Info.dat says about a map folder."""

    map_dir: Path
    info_file: Path
    version: str
    song_name: str
    song_sub_name: str
    song_author: str
    level_author: str
    bpm: float
    song_time_offset: float
    audio_file: str
    difficulties: tuple[DifficultyInfo, ...]
    audio_data_file: str | None = None  # v4 audio.audioDataFilename (AudioData.dat / BPMInfo.dat)
    song_duration: float | None = None  # v4 audio.songDuration, seconds
    custom_data: dict[str, Any] = field(default_factory=dict, compare=False)

    def characteristics(self) -> list[str]:
        seen: list[str] = []
        for d in self.difficulties:
            if d.characteristic not in seen:
                seen.append(d.characteristic)
        return seen

    def find(self, difficulty: str | None, characteristic: str = "Standard") -> DifficultyInfo:
        """The listed difficulty (None → the hardest in that characteristic); MapError names what exists."""
        chars = self.characteristics()
        match = [d for d in self.difficulties if d.characteristic.lower() == characteristic.lower()]
        if not match:
            raise MapError(
                f"no characteristic {characteristic!r}; this map has {', '.join(chars) or 'none'}",
                file=self.info_file,
                field="characteristic",
            )
        if difficulty is None:
            return max(match, key=lambda d: DIFFICULTIES.index(d.difficulty))
        for d in match:
            if d.difficulty.lower() == str(difficulty).lower():
                return d
        have = ", ".join(d.difficulty for d in match)
        raise MapError(
            f"no difficulty {difficulty!r} in {match[0].characteristic}; it has {have}",
            file=self.info_file,
            field="difficulty",
        )


def is_file(p: Path) -> bool:
    """``Path.is_file`` that answers False instead of raising on odd names (NUL, too long)."""
    try:
        return p.is_file()
    except (OSError, ValueError):
        return False


def find_info_file(map_dir: str | Path) -> Path:
    p = Path(map_dir)
    if is_file(p):
        return p
    try:
        is_dir = p.is_dir()
    except (OSError, ValueError):
        is_dir = False
    if not is_dir:
        raise MapError("map folder not found", file=p)
    for name in ("Info.dat", "info.dat"):
        if is_file(p / name):
            return p / name
    raise MapError("no Info.dat or info.dat in the map folder", file=p)


def safe_filename(name: str, info_file: Path, field_path: str) -> str:
    """Reject names that leave the map folder (absolute paths, '..')."""
    pp = PurePath(name.replace("\\", "/"))
    if not name or "\x00" in name or len(name) > 255 or pp.is_absolute() or ".." in pp.parts:
        raise MapError(
            f"file name must be a plain name inside the map folder, found {name!r}", file=info_file, field=field_path
        )
    return name


def _difficulty_name(v: str, info_file: Path, path: str) -> str:
    for d in DIFFICULTIES:
        if v.lower() == d.lower():
            return d
    raise MapError(f"unknown difficulty {v!r} (expected one of {', '.join(DIFFICULTIES)})", file=info_file, field=path)


def _positive_bpm(v: float, info_file: Path, path: str) -> float:
    if not v > 0:
        raise MapError(f"BPM must be > 0, found {v!r}", file=info_file, field=path)
    return v


def read_info(map_dir: str | Path) -> MapInfo:
    """Parse Info.dat (v2 or v4) into a MapInfo."""
    f = find_info_file(map_dir)
    data = obj(load_json(f), f, "")
    if "difficultyBeatmaps" in data or str(data.get("version", "")).startswith("4"):
        return _read_v4(f, data)
    return _read_v2(f, data)


def _read_v2(f: Path, d: dict) -> MapInfo:
    bpm = _positive_bpm(get(d, "_beatsPerMinute", f, "", "number"), f, "_beatsPerMinute")
    diffs = []
    for si, s in enumerate(items(d, "_difficultyBeatmapSets", f, required=True)):
        sp = f"_difficultyBeatmapSets[{si}]"
        char = get(s, "_beatmapCharacteristicName", f, sp, "str")
        for di, b in enumerate(items(s, "_difficultyBeatmaps", f, sp, required=True)):
            bp = f"{sp}._difficultyBeatmaps[{di}]"
            cd = b.get("_customData") if isinstance(b.get("_customData"), dict) else {}
            label = cd.get("_difficultyLabel")
            diffs.append(
                DifficultyInfo(
                    characteristic=char,
                    difficulty=_difficulty_name(get(b, "_difficulty", f, bp, "str"), f, bp + "._difficulty"),
                    filename=safe_filename(get(b, "_beatmapFilename", f, bp, "str"), f, bp + "._beatmapFilename"),
                    njs=get(b, "_noteJumpMovementSpeed", f, bp, "number", 0.0),
                    offset=get(b, "_noteJumpStartBeatOffset", f, bp, "number", 0.0),
                    rank=get(b, "_difficultyRank", f, bp, "int", None),
                    label=label if isinstance(label, str) else None,
                )
            )
    cd = d.get("_customData") if isinstance(d.get("_customData"), dict) else {}
    return MapInfo(
        map_dir=f.parent,
        info_file=f,
        version=get(d, "_version", f, "", "str", ""),
        song_name=get(d, "_songName", f, "", "str", ""),
        song_sub_name=get(d, "_songSubName", f, "", "str", ""),
        song_author=get(d, "_songAuthorName", f, "", "str", ""),
        level_author=get(d, "_levelAuthorName", f, "", "str", ""),
        bpm=bpm,
        song_time_offset=get(d, "_songTimeOffset", f, "", "number", 0.0),
        audio_file=get(d, "_songFilename", f, "", "str", ""),
        difficulties=tuple(diffs),
        custom_data=cd,
    )


def _read_v4(f: Path, d: dict) -> MapInfo:
    song = obj(d.get("song", {}), f, "song")
    audio = get(d, "audio", f, "", "dict")
    bpm = _positive_bpm(get(audio, "bpm", f, "audio", "number"), f, "audio.bpm")
    diffs = []
    for di, b in enumerate(items(d, "difficultyBeatmaps", f, required=True)):
        bp = f"difficultyBeatmaps[{di}]"
        cd = b.get("customData") if isinstance(b.get("customData"), dict) else {}
        label = cd.get("difficultyLabel")
        authors = b.get("beatmapAuthors") if isinstance(b.get("beatmapAuthors"), dict) else {}
        mappers = authors.get("mappers") if isinstance(authors.get("mappers"), list) else []
        ls = get(b, "lightshowDataFilename", f, bp, "str", None)
        diffs.append(
            DifficultyInfo(
                characteristic=get(b, "characteristic", f, bp, "str"),
                difficulty=_difficulty_name(get(b, "difficulty", f, bp, "str"), f, bp + ".difficulty"),
                filename=safe_filename(get(b, "beatmapDataFilename", f, bp, "str"), f, bp + ".beatmapDataFilename"),
                njs=get(b, "noteJumpMovementSpeed", f, bp, "number", 0.0),
                offset=get(b, "noteJumpStartBeatOffset", f, bp, "number", 0.0),
                label=label if isinstance(label, str) else None,
                lightshow_filename=ls,
                mappers=tuple(m for m in mappers if isinstance(m, str)),
            )
        )
    adf = get(audio, "audioDataFilename", f, "audio", "str", None)
    if adf is not None:
        adf = safe_filename(adf, f, "audio.audioDataFilename")
    dur = get(audio, "songDuration", f, "audio", "number", None)
    all_mappers: list[str] = []
    for x in diffs:
        all_mappers += [m for m in x.mappers if m not in all_mappers]
    cd = d.get("customData") if isinstance(d.get("customData"), dict) else {}
    return MapInfo(
        map_dir=f.parent,
        info_file=f,
        version=get(d, "version", f, "", "str", ""),
        song_name=get(song, "title", f, "song", "str", ""),
        song_sub_name=get(song, "subTitle", f, "song", "str", ""),
        song_author=get(song, "author", f, "song", "str", ""),
        level_author=", ".join(all_mappers),
        bpm=bpm,
        song_time_offset=0.0,
        audio_file=get(audio, "songFilename", f, "audio", "str", ""),
        difficulties=tuple(diffs),
        audio_data_file=adf,
        song_duration=dur,
        custom_data=cd,
    )
