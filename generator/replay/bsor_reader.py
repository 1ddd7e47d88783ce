"""BeatLeader BS-Open-Replay (.bsor) reader → ``Recording``.

Layout (BeatLeader/BS-Open-Replay README): int32 magic 0x442d3d69, byte version, then sections each
opened by a marker byte: 0 info, 1 frames, 2 notes, 3 walls, 4 heights, 5 pauses, and optionally
6 controller offsets, 7 user data. Everything is little-endian; strings are int32 length + UTF-8.

Written from the spec instead of wrapping py-bsor so that every truncation/corruption is a clean
``ReplayError`` naming the field, and frames are read in one ``np.frombuffer`` (no per-frame loop).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from generator.replay._cursor import Cursor, read_bounded
from generator.replay.types import NoteEvents, Recording
from generator.replay.validate import finish_poses

_HASH = re.compile(r"(?:custom_level_)?([0-9A-Fa-f]{40})(?![0-9A-Fa-f])")
BSOR_MAGIC = 0x442D3D69
MAX_VERSION = 1
# note events allocate ~190 bytes each before their records are read: a count is refused past this (the densest
# maps run ≈ 20 notes/s, so 250 000 is ≈ 3.5 h of them; the shared replays hold ≤ 1 645)
MAX_NOTES = 250_000

FRAME_DTYPE = np.dtype([("time", "<f4"), ("fps", "<i4"), ("pose", "<f4", (3, 7))])  # 92 bytes
NOTE_HEAD = struct.Struct("<iffi")  # noteID, eventTime, spawnTime, eventType
CUT = struct.Struct("<4Bf3fiff3f3fffff")  # 72 bytes
WALL_DTYPE = np.dtype([("id", "<i4"), ("energy", "<f4"), ("time", "<f4"), ("spawn_time", "<f4")])
HEIGHT_DTYPE = np.dtype([("height", "<f4"), ("time", "<f4")])
PAUSE_DTYPE = np.dtype([("duration", "<i8"), ("time", "<f4")])

INFO_FIELDS = (
    "version",
    "gameVersion",
    "timestamp",
    "playerId",
    "playerName*",
    "platform",
    "trackingSystem",
    "hmd",
    "controller",
    "songHash",
    "songName*",
    "mapper*",
    "difficulty",
)


def _string_maybe_utf16(cur: Cursor, field: str) -> str:
    """Some BeatLeader versions wrote the UTF-16 char count instead of the byte count for names.

    Like the reference decoders, extend the string byte by byte while the following int32 (the next
    string's length) is implausible (< 0 or > 100)."""
    n = cur.i32(field)
    if n < 0 or n > cur.remaining:
        raise cur.fail(f"impossible string length {n}", field)
    start = cur.pos
    cur.pos += n
    while True:
        nxt = cur.peek_i32()
        if nxt is None:
            raise cur.fail("file truncated inside info strings", field)
        if 0 <= nxt <= 100:
            break
        cur.pos += 1
    return bytes(cur.data[start : cur.pos]).decode("utf-8", errors="replace")


def _section(cur: Cursor, expected: int, name: str) -> None:
    got = cur.u8(name)
    if got != expected:
        raise cur.fail(f"section marker should be {expected}, found {got} (corrupted file)", name)


def _read_info(cur: Cursor) -> dict:
    _section(cur, 0, "info")
    info: dict = {}
    for f in INFO_FIELDS:
        if f.endswith("*"):
            info[f[:-1]] = _string_maybe_utf16(cur, f"info.{f[:-1]}")
        else:
            info[f] = cur.string(f"info.{f}")
    info["score"] = cur.i32("info.score")
    for f in ("mode", "environment", "modifiers"):
        info[f] = cur.string(f"info.{f}")
    info["jumpDistance"] = cur.f32("info.jumpDistance")
    info["leftHanded"] = cur.bool("info.leftHanded")
    for f in ("height", "startTime", "failTime", "speed"):
        info[f] = cur.f32(f"info.{f}")
    return info


def _read_notes(cur: Cursor) -> NoteEvents:
    _section(cur, 2, "notes")
    n = cur.count("notes.count", NOTE_HEAD.size, MAX_NOTES)
    data, pos = cur.data, cur.pos
    ids = np.empty(n, np.int64)
    ev_t = np.empty(n, np.float64)
    sp_t = np.empty(n, np.float64)
    etype = np.empty(n, np.int64)
    cut = np.full((n, 17), np.nan)  # saberSpeed, dir3, saberType, timeDev, cutDev, point3,
    flags = np.zeros((n, 4), bool)  # normal3, dist, angle, before, after
    has_cut = np.zeros(n, bool)
    cut_valid = np.zeros(n, bool)
    for i in range(n):
        if cur.end - pos < NOTE_HEAD.size:
            cur.pos = pos
            cur.need(NOTE_HEAD.size, f"notes[{i}]")
        nid, et, st, ty = NOTE_HEAD.unpack_from(data, pos)
        pos += NOTE_HEAD.size
        if ty not in (0, 1, 2, 3):
            raise cur.fail(f"event type {ty} is not 0-3 (corrupted file)", f"notes[{i}].eventType")
        ids[i], ev_t[i], sp_t[i], etype[i] = nid, et, st, ty
        if ty <= 1:
            if cur.end - pos < CUT.size:
                cur.pos = pos
                cur.need(CUT.size, f"notes[{i}].cut")
            v = CUT.unpack_from(data, pos)
            pos += CUT.size
            flags[i] = [b == 1 for b in v[:4]]
            cut[i] = v[4:]
            has_cut[i] = True
            cut_valid[i] = all(b <= 1 for b in v[:4]) and v[8] in (0, 1)
    cur.pos = pos
    if not (np.isfinite(ev_t).all() and np.isfinite(sp_t).all()):
        bad = int(np.flatnonzero(~(np.isfinite(ev_t) & np.isfinite(sp_t)))[0])
        raise cur.fail("non-finite event/spawn time", f"notes[{bad}].eventTime")
    # Quest (oculus) BeatLeader builds write garbage cut records for bad cuts (flag bytes ≠ 0/1,
    # saberType 31332, saberSpeed 250, ...): such records are kept raw but marked invalid, and their
    # ratings/distances/speeds become NaN like a miss.
    cut_valid &= np.isfinite(cut).all(axis=1)
    before, after = cut[:, 15], cut[:, 16]
    rated = np.where(cut_valid[:, None], cut, np.nan)
    extra = {
        "has_cut": has_cut,
        "cut_valid": cut_valid,
        "speed_ok": flags[:, 0],
        "direction_ok": flags[:, 1],
        "saber_type_ok": flags[:, 2],
        "was_cut_too_soon": flags[:, 3],
        "saber_direction": cut[:, 1:4],
        "saber_type": np.where(has_cut, cut[:, 4], -1).astype(np.int64),
        "time_deviation": cut[:, 5],
        "cut_dir_deviation": cut[:, 6],
        "cut_point": cut[:, 7:10],
        "cut_normal": cut[:, 10:13],
        "cut_angle": cut[:, 14],
        "before_raw": before.copy(),
        "after_raw": after.copy(),
    }
    extra.update(decode_note_ids(ids))
    return NoteEvents(
        note_id=ids,
        event_time=ev_t,
        spawn_time=sp_t,
        event_type=etype,
        pre=np.clip(rated[:, 15], 0.0, 1.0),
        post=np.clip(rated[:, 16], 0.0, 1.0),
        cut_distance=rated[:, 13],
        saber_speed=rated[:, 0],
        extra=extra,
    )


def decode_note_ids(ids: np.ndarray) -> dict[str, np.ndarray]:
    """Split noteID = scoringType·10000 + lineIndex·1000 + lineLayer·100 + colorType·10 + cutDirection.

    Plain base-10 digits as BeatLeader writes them (the scoring digit is the game's ScoringType + 2,
    0 in replays older than that field); bombs appear as colour digit 3, direction 9
    (e.g. 20039, 21039 in king-for-a-day), consumers should identify bombs by event_type."""
    ids = np.asarray(ids, np.int64)
    a = np.abs(ids)
    return {
        "scoring_type": a // 10000,
        "line_index": (a // 1000) % 10,
        "line_layer": (a // 100) % 10,
        "color_type": (a // 10) % 10,
        "cut_direction": a % 10,
    }


def song_hash(raw: str) -> str:
    """The map's 40-hex SHA-1 (upper case) from the recorded hash, which may carry a folder suffix
    (bang-normal: ``8D0E…DBDC_1677a (BrightKnight - Bang!)``); the raw text if it has none."""
    m = _HASH.match(raw.strip())
    return m.group(1).upper() if m else raw


@dataclass
class _Sections:
    """The sections after BSOR's info block, as read."""

    frames: np.ndarray
    events: NoteEvents
    walls: np.ndarray
    heights: np.ndarray
    pauses: np.ndarray
    offsets: dict[str, int]  # section name → byte offset
    controller_offsets: np.ndarray | None = None
    user_data: dict[str, bytes] = field(default_factory=dict)


def parse_bsor(data: bytes, file: str) -> Recording:
    """Parse BSOR bytes (already in memory) into a Recording."""
    cur = Cursor(data, file)
    magic = cur.i32("magic") & 0xFFFFFFFF
    if magic != BSOR_MAGIC:
        raise cur.fail(f"not a BSOR file (magic {magic:#010x}, expected {BSOR_MAGIC:#010x})", "magic")
    version = cur.u8("version")
    if version < 1 or version > MAX_VERSION:
        raise cur.fail(f"unsupported BSOR version {version} (reader knows 1..{MAX_VERSION})", "version")
    info = _read_info(cur)
    sec = _read_sections(cur)
    fr = sec.frames
    with np.errstate(invalid="ignore"):  # signalling NaNs in float32 warn on widening; finish_poses rejects them
        t64, p64 = fr["time"].astype(np.float64), fr["pose"].astype(np.float64)
    times, poses, dropped = finish_poses(t64, p64, file, "frames")
    pos_fps = fr["fps"][fr["fps"] > 0]
    dt = np.diff(times)
    dt = dt[dt > 0]
    rate = float(np.median(pos_fps)) if pos_fps.size else (float(1.0 / np.median(dt)) if dt.size else float("nan"))
    height, height_source = _player_height(info, sec.heights, poses)
    meta = _metadata(info, version, sec, dropped)
    meta.update(player_height=height, height_source=height_source)
    return Recording(
        times=times,
        poses=poses,
        rate=rate,
        height=height,
        left_handed=bool(info["leftHanded"]),
        events=sec.events,
        recorded_score=int(info["score"]),
        source=file,
        metadata=meta,
    )


def _read_sections(cur: Cursor) -> _Sections:
    """Frames, notes, walls, heights and pauses, then the optional controller offsets and user data; nothing
    may follow."""
    offsets: dict[str, int] = {"frames": cur.pos}
    _section(cur, 1, "frames")
    nf = cur.count("frames.count", FRAME_DTYPE.itemsize)
    fr = cur.array(FRAME_DTYPE, nf, "frames")
    offsets["notes"] = cur.pos
    events = _read_notes(cur)
    offsets["walls"] = cur.pos
    _section(cur, 3, "walls")
    walls = cur.array(WALL_DTYPE, cur.count("walls.count", WALL_DTYPE.itemsize), "walls")
    _section(cur, 4, "heights")
    heights = cur.array(HEIGHT_DTYPE, cur.count("heights.count", HEIGHT_DTYPE.itemsize), "heights")
    _section(cur, 5, "pauses")
    pauses = cur.array(PAUSE_DTYPE, cur.count("pauses.count", PAUSE_DTYPE.itemsize), "pauses")
    sec = _Sections(fr, events, walls, heights, pauses, offsets)
    if cur.remaining:
        _section(cur, 6, "controllerOffsets")
        sec.controller_offsets = cur.array(np.dtype("<f4"), 14, "controllerOffsets").reshape(2, 7).astype(np.float64)
    if cur.remaining:
        _section(cur, 7, "userData")
        nu = cur.count("userData.count", 8)
        for i in range(nu):
            key = cur.string(f"userData[{i}].key")
            size = cur.count(f"userData[{i}].size", 1)
            sec.user_data[key] = cur.raw(size, f"userData[{i}].bytes")
    if cur.remaining:
        raise cur.fail(f"{cur.remaining} unexpected bytes after the last section", "end")
    return sec


def _player_height(info: dict, heights: np.ndarray, poses: np.ndarray) -> tuple[float, str]:
    """The player's height and where it came from: the info block, else the heights section, else the head."""
    height = float(info["height"])
    if np.isfinite(height) and height > 0:
        return height, "info.height"
    if heights.size:
        return float(np.median(heights["height"])), "heights section (median)"
    if poses.shape[0]:
        return float(np.median(poses[:, 0, 1])), "head y (median): headset, not body, height"
    return float("nan"), "unknown"


def _metadata(info: dict, version: int, sec: _Sections, dropped: np.ndarray) -> dict:
    """The Recording's metadata: the info block's fields and the other sections, in the reader's key order
    (``player_height`` and ``height_source`` filled in by the caller)."""
    fps, walls, heights, pauses = sec.frames["fps"], sec.walls, sec.heights, sec.pauses
    pos_fps = fps[fps > 0]
    return {
        "format": "bsor",
        "bsor_version": version,
        "difficulty": info["difficulty"],
        "mode": info["mode"],
        "song_hash": song_hash(info["songHash"]),
        "song_hash_raw": info["songHash"],
        "song_name": info["songName"],
        "mapper": info["mapper"],
        "jump_distance": float(info["jumpDistance"]),
        "player_height": None,
        "height_source": None,
        "fps": float(np.median(pos_fps)) if pos_fps.size else float("nan"),
        "frame_fps": fps[~dropped].astype(np.int64) if dropped.size else fps.astype(np.int64),
        "modifiers": [m for m in info["modifiers"].split(",") if m],
        "walls": {k: walls[k].astype(np.float64 if k != "id" else np.int64) for k in WALL_DTYPE.names},
        "heights": {k: heights[k].astype(np.float64) for k in HEIGHT_DTYPE.names},
        "pauses": {"duration": pauses["duration"].astype(np.int64), "time": pauses["time"].astype(np.float64)},
        "controller_offsets": sec.controller_offsets,
        "user_data": sec.user_data,
        "n_frames_raw": int(len(sec.frames)),
        "dropped_frames": np.flatnonzero(dropped),
        "player_id": info["playerId"],
        "platform": info["platform"],
        "hmd": info["hmd"],
        "controller": info["controller"],
        "game_version": info["gameVersion"],
        "timestamp": info["timestamp"],
        "environment": info["environment"],
        "info": info,
        "section_offsets": sec.offsets,
    }


def read_bsor(path: str | Path) -> Recording:
    """Read a ``.bsor`` file. Raises ReplayError (naming file and field) on any malformed input."""
    path = Path(path)
    data = read_bounded(path)
    return parse_bsor(data, str(path))
