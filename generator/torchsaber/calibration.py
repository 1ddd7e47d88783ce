"""Placement residuals against notes recorded in the game (``shared/data/note-motion``).

Each file ``<time>_<noteID>.csv`` (columns time,posx,posy,posz,rotx,roty,rotz,rotw) is one note's
position and rotation on every frame of its jump. We pair it with the map note of that time and id,
place the note with :mod:`placement` (the replay's head for the head pull and look-at), and measure
the distance between the two positions and the angle between the two orientations.

The second half checks rules of the game against what replays recorded (``docs/TORCHSABER-RULES.md``):
the game's smoothed saber speed against each cut's recorded ``saberSpeed``, the recorded direction flags
against the game's angle rule, and it rebuilds the notes of a replay whose map is absent from its note
events, so the verdicts of such a replay can be compared too.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from generator.beatmap.types import (
    KIND_ARC_HEAD,
    KIND_CHAIN_HEAD,
    KIND_CHAIN_LINK,
    KIND_NORMAL,
    Beatmap,
    Bombs,
    ColorNotes,
    TempoMap,
    Walls,
)
from generator.replay.features import quat_to_matrix
from generator.replay.types import EVENT_BOMB, EVENT_GOOD, Recording
from generator.torchsaber.events import match_notes
from generator.torchsaber.placement import look_angles, note_tracks, positions, to_note_frame
from generator.torchsaber.rating import recorded_cut_frames, recorded_note_centers
from generator.torchsaber.saber import saber_segment


def read_note_motion(folder: str | Path) -> list[tuple[float, int, np.ndarray]]:
    """(song time, note id, rows (R, 8)) for every CSV in ``folder``."""
    out = []
    for f in sorted(Path(folder).glob("*.csv")):
        t, nid = f.stem.split("_")
        rows = np.loadtxt(f, delimiter=",", skiprows=1, ndmin=2)
        out.append((float(t), int(nid), rows))
    return out


def placement_residuals(
    beatmap: Beatmap, recording: Recording, folder: str | Path, last_seconds: float | None = None
) -> dict[str, np.ndarray]:
    """Per-frame position error (m) and orientation error (degrees) over every recorded note's life.

    ``last_seconds`` keeps only the frames within that long before the note's time (None: all).
    """
    n = beatmap.notes
    ids = 30000 + n.x * 1000 + n.y * 100 + n.color * 10 + n.direction
    tr = note_tracks(beatmap, recording.height, recording.metadata.get("jump_distance"), "cpu")
    head_t = np.asarray(recording.times, np.float64)
    pos_err, rot_err, dts = [], [], []
    for t_note, nid, rows in read_note_motion(folder):
        cand = np.flatnonzero((np.abs(n.time - t_note) < 2e-3) & (ids == nid))
        if cand.size == 0:
            continue
        i = int(cand[0])
        t = rows[:, 0]
        keep = np.ones(t.shape[0], bool) if last_seconds is None else (t >= t_note - last_seconds)
        t, rows = t[keep], rows[keep]
        if t.size == 0:
            continue
        head = np.stack([np.interp(t, head_t, recording.poses[:, 0, k]) for k in range(3)], -1)
        sub = tr.take(torch.full((t.shape[0],), i, dtype=torch.long))
        tt = torch.as_tensor(t, dtype=torch.float64)
        hd = torch.as_tensor(head, dtype=torch.float32)
        c = positions(sub, tt, hd[:, 2])
        yaw, pitch = look_angles(sub, tt, c, hd)
        pos_err.append(np.linalg.norm(c.numpy() - rows[:, 1:4], axis=1))
        # orientation: our world→note map applied to the recorded axes should give the identity
        m = quat_to_matrix(rows[:, 4:8])  # (R, 3, 3) columns = note axes
        axes = torch.as_tensor(np.transpose(m, (0, 2, 1)), dtype=torch.float32)  # rows = note axes (world)
        roll = (torch.cos(sub.roll).unsqueeze(-1), torch.sin(sub.roll).unsqueeze(-1))
        local = to_note_frame(axes, roll, yaw.unsqueeze(-1), pitch.unsqueeze(-1)).numpy()  # ≈ identity
        tr_ = np.clip((np.trace(local, axis1=1, axis2=2) - 1) / 2, -1, 1)
        rot_err.append(np.degrees(np.arccos(tr_)))
        dts.append(t - t_note)
    if not pos_err:
        return {"position": np.zeros(0), "rotation": np.zeros(0), "dt": np.zeros(0), "notes": 0}
    return {
        "position": np.concatenate(pos_err),
        "rotation": np.concatenate(rot_err),
        "dt": np.concatenate(dts),
        "notes": len(pos_err),
    }


def summarize(err: np.ndarray) -> dict[str, float]:
    return {"mean": float(err.mean()), "p95": float(np.percentile(err, 95)), "max": float(err.max())}


def cut_centre_residuals(beatmap: Beatmap, recording: Recording) -> np.ndarray:
    """Distance (m) between our note centre and the game's at every recorded good cut.

    The game's centre comes from the cut's recorded point, normal and distance
    (:func:`generator.torchsaber.rating.recorded_note_centers`); ours is placed on the event's frame with
    that frame's head. Checks placement on replays without note-motion files (other heights, jump
    distances and speeds)."""
    m = match_notes(beatmap, recording.events)
    ev = recording.events
    k = np.flatnonzero((m >= 0) & (ev.event_type[np.clip(m, 0, None)] == EVENT_GOOD))
    if k.size == 0:
        return np.zeros(0)
    j = m[k]
    times = np.asarray(recording.times, np.float64)
    f = recorded_cut_frames(times, ev.event_time[j])
    tr = note_tracks(beatmap, recording.height, recording.metadata.get("jump_distance"), "cpu")
    ours = positions(
        tr.take(torch.as_tensor(k)),
        torch.as_tensor(times[f]),
        torch.as_tensor(recording.poses[f, 0, 2], dtype=torch.float32),
    ).numpy()
    return np.linalg.norm(ours - recorded_note_centers(ev)[j], axis=1)


# --------------------------------------------------------------------------- the game's rules checked on replays

GAME_SPEED_CAP = 100.0  # SaberMovementData.kOutOfRangeBladeSpeed (m/s): faster frames count as this
GAME_SPEED_UP = 24.0  # kSmoothUpBladeSpeedCoef (1/s): the speed rises by Lerp(·, dt·24) ...
GAME_SPEED_DOWN = 2.0  # kSmoothDownBladeSpeedCoef (1/s): ... and decays by Lerp(·, dt·2)
GAME_MIN_DT = 1e-4  # frames closer than this (s) leave the speed unchanged


def game_blade_speed(times: np.ndarray, tip: np.ndarray) -> np.ndarray:
    """The game's saber speed (F,) at every frame: ``SaberMovementData.AddNewData`` (decompiled game).

    Per frame the tip's speed b = |Δtip| / Δt (capped at 100 m/s) pulls the kept speed s toward it:
    s ← s + (b − s)·clamp(Δt·24) when b ≥ s, s + (b − s)·clamp(Δt·2) when b < s (Unity's Lerp clamps its
    parameter). ``speedOK`` of a cut is s > 2 m/s on the cut frame. Sequential over frames: a calibration
    helper (the recorded ``saberSpeed`` of every cut is this value), not the simulator's hot path."""
    t = np.asarray(times, np.float64)
    p = np.asarray(tip, np.float64)
    out = np.zeros(t.shape[0])
    s = 0.0
    for f in range(1, t.shape[0]):
        dt = t[f] - t[f - 1]
        if dt > GAME_MIN_DT:
            b = min(float(np.linalg.norm(p[f] - p[f - 1])) / dt, GAME_SPEED_CAP)
            s += (b - s) * min(max(dt * (GAME_SPEED_DOWN if b < s else GAME_SPEED_UP), 0.0), 1.0)
        out[f] = s
    return out


def valid_cuts(recording: Recording) -> np.ndarray:
    """Indices of the events with a readable cut record (good and bad cuts the reader found sane)."""
    ev = recording.events
    x = ev.extra
    ok = np.asarray(x["has_cut"], bool) & np.asarray(x.get("cut_valid", np.ones(len(ev), bool)), bool)
    return np.flatnonzero(ok)


def speed_residuals(recording: Recording, blade_length: float = 1.0) -> np.ndarray:
    """Our :func:`game_blade_speed` (tip ``blade_length`` m along the controller's +z) minus the recorded
    ``saberSpeed`` at every readable cut (m/s). Near 0 only for the game's blade length and speed rule.
    Cuts whose recorded speed is not a speed the game can hold (outside [0, 100] m/s: king-for-a-day's
    BSOR writer left 1e9 in every one) are left out."""
    ev = recording.events
    idx = valid_cuts(recording)
    idx = idx[np.isfinite(ev.saber_speed[idx]) & (ev.saber_speed[idx] >= 0) & (ev.saber_speed[idx] <= GAME_SPEED_CAP)]
    saber = np.asarray(ev.extra["saber_type"])
    out = np.full(idx.shape[0], np.nan)
    for s in (0, 1):
        k = np.flatnonzero(saber[idx] == s)
        if k.size == 0:
            continue
        _, tip = saber_segment(torch.as_tensor(np.asarray(recording.poses[:, 1 + s], np.float64)), blade_length)
        speed = game_blade_speed(recording.times, tip.numpy())
        out[k] = speed[recorded_cut_frames(recording.times, ev.event_time[idx[k]])] - ev.saber_speed[idx[k]]
    return out


def direction_flag_mismatches(recording: Recording, tolerance: float) -> tuple[int, int]:
    """(mismatches, arrow cuts checked): readable cuts of arrow notes whose recorded ``directionOK``
    differs from |recorded cutDirDeviation| < ``tolerance`` (the game's rule, NoteBasicCutInfoHelper)."""
    ev = recording.events
    idx = valid_cuts(recording)
    arrow = np.asarray(ev.extra["cut_direction"])[idx] != 8
    idx = idx[arrow]
    dev = np.abs(np.asarray(ev.extra["cut_dir_deviation"], np.float64)[idx])
    ok = np.asarray(ev.extra["direction_ok"], bool)[idx]
    return int(((dev < tolerance) != ok).sum()), int(idx.shape[0])


def beatmap_from_events(recording: Recording, njs: float) -> Beatmap:
    """The colour notes of a replay's map rebuilt from its note events, for a replay whose map is absent.

    Every colour note the game spawned has an event (cut or miss) whose note id carries its lane, layer,
    colour, cut direction and scoring type, and whose spawn time is the note's time. Not recoverable:
    bombs that were not hit, walls, v3 angle offsets (taken as 0); so only the notes' verdicts and swings
    are comparable. ``njs``: the note jump speed (:func:`fit_note_speed`); the jump distance is the
    recording's own."""
    ev = recording.events
    keep = _note_events(recording)
    nid = ev.note_id[keep]
    scoring = nid // 10000
    kind = np.select(
        [scoring == 6, scoring == 7, (scoring == 4) | (scoring == 5)],
        [KIND_CHAIN_HEAD, KIND_CHAIN_LINK, KIND_ARC_HEAD],
        KIND_NORMAL,
    )
    x, y = (nid // 1000) % 10, (nid // 100) % 10
    t = ev.spawn_time[keep].astype(np.float64)
    notes = ColorNotes(
        time=t,
        beat=t.copy(),
        x=x,
        y=y,
        color=(nid // 10) % 10,
        direction=nid % 10,
        angle=np.zeros(t.shape[0]),
        kind=kind,
        pos_x=x.astype(np.float64),
        pos_y=y.astype(np.float64),
    )
    f0, i0 = np.zeros(0), np.zeros(0, np.int64)
    jd = float(recording.metadata.get("jump_distance") or 0.0)
    return Beatmap(
        notes=notes,
        bombs=Bombs(f0, f0, i0, i0),
        walls=Walls(f0, f0, f0, i0, i0, i0, i0),
        tempo=TempoMap.constant(60.0),
        bpm=60.0,
        njs=float(njs),
        jump_offset=0.0,
        half_jump_beats=jd / (2.0 * njs),
        jump_duration=jd / njs,
        jump_distance=jd,
        characteristic=str(recording.metadata.get("mode", "Standard")),
        difficulty=str(recording.metadata.get("difficulty", "")),
        song_duration=float(t.max()) if t.size else 0.0,
        version="from-events",
        source="replay events",
    )


def _note_events(recording: Recording) -> np.ndarray:
    """The colour-note events (not bombs) in spawn-time order: event ``k[i]`` is note i of
    :func:`beatmap_from_events`."""
    ev = recording.events
    keep = np.flatnonzero(ev.event_type != EVENT_BOMB)
    return keep[np.argsort(ev.spawn_time[keep], kind="stable")]


def fit_note_speed(recording: Recording, lo: float = 5.0, hi: float = 30.0) -> float:
    """The note jump speed (m/s) whose placement (:mod:`placement`, the recording's jump distance and head)
    puts the notes' centres where the game recorded them at the good cuts: a golden-section search on
    the mean distance over [``lo``, ``hi``] (the shared maps have 10-23 m/s; the game's defaults are 10-16).
    For replays without their map (the recording does not carry the NJS)."""
    ev = recording.events
    g = valid_cuts(recording)
    g = g[ev.event_type[g] == EVENT_GOOD]
    rec_c = recorded_note_centers(ev)[g]
    frames = recorded_cut_frames(recording.times, ev.event_time[g])
    order = _note_events(recording)
    note_of = np.empty(len(ev), np.int64)
    note_of[order] = np.arange(order.shape[0])
    k = note_of[g]

    def err(njs: float) -> float:
        bm = beatmap_from_events(recording, njs)
        tr = note_tracks(bm, recording.height, bm.jump_distance, "cpu")
        c = positions(
            tr.take(torch.as_tensor(k)),
            torch.as_tensor(np.asarray(recording.times)[frames]),
            torch.as_tensor(recording.poses[frames, 0, 2], dtype=torch.float32),
        ).numpy()
        return float(np.linalg.norm(c - rec_c, axis=1).mean())

    phi = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    for _ in range(40):
        c1, c2 = b - phi * (b - a), a + phi * (b - a)
        if err(c1) < err(c2):
            b = c2
        else:
            a = c1
    return 0.5 * (a + b)
