"""A small synthetic map and plays for the viewer's tests and benchmark: every object kind, known verdicts.

The map (120 BPM, NJS 16, one Expert Standard difficulty): a red down arrow in lane 1, layer 0 at 4 s (the
known failure: nobody reaches it), a blue dot at 6 s, a bomb at 7 s, an arc from a red note at 8 s to 10 s,
a wall in lane 0 at 9 s, a chain from a blue up arrow at 12 s, and a two-lane wall over the centre at 14 s
that the head stands in. The player stands at the centre with both sabers held up outside the lanes
(x = ±1.7 m), swaying, so TorchSaber judges every note a miss and the centre wall a hit; :func:`cutting_play`
also cuts the blue dot well.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from generator.replay.types import NoteEvents, Recording
from psp.playtest import PlaytestData, band_labels

MISS_NOTE_TIME = 4.0  # the red arrow's song time (note 0)
UP = np.array([-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])  # controller +z turned to world +y


def write_map(root: Path, song_name: str = "Viewer test") -> Path:
    """A v3 map folder with one Expert Standard difficulty (see the module doc)."""
    root.mkdir(parents=True, exist_ok=True)
    info = {
        "_version": "2.0.0",
        "_songName": song_name,
        "_songAuthorName": "psp",
        "_levelAuthorName": "tests",
        "_beatsPerMinute": 120,
        "_difficultyBeatmapSets": [
            {
                "_beatmapCharacteristicName": "Standard",
                "_difficultyBeatmaps": [
                    {
                        "_difficulty": "Expert",
                        "_beatmapFilename": "E.dat",
                        "_noteJumpMovementSpeed": 16,
                        "_noteJumpStartBeatOffset": 0,
                    }
                ],
            }
        ],
    }
    notes = [
        {"b": 8, "x": 1, "y": 0, "c": 0, "d": 1, "a": 0},
        {"b": 12, "x": 2, "y": 1, "c": 1, "d": 8, "a": 0},
        {"b": 16, "x": 0, "y": 0, "c": 0, "d": 1, "a": 0},
        {"b": 24, "x": 3, "y": 0, "c": 1, "d": 0, "a": 0},
    ]
    diff = {
        "version": "3.2.0",
        "colorNotes": notes,
        "bombNotes": [{"b": 14, "x": 3, "y": 1}],
        "obstacles": [
            {"b": 18, "d": 2, "x": 0, "y": 0, "w": 1, "h": 5},
            {"b": 28, "d": 1, "x": 1, "y": 0, "w": 2, "h": 5},
        ],
        "sliders": [
            {"b": 16, "c": 0, "x": 0, "y": 0, "d": 1, "mu": 1, "tb": 20, "tx": 1, "ty": 2, "tc": 0, "tmu": 1, "m": 0}
        ],
        "burstSliders": [{"b": 24, "x": 3, "y": 0, "c": 1, "d": 0, "tb": 25, "tx": 3, "ty": 2, "sc": 4, "s": 1}],
        "bpmEvents": [],
    }
    (root / "Info.dat").write_text(json.dumps(info))
    (root / "E.dat").write_text(json.dumps(diff))
    return root


def standing_play(
    seconds: float = 16.0,
    rate: float = 90.0,
    sway: float = 0.25,
    head_x: float = 0.0,
    hands_x: float = 1.7,
    source: str = "synthetic:standing",
) -> Recording:
    """3-point poses of a player at the centre, sabers up outside the lanes (|x| ≥ 1.5 m: every note box, bomb
    and saber reach stays clear), swaying forward and back."""
    t = np.arange(0.0, seconds, 1.0 / rate)
    poses = np.zeros((len(t), 3, 7))
    poses[:, 0, :3] = np.stack([head_x + 0.03 * np.sin(t), 1.7 + 0.02 * np.sin(2 * t), 0.05 * np.cos(t)], -1)
    poses[:, 0, 6] = 1.0
    for dev, x in ((1, -hands_x), (2, hands_x)):
        phase = np.pi * (dev - 1)
        poses[:, dev, :3] = np.stack(
            [np.full_like(t, x), 1.0 + 0.1 * np.sin(3 * t + phase), sway * np.sin(3 * t + phase)], -1
        )
        a = 0.4 * np.sin(3 * t + phase)  # tilt the blade forward and back about x, on top of UP
        tilt = np.stack([np.sin(a / 2), 0 * a, 0 * a, np.cos(a / 2)], -1)
        poses[:, dev, 3:] = quat_mul(tilt, np.broadcast_to(UP, tilt.shape))
    return Recording(
        times=t,
        poses=poses,
        rate=rate,
        height=1.75,
        left_handed=False,
        events=NoteEvents.empty(),
        source=source,
        metadata={"difficulty": "Expert", "mode": "Standard"},
    )


GOOD_NOTE_TIME = 6.0  # the blue dot (note 1) that :func:`cutting_play` cuts


def cutting_play(**kw) -> Recording:
    """:func:`standing_play` whose right saber, from 5.6 to 6.4 s, stands at (0.3, 1.375, −0.3) and sweeps
    horizontally from pointing right to pointing left (180° about y, 5.8 → 6.2 s) through the blue dot at 6 s:
    a good cut (TorchSaber: pre 69, post 30 points)."""
    rec = standing_play(**kw)
    t, poses = rec.times, rec.poses.copy()
    sel = (t >= GOOD_NOTE_TIME - 0.4) & (t <= GOOD_NOTE_TIME + 0.4)
    phi = np.deg2rad(np.interp(t[sel], [GOOD_NOTE_TIME - 0.2, GOOD_NOTE_TIME + 0.2], [90.0, -90.0]))
    poses[sel, 2, :3] = (0.3, 1.375, -0.3)
    poses[sel, 2, 3:] = np.stack([0 * phi, np.sin(phi / 2), 0 * phi, np.cos(phi / 2)], -1)
    return Recording(
        times=t,
        poses=poses,
        rate=rec.rate,
        height=rec.height,
        left_handed=False,
        events=rec.events,
        source=rec.source,
        metadata=rec.metadata,
    )


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of xyzw quaternions (..., 4)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        -1,
    )


def playtest_case(bm, skill: dict, strata: list, failed=None, score: float = 0.5, plays: bool = False, **kw):
    """A PlaytestData of the map ``bm`` by a made-up panel (agent → skill, with their ``strata``): each agent fails
    the notes ``failed(agent, notes)`` marks (default: every note); ``plays`` gives each a standing play through
    it; ``kw`` goes to PlaytestData (viewer=…)."""
    panel = band_labels(pd.DataFrame({"player_id": list(skill), "skill": list(skill.values()), "stratum": strata}))
    panel = panel.assign(score=score, bombs_hit=0, walls_hit=0, height=1.75)
    band = panel.set_index("player_id")["band"]
    notes = pd.concat(
        [
            pd.DataFrame(
                {
                    "player_id": p,
                    "band": int(band.loc[p]),
                    "note": np.arange(len(bm.notes)),
                    "time": bm.notes.time,
                    "x": bm.notes.x,
                    "y": bm.notes.y,
                    "direction": bm.notes.direction,
                    "failed": True if failed is None else failed(p, bm.notes),
                }
            )
            for p in skill
        ],
        ignore_index=True,
    )
    if plays:
        recs = {p: standing_play(rate=60.0, head_x=0.1 * k) for k, p in enumerate(skill)}
        kw = dict(kw, beatmap=bm, trajectories={p: (r.times, r.poses) for p, r in recs.items()})
    return PlaytestData("m", "Viewer test · Expert", "Expert", 16.0, panel, notes, bm.notes.time, 1, 2, **kw)
