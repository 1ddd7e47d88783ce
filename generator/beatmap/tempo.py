"""Build the piecewise tempo map (beats → seconds) from the tempo data the game honours.

Two shapes of input exist:

* BPM change events (v3 ``bpmEvents`` {b, m}; v2 ``_events`` of type 100 with ``_floatValue``): the
  tempo before the first event is the Info BPM; at each event's beat the tempo becomes its value.
* Audio regions (v4 ``AudioData.dat`` ``bpmData`` {si, ei, sb, eb} and the older ``BPMInfo.dat``
  ``_regions`` {_startSampleIndex, _endSampleIndex, _startBeat, _endBeat}): region i spans beats
  [sb, eb) over samples [si, ei), so its tempo is (eb − sb) / ((ei − si) / frequency / 60) and it
  starts at song time si / frequency.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generator.errors import MapError

from ._fields import column, get, items, load_json, obj
from .types import TempoMap


def from_bpm_events(
    base_bpm: float, beats: np.ndarray, bpms: np.ndarray, *, file: Path | None = None, field: str = "bpmEvents"
) -> TempoMap:
    """Tempo map from BPM change events (unsorted allowed; at equal beats the later event wins)."""
    beats = np.asarray(beats, dtype=np.float64)
    bpms = np.asarray(bpms, dtype=np.float64)
    bad = np.flatnonzero(~(bpms > 0))
    if bad.size:
        i = int(bad[0])
        raise MapError(f"BPM must be > 0, found {bpms[i]!r}", file=file, field=f"{field}[{i}]")
    order = np.argsort(beats, kind="stable")
    beats, bpms = beats[order], bpms[order]
    keep = beats >= 0  # events before the song start only matter through their value at beat 0
    if (~keep).any():
        last_neg = np.flatnonzero(~keep)[-1]
        base_bpm = float(bpms[last_neg])
        beats, bpms = beats[keep], bpms[keep]
    seg_beats = np.concatenate([[0.0], beats])
    seg_bpms = np.concatenate([[float(base_bpm)], bpms])
    # equal beats: keep the last of each run
    last = np.ones(seg_beats.shape[0], dtype=bool)
    last[:-1] = seg_beats[1:] != seg_beats[:-1]
    seg_beats, seg_bpms = seg_beats[last], seg_bpms[last]
    return _accumulate(seg_beats, seg_bpms, 0.0)


def _accumulate(beats: np.ndarray, bpms: np.ndarray, start_seconds: float) -> TempoMap:
    seconds = np.empty_like(beats)
    seconds[0] = start_seconds
    if beats.shape[0] > 1:
        seconds[1:] = start_seconds + np.cumsum(np.diff(beats) * 60.0 / bpms[:-1])
    return TempoMap(beats, bpms, seconds)


def from_regions(
    si: np.ndarray, ei: np.ndarray, sb: np.ndarray, eb: np.ndarray, frequency: float, *, file: Path, field: str
) -> TempoMap:
    """Tempo map from audio regions (samples ↔ beats)."""
    if not frequency > 0:
        raise MapError(f"sample frequency must be > 0, found {frequency!r}", file=file, field="songFrequency")
    for arr, key in ((ei - si, "samples"), (eb - sb, "beats")):
        bad = np.flatnonzero(~(arr > 0))
        if bad.size:
            i = int(bad[0])
            raise MapError(f"region must span a positive number of {key}", file=file, field=f"{field}[{i}]")
    order = np.argsort(sb, kind="stable")
    si, ei, sb, eb = si[order], ei[order], sb[order], eb[order]
    bpms = (eb - sb) / ((ei - si) / frequency / 60.0)
    secs = si / frequency
    beats = sb.copy()
    if beats[0] != 0.0:  # extend the first region back to beat 0
        secs = np.concatenate([[secs[0] - beats[0] * 60.0 / bpms[0]], secs])
        bpms = np.concatenate([[bpms[0]], bpms])
        beats = np.concatenate([[0.0], beats])
        if beats[1] < 0:
            raise MapError("regions must not start before beat 0", file=file, field=f"{field}[0]")
    keep = np.ones(beats.shape[0], dtype=bool)
    keep[:-1] = beats[1:] != beats[:-1]
    return TempoMap(beats[keep], bpms[keep], secs[keep])


def read_audio_data(path: Path) -> tuple[TempoMap, float | None, dict]:
    """Read a v4 AudioData.dat or a v2-style BPMInfo.dat: (tempo map, audio length in s, metadata)."""
    d = obj(load_json(path), path, "")
    if "bpmData" in d or "songFrequency" in d and "_regions" not in d:
        freq = get(d, "songFrequency", path, "", "number")
        count = get(d, "songSampleCount", path, "", "number", None)
        rows = items(d, "bpmData", path, required=True)
        key = "bpmData"
        names = ("si", "ei", "sb", "eb")
    else:
        freq = get(d, "_songFrequency", path, "", "number")
        count = get(d, "_songSampleCount", path, "", "number", None)
        rows = items(d, "_regions", path, required=True)
        key = "_regions"
        names = ("_startSampleIndex", "_endSampleIndex", "_startBeat", "_endBeat")
    if not rows:
        raise MapError("no tempo regions", file=path, field=key)
    si, ei, sb, eb = (column(rows, n, path, key) for n in names)
    tempo = from_regions(si, ei, sb, eb, freq, file=path, field=key)
    length = count / freq if count is not None and count > 0 else None
    meta = {"regions": len(rows), "song_frequency": freq, "song_sample_count": count}
    return tempo, length, meta
