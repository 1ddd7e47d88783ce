"""Property tests: whatever the map folder holds, load_beatmap returns a Beatmap or raises MapError.

Small valid v2, v3 and v4 maps (Info + difficulty + AudioData) are mutated by hypothesis — fields
dropped, values replaced by random JSON (wrong types, NaN, huge numbers, nested junk), list elements
duplicated, text truncated, bytes garbled — and written to a scratch folder.
"""

from __future__ import annotations

import copy
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from generator.beatmap import Beatmap, load_beatmap, read_info
from generator.errors import MapError

INFO_V2 = {
    "_version": "2.1.0",
    "_songName": "prop",
    "_songAuthorName": "a",
    "_levelAuthorName": "m",
    "_beatsPerMinute": 150,
    "_songTimeOffset": 0,
    "_songFilename": "song.egg",
    "_difficultyBeatmapSets": [
        {
            "_beatmapCharacteristicName": "Standard",
            "_difficultyBeatmaps": [
                {
                    "_difficulty": "Expert",
                    "_difficultyRank": 7,
                    "_beatmapFilename": "Diff.dat",
                    "_noteJumpMovementSpeed": 16,
                    "_noteJumpStartBeatOffset": -0.5,
                }
            ],
        }
    ],
}
DIFF_V2 = {
    "_version": "2.6.0",
    "_notes": [
        {"_time": 4, "_lineIndex": 1, "_lineLayer": 0, "_type": 0, "_cutDirection": 1},
        {"_time": 4.5, "_lineIndex": 2, "_lineLayer": 1, "_type": 1, "_cutDirection": 5},
        {"_time": 5, "_lineIndex": 0, "_lineLayer": 2, "_type": 3, "_cutDirection": 0},
    ],
    "_obstacles": [
        {"_time": 6, "_lineIndex": 0, "_type": 0, "_duration": 1.5, "_width": 2},
        {"_time": 7, "_lineIndex": 3, "_type": 2, "_duration": 1, "_width": 1, "_lineLayer": 1, "_height": 3},
    ],
    "_events": [{"_time": 0, "_type": 1, "_value": 3}, {"_time": 8, "_type": 100, "_value": 0, "_floatValue": 180}],
    "_customData": {"_BPMChanges": [{"_BPM": 100, "_time": 2}]},
}
DIFF_V3 = {
    "version": "3.2.0",
    "bpmEvents": [{"b": 0, "m": 150}, {"b": 8, "m": 120}],
    "colorNotes": [
        {"b": 4, "x": 1, "y": 0, "c": 0, "d": 1, "a": 0},
        {"b": 4.5, "x": 2, "y": 2, "c": 1, "d": 2, "a": 15},
        {"b": 9, "x": 3, "y": 1, "c": 1, "d": 8, "a": 0},
    ],
    "bombNotes": [{"b": 5, "x": 0, "y": 1}],
    "obstacles": [{"b": 6, "d": 4, "x": 0, "y": 0, "w": 1, "h": 5}],
    "burstSliders": [{"b": 4.5, "x": 2, "y": 2, "c": 1, "d": 2, "tb": 4.75, "tx": 0, "ty": 0, "sc": 4, "s": 0.8}],
    "sliders": [
        {"b": 4, "c": 0, "x": 1, "y": 0, "d": 1, "mu": 1, "tb": 9, "tx": 3, "ty": 1, "tc": 0, "tmu": 1, "m": 0}
    ],
}
INFO_V4 = {
    "version": "4.0.1",
    "song": {"title": "prop", "subTitle": "", "author": "a"},
    "audio": {
        "songFilename": "song.ogg",
        "songDuration": 30,
        "audioDataFilename": "AudioData.dat",
        "bpm": 120,
        "lufs": 0,
    },
    "difficultyBeatmaps": [
        {
            "characteristic": "Standard",
            "difficulty": "Expert",
            "beatmapAuthors": {"mappers": ["m"], "lighters": []},
            "noteJumpMovementSpeed": 16,
            "noteJumpStartBeatOffset": 0,
            "beatmapDataFilename": "Diff.dat",
            "lightshowDataFilename": "Lightshow.dat",
        }
    ],
}
AUDIO_V4 = {
    "version": "4.0.0",
    "songChecksum": "",
    "songSampleCount": 1323000,
    "songFrequency": 44100,
    "bpmData": [{"si": 0, "ei": 441000, "sb": 0, "eb": 20}, {"si": 441000, "ei": 1323000, "sb": 20, "eb": 60}],
    "lufsData": [],
}
DIFF_V4 = {
    "version": "4.1.0",
    "colorNotes": [{"b": 4, "r": 0, "i": 0}, {"b": 4.5, "r": 0, "i": 1}, {"b": 21, "r": 0, "i": 0}],
    "colorNotesData": [{"x": 1, "y": 0, "c": 0, "d": 1, "a": 0}, {"x": 2, "y": 1, "c": 1, "d": 3, "a": 0}],
    "bombNotes": [{"b": 5, "r": 0, "i": 0}],
    "bombNotesData": [{"x": 3, "y": 0}],
    "obstacles": [{"b": 18, "r": 0, "i": 0}],
    "obstaclesData": [{"d": 4, "x": 0, "y": 2, "w": 2, "h": 3}],
    "chains": [{"hb": 4.5, "tb": 4.75, "hr": 0, "tr": 0, "i": 1, "ci": 0}],
    "chainsData": [{"tx": 3, "ty": 2, "c": 3, "s": 1}],
    "arcs": [{"hb": 4, "tb": 21, "hr": 0, "tr": 0, "hi": 0, "ti": 0, "ai": 0}],
    "arcsData": [{"m": 1, "tm": 1, "a": 0}],
    "njsEvents": [],
    "njsEventData": [],
}
FOLDERS = {
    "v2": {"Info.dat": INFO_V2, "Diff.dat": DIFF_V2},
    "v3": {"Info.dat": INFO_V2, "Diff.dat": DIFF_V3},
    "v4": {"Info.dat": INFO_V4, "Diff.dat": DIFF_V4, "AudioData.dat": AUDIO_V4},
}

json_leaf = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.sampled_from([0, -1, 1, 8, 9, 100])
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=4)
)
json_value = st.recursive(
    json_leaf, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c, max_size=3), max_leaves=6
)


def _paths(node, prefix=()):
    """Every path (tuple of keys / indices) into a JSON tree, the root excluded."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


def _mutate(doc, data):
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, 3), label="n_mutations")):
        paths = _paths(doc)
        if not paths:
            break
        path = data.draw(st.sampled_from(paths), label="path")
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = data.draw(st.sampled_from(["drop", "replace", "replace", "duplicate", "scale"]), label="op")
        if op == "drop":
            del parent[key]
        elif op == "replace":
            parent[key] = data.draw(json_value, label="value")
        elif op == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
        elif op == "scale" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * data.draw(st.sampled_from([-1, 0, 1e6, 1e300, 0.5, 2**40]), label="k")
    return doc


def _load(folder: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy overflow warnings on absurd values are fine
        try:
            bm = load_beatmap(folder)
        except MapError as exc:
            assert exc.file, "every MapError names a file"
            return None
    assert isinstance(bm, Beatmap)
    assert np.all(np.diff(bm.notes.time) >= 0) and np.all(np.isfinite(bm.notes.time))
    return bm


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("beatmap_props")


def _write(folder: Path, files: dict[str, object]) -> None:
    for p in folder.iterdir():
        p.unlink()
    for name, content in files.items():
        (folder / name).write_bytes(content if isinstance(content, bytes) else json.dumps(content).encode())


@pytest.mark.parametrize("fmt", sorted(FOLDERS))
def test_base_maps_load(scratch, fmt):
    _write(scratch, FOLDERS[fmt])
    bm = _load(scratch)
    assert bm is not None and len(bm.notes) >= 2 and len(bm.walls) >= 1
    read_info(scratch)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    data=st.data(),
    fmt=st.sampled_from(sorted(FOLDERS)),
    target=st.sampled_from(["Info.dat", "Diff.dat", "AudioData.dat"]),
)
def test_mutated_json_only_raises_map_error(scratch, data, fmt, target):
    files = dict(FOLDERS[fmt])
    if target in files:
        files[target] = _mutate(files[target], data)
    _write(scratch, files)
    _load(scratch)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    data=st.data(),
    fmt=st.sampled_from(sorted(FOLDERS)),
    target=st.sampled_from(["Info.dat", "Diff.dat", "AudioData.dat"]),
)
def test_truncated_or_garbled_text_only_raises_map_error(scratch, data, fmt, target):
    files = dict(FOLDERS[fmt])
    if target in files:
        raw = json.dumps(files[target]).encode()
        how = data.draw(st.sampled_from(["truncate", "garble", "random"]), label="how")
        if how == "truncate":
            raw = raw[: data.draw(st.integers(0, len(raw) - 1), label="cut")]
        elif how == "garble":
            i = data.draw(st.integers(0, len(raw) - 1), label="at")
            raw = raw[:i] + data.draw(st.binary(min_size=1, max_size=4), label="bytes") + raw[i + 1 :]
        else:
            raw = data.draw(st.binary(max_size=64), label="bytes")
        files[target] = raw
    _write(scratch, files)
    _load(scratch)


def test_deep_nesting_and_missing_folder(scratch):
    files = dict(FOLDERS["v3"])
    files["Diff.dat"] = b"[" * 100000 + b"]" * 100000
    _write(scratch, files)
    with pytest.raises(MapError, match="invalid JSON"):
        load_beatmap(scratch)
    with pytest.raises(MapError, match="not found"):
        load_beatmap(scratch / "nope")
    _write(scratch, {})
    with pytest.raises(MapError, match="no Info.dat"):
        load_beatmap(scratch)
