"""``load_beatmap``: one difficulty of a map folder → Beatmap.

Steps: read Info (names every difficulty file), pick the difficulty (None → the hardest of the
characteristic), detect the difficulty file's format (v2 ``_version``/``_notes``, v3 ``version`` 3.x,
v4 ``version`` 4.x), parse it, build the tempo map from what the game honours (v2 type-100 events, v3
``bpmEvents``, v4 the Info's audio data file), then sort and type everything (build.py).
360Degree / 90Degree maps are refused: their lane rotations are not modelled.
"""

from __future__ import annotations

from pathlib import Path

from generator.errors import MapError

from ._fields import load_json, obj
from .build import build_beatmap
from .info import ROTATING_CHARACTERISTICS, is_file, read_info
from .mirror import mirror
from .tempo import from_bpm_events, read_audio_data
from .types import Beatmap, TempoMap
from .v2 import parse_v2
from .v3 import parse_v3
from .v4 import parse_v4


def detect_version(d: dict, f: Path) -> int:
    v = d.get("version")
    if isinstance(v, str) and v[:1] in "34" and v:
        return int(v[0])
    v2 = d.get("_version")
    if isinstance(v2, str) or "_notes" in d or "_obstacles" in d:
        return 2
    if "colorNotes" in d and "colorNotesData" in d:
        return 4
    if "colorNotes" in d or "bombNotes" in d:
        return 3
    found = v if v is not None else v2
    raise MapError(
        f"unknown difficulty format (no '_version' 2.x, 'version' 3.x/4.x, found {found!r})", file=f, field="version"
    )


def load_beatmap(
    map_dir: str | Path, difficulty: str | None = None, characteristic: str = "Standard", *, left_handed: bool = False
) -> Beatmap:
    """Read one difficulty of the map folder ``map_dir`` (see module docstring)."""
    info = read_info(map_dir)
    di = info.find(difficulty, characteristic)
    if di.characteristic in ROTATING_CHARACTERISTICS:
        raise MapError(
            f"{di.characteristic} maps rotate the lanes around the player, which psp does not model",
            file=info.info_file,
            field="characteristic",
            hint=f"choose one of: {', '.join(c for c in info.characteristics() if c not in ROTATING_CHARACTERISTICS)}",
        )
    path = info.map_dir / di.filename
    if not is_file(path):
        raise MapError(
            f"difficulty file {di.filename!r} named by Info does not exist",
            file=path,
            field=f"{di.characteristic}/{di.difficulty}",
        )
    data = obj(load_json(path), path, "")
    fmt = detect_version(data, path)
    extra: dict = {"format": fmt}
    audio_length = info.song_duration
    if fmt == 2:
        raw = parse_v2(data, path)
    elif fmt == 3:
        raw = parse_v3(data, path)
    else:
        raw = parse_v4(data, path)
    if fmt == 4:
        if info.audio_data_file is None:
            if not info.version.startswith("4"):
                raise MapError(
                    "a v4 difficulty file needs a v4 Info.dat (with audio.audioDataFilename)",
                    file=path,
                    field="version",
                )
            tempo, extra["tempo_source"] = TempoMap.constant(info.bpm), "info bpm"
        else:
            apath = info.map_dir / info.audio_data_file
            if not is_file(apath):
                raise MapError(
                    "audio data file named by Info does not exist", file=apath, field="audio.audioDataFilename"
                )
            tempo, length, ameta = read_audio_data(apath)
            audio_length = audio_length or length
            extra["tempo_source"] = apath.name
            extra["audio_data"] = ameta
    elif raw.bpm_beats is not None and raw.bpm_beats.shape[0]:
        tempo = from_bpm_events(
            info.bpm, raw.bpm_beats, raw.bpm_values, file=path, field="bpmEvents" if fmt == 3 else "_events"
        )
        extra["tempo_source"] = "bpmEvents" if fmt == 3 else "_events type 100"
    else:
        tempo, extra["tempo_source"] = TempoMap.constant(info.bpm), "info bpm"
    bm = build_beatmap(raw, tempo, info, di, path, audio_length=audio_length, extra_meta=extra)
    return mirror(bm) if left_handed else bm
