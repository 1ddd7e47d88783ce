"""XROR (MetaGuard/xror, BOXRR-23) reader → ``Recording``.

An XROR file is one BSON document: ``info`` (hardware.devices with per-device ``axes``; software.
activity with the Beat Saber fields), ``frames`` (fpzip float32 2-D array: time + one column per
device axis) and ``events`` (per type: ``attr`` names, ``floatData`` fpzip array of time + the first
float attributes, ``otherData`` rows with the remaining attributes).

Mapping to ``Recording`` (checked against the BSOR of the same play, see tests):
- coordinates: XROR's convention is Unity's (x right, y up, z forward, metres), as in BSOR: identity;
- quaternion: axes ``i, j, k, 1`` are x, y, z, w; columns are found by axis name, not position;
- devices: by ``joint`` HEAD / HAND_LEFT / HAND_RIGHT (falling back to file order);
- time: the frame time column as stored (BOXRR-23's Beat Saber files keep BSOR song time).
Note events: ``gc`` good, ``bc`` bad, ``m`` miss, ``b`` bomb, merged by ``order`` when present else
by time (stable), which reproduces BSOR's recording order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generator.errors import ReplayError
from generator.replay._cursor import read_bounded
from generator.replay.bson_lite import decode_bson
from generator.replay.bsor_reader import decode_note_ids, song_hash
from generator.replay.fpzip_safe import decompress_many
from generator.replay.types import EVENT_BAD, EVENT_BOMB, EVENT_GOOD, EVENT_MISS, NoteEvents, Recording
from generator.replay.validate import finish_poses

JOINTS = ("HEAD", "HAND_LEFT", "HAND_RIGHT")
POSE_AXES = ("x", "y", "z", "i", "j", "k", "1")
NOTE_TYPES = {"gc": EVENT_GOOD, "bc": EVENT_BAD, "m": EVENT_MISS, "b": EVENT_BOMB}


def _get(d, path: str, kind, file: str, default=None):
    cur = d
    for k in path.split("."):
        if not isinstance(cur, dict) or k not in cur:
            return default
        cur = cur[k]
    if kind is not None and cur is not None and not isinstance(cur, kind):
        raise ReplayError(
            f"expected {kind.__name__ if isinstance(kind, type) else kind}, got {type(cur).__name__}",
            file=file,
            field=path,
        )
    return cur


def _as_table(a: np.ndarray, file: str, field: str) -> np.ndarray:
    """fpzip gives 4-D (nf, nz, ny, nx); XROR writes 2-D (rows, cols) → (1, 1, rows, cols)."""
    if a.ndim != 4 or a.shape[0] != 1 or a.shape[1] != 1 or a.dtype.kind != "f":
        raise ReplayError(f"expected a 2-D float table, got fpzip {a.dtype} shape {a.shape}", file=file, field=field)
    with np.errstate(all="ignore"):
        return a.reshape(a.shape[2], a.shape[3]).astype(np.float64)


def _device_columns(devices: list, file: str) -> list[np.ndarray]:
    """Column index (into a frame row, col 0 = time) of x,y,z,qx,qy,qz,qw for head, left, right."""
    if not isinstance(devices, list) or not devices:
        raise ReplayError("no devices listed", file=file, field="info.hardware.devices")
    offsets, by_joint = [], {}
    col = 1
    for i, dev in enumerate(devices):
        axes = dev.get("axes") if isinstance(dev, dict) else None
        if not isinstance(axes, list) or not all(isinstance(a, str) for a in axes):
            raise ReplayError("device has no axes list", file=file, field=f"info.hardware.devices[{i}].axes")
        offsets.append((col, axes))
        joint = dev.get("joint")
        if isinstance(joint, str) and joint in JOINTS and joint not in by_joint:
            by_joint[joint] = i
        col += len(axes)
    order = [by_joint[j] for j in JOINTS] if len(by_joint) == 3 else [0, 1, 2]
    if len(devices) < 3:
        raise ReplayError(
            f"need head + 2 controllers, found {len(devices)} devices", file=file, field="info.hardware.devices"
        )
    cols = []
    for name, i in zip(JOINTS, order):
        start, axes = offsets[i]
        try:
            cols.append(np.array([start + axes.index(a) for a in POSE_AXES]))
        except ValueError:
            raise ReplayError(
                f"{name} device lacks one of the axes {POSE_AXES}, has {axes}",
                file=file,
                field=f"info.hardware.devices[{i}].axes",
            ) from None
    return cols, col


def _event_table(ev: dict, arr: np.ndarray | None, file: str, field: str) -> dict[str, np.ndarray]:
    """Columns by name for one event type: time + attr, floats from floatData then otherData."""
    attr = ev.get("attr", [])
    if not isinstance(attr, list) or not all(isinstance(a, str) for a in attr):
        raise ReplayError("attr must be a list of names", file=file, field=f"{field}.attr")
    names = ["time"] + attr
    if arr is None:
        return {n: np.zeros(0) for n in names}
    t = _as_table(arr, file, f"{field}.floatData")
    if t.shape[1] > len(names):
        raise ReplayError(
            f"floatData has {t.shape[1]} columns for {len(names)} names", file=file, field=f"{field}.floatData"
        )
    real = ~np.all(t == -1, axis=1)  # the reference writer pads with rows of −1
    t = t[real]
    out = {n: t[:, j] for j, n in enumerate(names[: t.shape[1]])}
    rest = names[t.shape[1] :]
    if rest:
        other = ev.get("otherData")
        if not isinstance(other, list) or len(other) != t.shape[0]:
            raise ReplayError(
                f"otherData must have one row per event ({t.shape[0]})", file=file, field=f"{field}.otherData"
            )
        for k, n in enumerate(rest):
            vals = []
            for r, row in enumerate(other):
                if not isinstance(row, list) or len(row) != len(rest):
                    raise ReplayError(f"row must have {len(rest)} values", file=file, field=f"{field}.otherData[{r}]")
                v = row[k]
                if not isinstance(v, (int, float, bool)):
                    raise ReplayError(f"non-numeric value {v!r}", file=file, field=f"{field}.otherData[{r}].{n}")
                vals.append(float(v))
            out[n] = np.asarray(vals, np.float64)
    return out


def _note_events(tables: dict[str, dict[str, np.ndarray]], file: str) -> NoteEvents:
    parts = []
    for key, et in NOTE_TYPES.items():
        tb = tables.get(key)
        if tb is None or tb["time"].size == 0:
            continue
        n = tb["time"].size
        col = lambda name, fill=np.nan: tb.get(name, np.full(n, fill))  # noqa: E731
        has_cut = et in (EVENT_GOOD, EVENT_BAD) and "saberSpeed" in tb
        flag_default = 1.0 if et == EVENT_GOOD else 0.0  # good cuts are stored without their flags
        parts.append(
            {
                "order": col("order"),
                "note_id": col("noteID", -1),
                "event_time": tb["time"],
                "spawn_time": col("spawnTime"),
                "event_type": np.full(n, et),
                "before_raw": col("beforeCutRating") if has_cut else np.full(n, np.nan),
                "after_raw": col("afterCutRating") if has_cut else np.full(n, np.nan),
                "cut_distance": col("cutDistanceToCenter") if has_cut else np.full(n, np.nan),
                "saber_speed": col("saberSpeed") if has_cut else np.full(n, np.nan),
                "has_cut": np.full(n, has_cut),
                "cut_valid": np.full(n, has_cut),
                "speed_ok": col("speedOK", flag_default) > 0.5 if has_cut else np.zeros(n, bool),
                "direction_ok": col("directionOK", flag_default) > 0.5 if has_cut else np.zeros(n, bool),
                "saber_type_ok": col("saberTypeOK", flag_default) > 0.5 if has_cut else np.zeros(n, bool),
                "was_cut_too_soon": col("wasCutTooSoon", 0.0) > 0.5 if has_cut else np.zeros(n, bool),
                "saber_direction": np.stack([col("saberDirX"), col("saberDirY"), col("saberDirZ")], 1),
                "saber_type": col("saberType", -1),
                "time_deviation": col("timeDeviation"),
                "cut_dir_deviation": col("cutDirDeviation"),
                "cut_point": np.stack([col("cutPointX"), col("cutPointY"), col("cutPointZ")], 1),
                "cut_normal": np.stack([col("cutNormalX"), col("cutNormalY"), col("cutNormalZ")], 1),
                "cut_angle": col("cutAngle"),
            }
        )
    if not parts:
        return NoteEvents.empty()
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    key = cat["order"] if np.isfinite(cat["order"]).all() else cat["event_time"]
    idx = np.argsort(key, kind="stable")
    cat = {k: v[idx] for k, v in cat.items()}
    for name in ("event_time", "spawn_time", "note_id"):
        bad = ~np.isfinite(cat[name])
        if bad.any():
            raise ReplayError(f"non-finite {name}", file=file, field=f"events.{name}[{int(np.flatnonzero(bad)[0])}]")
    ids = cat["note_id"].astype(np.int64)
    extra = {
        k: cat[k]
        for k in (
            "has_cut",
            "cut_valid",
            "speed_ok",
            "direction_ok",
            "saber_type_ok",
            "was_cut_too_soon",
            "saber_direction",
            "time_deviation",
            "cut_dir_deviation",
            "cut_point",
            "cut_normal",
            "cut_angle",
            "before_raw",
            "after_raw",
        )
    }
    extra["saber_type"] = np.where(np.isfinite(cat["saber_type"]), cat["saber_type"], -1).astype(np.int64)
    extra.update(decode_note_ids(ids))
    return NoteEvents(
        note_id=ids,
        event_time=cat["event_time"],
        spawn_time=cat["spawn_time"],
        event_type=cat["event_type"].astype(np.int64),
        pre=np.clip(cat["before_raw"], 0, 1),
        post=np.clip(cat["after_raw"], 0, 1),
        cut_distance=cat["cut_distance"],
        saber_speed=cat["saber_speed"],
        extra=extra,
    )


def parse_xror(data: bytes, file: str) -> Recording:
    """Parse XROR bytes (already in memory) into a Recording."""
    doc = decode_bson(data, file)
    frames_b = doc.get("frames")
    if not isinstance(frames_b, bytes):
        raise ReplayError("missing or non-binary frames", file=file, field="frames")
    cols, ncols = _device_columns(_get(doc, "info.hardware.devices", list, file), file)
    events = _get(doc, "events", list, file, default=[]) or []
    fr, decoded = _decompress(frames_b, events, file)
    if fr.shape[1] != ncols:
        raise ReplayError(
            f"frames have {fr.shape[1]} columns, devices declare {ncols} (time + axes)", file=file, field="frames"
        )
    poses = np.stack([fr[:, c] for c in cols], axis=1)
    times, poses, dropped = finish_poses(fr[:, 0].copy(), poses, file, "frames")
    tables = {}
    for i, ev in enumerate(events):
        if ev["id"] not in tables:
            tables[ev["id"]] = _event_table(ev, decoded.get(i), file, f"events[{i}]")
    note_events = _note_events(tables, file)

    act = _get(doc, "info.software.activity", dict, file, default={}) or {}
    fps_tab = tables.get("f", {}).get("fps", np.zeros(0))
    dt = np.diff(times)
    dt = dt[dt > 0]
    height, height_source = _player_height(_act_num(act, "height"), tables.get("h", {}), times, poses)
    pos_fps = fps_tab[fps_tab > 0]
    rate = float(np.median(pos_fps)) if pos_fps.size else (float(1 / np.median(dt)) if dt.size else float("nan"))
    score = act.get("score")
    meta = _metadata(doc, act, tables, file, pos_fps, fr.shape[0], dropped)
    meta.update(player_height=height, height_source=height_source)
    return Recording(
        times=times,
        poses=poses,
        rate=rate,
        height=height,
        left_handed=bool(act.get("leftHanded", False)),
        events=note_events,
        recorded_score=int(score) if isinstance(score, int) and not isinstance(score, bool) else None,
        source=file,
        metadata=meta,
    )


def _decompress(frames_b: bytes, events: list, file: str) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Decompress the frames and every event type's floatData in one call: the frame table and the event
    arrays by event index (event types without data are absent)."""
    streams, fields, owners = [frames_b], ["frames"], [None]
    for i, ev in enumerate(events):
        if not isinstance(ev, dict) or not isinstance(ev.get("id"), str):
            raise ReplayError("event type needs an id", file=file, field=f"events[{i}]")
        fd = ev.get("floatData")
        if fd is not None:
            if not isinstance(fd, bytes):
                raise ReplayError("floatData must be binary", file=file, field=f"events[{i}].floatData")
            streams.append(fd)
            fields.append(f"events[{i}].floatData")
            owners.append(i)
    arrays = decompress_many(streams, file, fields)
    fr = _as_table(arrays[0], file, "frames")
    return fr, {o: a for o, a in zip(owners[1:], arrays[1:])}


def _act_num(act: dict, key: str, default=np.nan) -> float:
    """A number of the activity block, else ``default``."""
    return float(act[key]) if isinstance(act.get(key), (int, float)) else default


def _act_text(act: dict, key: str) -> str:
    """A string of the activity block, else ""."""
    return act[key] if isinstance(act.get(key), str) else ""


def _player_height(height: float, heights: dict, times: np.ndarray, poses: np.ndarray) -> tuple[float, str]:
    """The player's height and where it came from: the activity block, else the height events, else the head."""
    if not (height > 0):
        if heights.get("height", np.zeros(0)).size:
            return float(np.median(heights["height"])), "height events (median)"
        if times.size:
            return float(np.median(poses[:, 0, 1])), "head y (median): headset, not body, height"
    return height, "info.software.activity.height"


def _metadata(doc: dict, act: dict, tables: dict, file: str, pos_fps: np.ndarray, n_raw: int, dropped) -> dict:
    """The Recording's metadata from the info block and the event tables, in the reader's key order
    (``player_height`` and ``height_source`` filled in by the caller)."""
    txt = lambda k: _act_text(act, k)  # noqa: E731
    walls, pauses = tables.get("wh", {}), tables.get("p", {})
    heights = tables.get("h", {})
    return {
        "format": "xror",
        "schema": doc.get("$schema", ""),
        "difficulty": txt("difficulty"),
        "mode": txt("mode"),
        "song_hash": song_hash(txt("songHash")),
        "song_hash_raw": txt("songHash"),
        "song_name": txt("name"),
        "mapper": txt("mapper"),
        "jump_distance": _act_num(act, "jumpDistance"),
        "player_height": None,
        "height_source": None,
        "fps": float(np.median(pos_fps)) if pos_fps.size else float("nan"),
        "modifiers": [m for m in txt("modifiers").split(",") if m],
        "walls": {
            "id": walls.get("wallID", np.zeros(0)).astype(np.int64),
            "energy": walls.get("energy", np.zeros(0)),
            "time": walls.get("time", np.zeros(0)),
            "spawn_time": walls.get("spawnTime", np.zeros(0)),
        },
        "heights": {"height": heights.get("height", np.zeros(0)), "time": heights.get("time", np.zeros(0))},
        "pauses": {
            "duration": pauses.get("duration", np.zeros(0)).astype(np.int64),
            "time": pauses.get("time", np.zeros(0)),
        },
        "n_frames_raw": int(n_raw),
        "dropped_frames": np.flatnonzero(dropped),
        "event_types": sorted(tables),
        "player_id": str(_get(doc, "info.user.id", None, file, default="")),
        "platform": str(_get(doc, "info.software.runtime", None, file, default="")),
        "hmd": str(_get(doc, "info.hardware.devices", None, file, default=[{}])[0].get("name", "")),
        "game_version": str(_get(doc, "info.software.app.version", None, file, default="")),
        "timestamp": str(_get(doc, "info.timestamp", None, file, default="")),
        "environment": str(_get(doc, "info.software.environment.name", None, file, default="")),
    }


def read_xror(path: str | Path) -> Recording:
    """Read a ``.xror`` file. Raises ReplayError (naming file and field) on any malformed input."""
    path = Path(path)
    data = read_bounded(path)
    return parse_xror(data, str(path))
