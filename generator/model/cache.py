"""The training cache: every play the model may read, as 15 Hz keyframes, plus every map's objects.

Built once per workspace and split, so an epoch is array gathers, not re-simulation. Plays get a *role*
from the split the FM is evaluated on (``play_roles``):

* ``train`` — the split's ``main`` rows (players and maps that are not held out): what the model learns from;
* ``ref``   — held-out players on maps that are neither held out nor dropped: their style exemplars only;
* ``val``   — held-out players × held-out maps: validation targets, never trained on.

Every other play (a training player on a held-out map, anything on a dropped map) is left out of the cache.
Keyframes are float16 (the world's trajectories move by millimetres per keyframe; half precision keeps
0.5 mm at 1 m) and normalised per play (``generator.replay.normalise``).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import ModelError
from generator.io import write_bytes_atomic
from generator.replay.normalise import normalise_poses

from .gamestate import KindRows, ObjectTable, object_table
from .keyframes import keyframe_features
from .plays import PlaySource

CACHE_VERSION = 1
# Per-feature std floor: float16 keyframes resolve ≈ 5e-4 near 1.0, and some features barely move (the head's
# roll); dividing by a std near zero would turn that rounding into noise of several units.
STD_FLOOR = 0.01
STATS_STEP = 8
ROLES = ("train", "ref", "val")
RATE = 60.0


def play_roles(plays: pd.DataFrame, main: pd.DataFrame, holdout_players, holdout_maps, dropped_maps) -> pd.DataFrame:
    """``plays`` (player_id, map_id, score) with a ``role`` column; plays without a role are dropped."""
    pairs = plays[["player_id", "map_id"]]
    in_main = pd.MultiIndex.from_frame(pairs).isin(pd.MultiIndex.from_frame(main[["player_id", "map_id"]]))
    hp = pairs["player_id"].isin(set(holdout_players)).to_numpy()
    hm = pairs["map_id"].isin(set(holdout_maps)).to_numpy()
    dm = pairs["map_id"].isin(set(dropped_maps)).to_numpy()
    role = np.full(len(plays), "", dtype=object)
    role[in_main & ~hp & ~hm & ~dm] = "train"
    role[hp & ~hm & ~dm] = "ref"
    role[hp & hm] = "val"
    out = plays.assign(role=role)
    return out[out["role"] != ""].reset_index(drop=True)


@dataclass(frozen=True)
class PlayCache:
    """Keyframes of P plays and the objects of M maps. Play p's keyframes are ``keyframes[kf_off[p]:kf_off[p+1]]``."""

    keyframes: np.ndarray  # (ΣK, 27) float16
    kf_off: np.ndarray  # (P+1,) int64
    t0: np.ndarray  # (P,) float64 song time of each play's keyframe 0
    player: np.ndarray  # (P,) int32 index into player_ids
    map: np.ndarray  # (P,) int32 index into map_ids (= the object table's map index)
    role: np.ndarray  # (P,) int8 index into ROLES
    score: np.ndarray  # (P,) float64
    player_ids: np.ndarray  # (n_players,) str
    map_ids: np.ndarray  # (M,) str
    objects: ObjectTable
    mean: np.ndarray  # (27,) float64 over the train plays' keyframes
    std: np.ndarray  # (27,)
    stride: int
    identity: dict  # the source's identity, the split's fingerprint, the cache version

    @property
    def n_plays(self) -> int:
        return len(self.t0)

    def n_keyframes(self) -> np.ndarray:
        return np.diff(self.kf_off)

    def plays_of(self, role: str) -> np.ndarray:
        return np.flatnonzero(self.role == ROLES.index(role))


def cache_identity(identity: dict, stride: int) -> dict:
    """What a cache built from a source of ``identity`` at ``stride`` records (a different one is stale)."""
    return dict(identity, cache_version=CACHE_VERSION, stride=int(stride))


def _map_unit(source: PlaySource, map_ids: list[str], players: list[list[str]], stride: int):
    """Keyframes of the listed plays of a few maps (a worker's job) and each map's beatmap."""
    out, bms = [], []
    for map_id, pids in zip(map_ids, players):
        bm = source.beatmap(map_id)
        bms.append(bm)
        for tr in source.trajectories(map_id, pids, bm, every=stride):
            poses, _ = normalise_poses(tr.poses, tr.height)
            out.append((float(tr.times[0]), keyframe_features(poses, stride).astype(np.float16)))
    return out, bms


def _call_unit(args):
    return _map_unit(*args)


def build_cache(
    source: PlaySource,
    roles: pd.DataFrame,
    identity: dict,
    stride: int = 4,
    workers: int = 1,
    progress: bool = True,
    maps_per_unit: int = 24,
) -> PlayCache:
    """Keyframe every play of ``roles`` (player_id, map_id, score, role) and table every map they use."""
    from tqdm.auto import tqdm

    if not len(roles):
        raise ModelError(
            "no plays to train or validate on",
            field="plays",
            hint="the workspace's plays and its split share no (player, map) pair",
        )
    if not (roles["role"] == "train").any():
        raise ModelError("the split leaves no training plays (its main rows match no stored play)", field="main")
    roles = roles.sort_values(["map_id", "player_id"], kind="stable").reset_index(drop=True)
    map_ids = np.array(sorted(roles["map_id"].unique()))
    groups = roles.groupby("map_id", sort=True)["player_id"].apply(list)
    units = [
        (source, list(map_ids[i : i + maps_per_unit]), [groups[m] for m in map_ids[i : i + maps_per_unit]], stride)
        for i in range(0, len(map_ids), maps_per_unit)
    ]
    results = []
    bar = tqdm(total=len(roles), desc="keyframes", unit="play", disable=not progress)
    if workers <= 1 or len(units) <= 1:
        for u in units:
            results.append(_call_unit(u))
            bar.update(sum(len(p) for p in u[2]))
    else:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers, initializer=_one_thread) as pool:
            for u, r in zip(units, pool.imap(_call_unit, units)):
                results.append(r)
                bar.update(sum(len(p) for p in u[2]))
    bar.close()
    plays = [p for r in results for p in r[0]]
    beatmaps = [b for r in results for b in r[1]]
    kf = [p[1] for p in plays]
    kf_off = np.concatenate([[0], np.cumsum([len(k) for k in kf])]).astype(np.int64)
    keyframes = np.concatenate(kf).astype(np.float16)
    player_ids = np.array(sorted(roles["player_id"].unique()))
    role = roles["role"].map({r: i for i, r in enumerate(ROLES)}).to_numpy(np.int8)
    train_rows = np.concatenate([np.arange(kf_off[p], kf_off[p + 1], STATS_STEP) for p in np.flatnonzero(role == 0)])
    sample = keyframes[train_rows].astype(np.float64)  # every STATS_STEP-th keyframe: stats to < 1 %, 1/8 the memory
    return PlayCache(
        keyframes=keyframes,
        kf_off=kf_off,
        t0=np.array([p[0] for p in plays]),
        player=np.searchsorted(player_ids, roles["player_id"].to_numpy(str)).astype(np.int32),
        map=np.searchsorted(map_ids, roles["map_id"].to_numpy(str)).astype(np.int32),
        role=role,
        score=roles["score"].to_numpy(np.float64),
        player_ids=player_ids,
        map_ids=map_ids,
        objects=object_table(beatmaps),
        mean=sample.mean(0),
        std=np.maximum(sample.std(0), STD_FLOOR),
        stride=int(stride),
        identity=cache_identity(identity, stride),
    )


def _one_thread():
    import torch

    torch.set_num_threads(1)


_KINDS = ("notes", "bombs", "walls")
_PLAIN = ("keyframes", "kf_off", "t0", "player", "map", "role", "score", "player_ids", "map_ids", "mean", "std")


def save_cache(cache: PlayCache, path: str | Path) -> None:
    """Write the cache as one .npz (arrays only, no pickles), atomically."""
    arrays = {k: getattr(cache, k) for k in _PLAIN}
    arrays["player_ids"] = arrays["player_ids"].astype("U")
    arrays["map_ids"] = arrays["map_ids"].astype("U")
    for kind in _KINDS:
        rows = getattr(cache.objects, kind)
        for f in fields(KindRows):
            arrays[f"{kind}.{f.name}"] = getattr(rows, f.name)
    arrays["meta"] = np.array(json.dumps({"stride": cache.stride, "identity": cache.identity}))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())


def load_cache(path: str | Path) -> PlayCache:
    """Read a cache written by :func:`save_cache` (``allow_pickle=False``)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        meta = json.loads(str(a.pop("meta")))
        objects = ObjectTable(
            *(KindRows(**{f.name: a.pop(f"{kind}.{f.name}") for f in fields(KindRows)}) for kind in _KINDS)
        )
        return PlayCache(
            **{k: a[k] for k in _PLAIN}, objects=objects, stride=int(meta["stride"]), identity=meta["identity"]
        )
    except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ModelError(
            f"unreadable training cache ({exc})", file=path, hint="delete it; `psp train-generator` rebuilds it"
        ) from None
