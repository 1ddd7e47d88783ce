"""``psp ingest``'s library half: replays + maps → a workspace of real plays.

Steps: find the maps (folders, BeatSaver zips extracted safely into a temporary folder) and hash them as BeatSaver
does; find the replays; for each new replay (keyed by its file's SHA-256, so re-runs add only new files) read it,
check that the game counted it as a normal full play, match it to its map by song hash and to its difficulty and
characteristic, score it with TorchSaber (the human score, as the paper does) beside the recorded game score and
store its 60 Hz trajectory and per-note outcomes. Then the tables: ``scores/human.csv``, the map and player tables,
the play index and the manifest (kind ``psp-replays``). One bad file never stops the rest: it is listed with the
reason. Every file is written atomically; play files before the index that names them.
"""

from __future__ import annotations

import datetime as _dt
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from generator.beatmap import load_beatmap
from generator.beatmap.info import read_info
from generator.errors import PspError, WorkspaceError
from generator.ingest.maps import FoundMap, MapEntry, extract_zip, find_map_inputs, read_map, slug
from generator.ingest.replays import file_hash, find_replays, play_problem
from generator.ingest.store import INDEX_COLUMNS, STORE_KIND, STORE_VERSION, play_path, read_index, write_play
from generator.io import write_csv_atomic, write_json_atomic
from generator.replay import resample
from generator.replay.load import load_recording
from generator.torchsaber import simulate
from generator.torchsaber.events import agreement, recorded_outcomes
from generator.torchsaber.types import OUTCOME_GOOD
from psp import __version__
from psp.workspace import Workspace

MAP_COLUMNS = [
    "map_id",
    "folder",
    "song_hash",
    "characteristic",
    "difficulty",
    "song_name",
    "song_author",
    "level_author",
    "bpm",
    "njs",
    "n_notes",
    "n_bombs",
    "n_walls",
    "duration_s",
]


@dataclass(frozen=True)
class IngestRequest:
    replays: list[Path]
    maps: list[Path]
    out: Path
    workers: int = 1
    device: str | None = None


@dataclass
class Row:
    """One input's fate: kind 'replay' or 'map'; status 'ingested', 'present' (ingested before) or 'skipped'."""

    kind: str
    file: str
    status: str
    reason: str = ""
    player_id: str = ""
    map_id: str = ""
    score: float | None = None
    recorded_score: int | None = None


@dataclass
class IngestResult:
    workspace: Path
    rows: list[Row] = field(default_factory=list)
    written: bool = False

    @property
    def n_ingested(self) -> int:
        return sum(r.kind == "replay" and r.status == "ingested" for r in self.rows)

    @property
    def n_present(self) -> int:
        return sum(r.kind == "replay" and r.status == "present" for r in self.rows)

    @property
    def n_skipped(self) -> int:
        return sum(r.status == "skipped" for r in self.rows)

    @property
    def any_plays(self) -> bool:
        return self.n_ingested + self.n_present > 0

    def to_dict(self) -> dict:
        return {
            "workspace": str(self.workspace),
            "ingested": self.n_ingested,
            "already_present": self.n_present,
            "skipped": self.n_skipped,
            "rows": [asdict(r) for r in self.rows],
        }


# ---------------------------------------------------------------- one replay (runs in a worker process too)


def score_replay(path: str, maps: dict[str, str], device: str | None = None) -> dict:
    """Read, check, match and score one replay. Returns {'skip': reason} or the play's fields and arrays.

    ``maps``: song hash → map folder. Only psp's own errors become skip reasons; anything else is a bug."""
    try:
        rec = load_recording(path)
    except PspError as exc:
        return {"skip": f"unreadable replay: {exc.problem}" + (f" ({exc.field})" if exc.field else "")}
    meta = rec.metadata
    song_hash = str(meta.get("song_hash") or "").upper()
    problem = play_problem(rec)
    if problem:
        return {"skip": problem, "song_hash": song_hash}
    folder = maps.get(song_hash)
    if folder is None:
        return {"skip": f"no map with the replay's song hash {song_hash}", "song_hash": song_hash}
    difficulty, characteristic = str(meta["difficulty"]), str(meta.get("mode") or "Standard")
    try:
        info = read_info(folder)
        di = info.find(difficulty, characteristic)
        beatmap = load_beatmap(folder, di.difficulty, di.characteristic)
    except PspError as exc:
        return {"skip": f"map {Path(folder).name}: {exc.problem}", "song_hash": song_hash}
    try:
        res = simulate(beatmap, rec, device=device)
        grid = resample(rec, 60.0)
    except PspError as exc:
        return {"skip": f"cannot score: {exc.problem}", "song_hash": song_hash}
    outcome = np.asarray(res.outcome, dtype=np.int64)
    recorded = np.full(outcome.shape, -1, dtype=np.int64)
    good_agreement = float("nan")
    if len(rec.events):
        recorded, _ = recorded_outcomes(beatmap, rec.events)
        if (recorded >= 0).any():
            good_agreement = float(agreement(outcome, recorded)["good_agreement"])
    n = beatmap.notes
    return {
        "format": str(meta.get("format", "")),
        "player_id": str(meta.get("player_id") or ""),
        "song_hash": song_hash,
        "characteristic": di.characteristic,
        "difficulty": di.difficulty,
        "score": float(res.score),
        "recorded_score": rec.recorded_score,
        "game_score_estimate": int(res.game_score_estimate),
        "n_notes": int(len(n)),
        "n_good": int((outcome == OUTCOME_GOOD).sum()),
        "n_bad": int(res.n_bad),
        "n_miss": int(res.n_miss),
        "bomb_hits": int(res.bomb_hits),
        "wall_hits": int(res.wall_hits),
        "good_agreement": good_agreement,
        "n_frames": int(rec.n_frames),
        "rate": float(rec.rate),
        "height": float(rec.height),
        "left_handed": bool(rec.left_handed),
        "map": {
            "song_name": info.song_name,
            "song_author": info.song_author,
            "level_author": info.level_author,
            "bpm": float(info.bpm),
            "njs": float(beatmap.njs),
            "n_notes": int(len(n)),
            "n_bombs": int(len(beatmap.bombs)),
            "n_walls": int(len(beatmap.walls)),
            "duration_s": float(beatmap.song_duration),
        },
        "arrays": {
            "times": grid.times.astype(np.float64),
            "poses": grid.poses.astype(np.float32),
            "height": np.float64(rec.height),
            "left_handed": np.bool_(rec.left_handed),
            "outcome": outcome.astype(np.int8),
            "recorded": np.asarray(recorded, np.int8),
            "pre": np.asarray(res.pre, np.float32),
            "post": np.asarray(res.post, np.float32),
            "swing": np.asarray(res.swing, np.float32),
        },
    }


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def _score_all(paths: list[Path], maps: dict[str, str], workers: int, device: str | None, progress: bool):
    """Yield (path, result) in input order."""
    from tqdm.auto import tqdm

    bar = tqdm(total=len(paths), desc="replays", unit="file", disable=not progress)
    try:
        if workers <= 1 or len(paths) <= 1:
            for p in paths:
                yield p, score_replay(str(p), maps, device)
                bar.update()
            return
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(
            max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_init_worker
        ) as ex:
            futs = [ex.submit(score_replay, str(p), maps, device) for p in paths]
            for p, f in zip(paths, futs):
                yield p, f.result()
                bar.update()
    finally:
        bar.close()


# ---------------------------------------------------------------- the workspace


def _check_workspace(ws: Workspace) -> None:
    man = ws.read_manifest()
    if man and man.get("kind") != STORE_KIND:
        raise WorkspaceError(
            f"this workspace was made by something else (kind {man.get('kind')!r}), not psp ingest",
            file=ws.manifest,
            field="kind",
            hint="give psp ingest a new --out folder",
        )
    if ws.root.exists() and not ws.root.is_dir():
        raise WorkspaceError("--out exists and is not a folder", file=ws.root)


def _read_maps(ws: Workspace) -> pd.DataFrame:
    if not ws.maps_csv.exists():
        return pd.DataFrame(columns=MAP_COLUMNS)
    return pd.read_csv(ws.maps_csv, dtype={"map_id": str, "folder": str, "song_hash": str})


def _stored_map_folders(ws: Workspace, maps_table: pd.DataFrame) -> dict[str, str]:
    """song hash → stored folder name for the maps already in the workspace."""
    return {
        str(h).upper(): str(f)
        for h, f in zip(maps_table["song_hash"], maps_table["folder"])
        if (ws.replay_maps_dir / str(f)).is_dir()
    }


def _copy_map(entry: MapEntry, dest: Path) -> None:
    """Copy the map's Info and difficulty files into ``dest`` whole (a temporary folder, then a rename)."""
    if dest.is_dir():
        return
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=dest.parent))
    try:
        for name in entry.files():
            src = entry.folder / name
            if src.is_file():
                shutil.copyfile(src, tmp / name)
        tmp.rename(dest)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _folder_name(entry: MapEntry, taken: dict[str, str]) -> str:
    """A readable, stable folder name for a new map (``taken``: folder → song hash already used)."""
    base = slug(entry.name) or entry.song_hash[:12].lower()
    if base in taken and taken[base] != entry.song_hash:
        base = f"{base}-{entry.song_hash[:8].lower()}"
    return base


def map_id_for(folder: str, difficulty: str, characteristic: str) -> str:
    mid = f"{folder}-{difficulty}"
    return mid if characteristic == "Standard" else f"{mid}-{characteristic}"


@dataclass
class _Store:
    """What the run knows of the workspace's maps and plays, grown as new plays are stored."""

    stored: dict[str, str]  # song hash → stored folder
    entries: dict[str, MapEntry]  # song hash → map given in this run
    taken: dict[str, str]  # folder → song hash
    map_rows: dict[str, dict]  # map id → maps-table row
    plays_key: dict[tuple, str]  # (player, map, recorded score, frames) → file
    new_index: list[dict] = field(default_factory=list)


def ingest(req: IngestRequest, progress: bool = True) -> IngestResult:
    """Run psp ingest (see the module docstring). Never raises for one bad input file; the result lists it."""
    ws = Workspace.at(req.out)
    _check_workspace(ws)
    result = IngestResult(workspace=ws.root)
    rows = result.rows
    index = read_index(ws.replay_index)
    maps_table = _read_maps(ws)
    stored = _stored_map_folders(ws, maps_table)

    with tempfile.TemporaryDirectory(prefix="psp-ingest-") as tmpdir:
        # maps: stored ones first (so re-runs with new replays only still match), then the given ones
        catalog: dict[str, str] = {h: str(ws.replay_maps_dir / f) for h, f in stored.items()}
        entries, given = _gather_maps(req, Path(tmpdir), catalog, rows)
        todo = _new_replays(req, index, rows)
        store = _Store(
            stored=stored,
            entries=entries,
            taken={str(f): str(h).upper() for h, f in zip(maps_table["song_hash"], maps_table["folder"])},
            map_rows={str(r["map_id"]): dict(r) for _, r in maps_table.iterrows()},
            plays_key=_plays_key(index),
        )
        hashes = dict(todo)
        replay_songs = set(index["song_hash"].astype(str).str.upper()) if len(index) else set()
        for path, h in _score_all([t[0] for t in todo], catalog, req.workers, req.device, progress):
            replay_songs.add(str(h.get("song_hash", "")).upper())
            rows.append(_store_play(ws, store, path, hashes[path], h))

    _skip_unused_maps(given, store.map_rows, replay_songs, rows)
    _write_outputs(ws, index, store, result)
    return result


def _gather_maps(
    req: IngestRequest, tmpdir: Path, catalog: dict[str, str], rows: list[Row]
) -> tuple[dict[str, MapEntry], list[tuple[Path, str]]]:
    """Read the given map folders and zips (extracted under ``tmpdir``), one entry per song hash, adding each to
    ``catalog`` unless stored; return the entries and the (origin, hash) of each map given in this run."""
    entries: dict[str, MapEntry] = {}
    given: list[tuple[Path, str]] = []
    folders, zips, bad = find_map_inputs([Path(p) for p in req.maps])
    rows.extend(Row("map", str(p), "skipped", why) for p, why in bad)
    found = [FoundMap(f, f, f.name) for f in folders]
    for k, z in enumerate(zips):
        try:
            found.append(FoundMap(z, extract_zip(z, tmpdir / f"zip{k:05d}"), z.stem))
        except PspError as exc:
            rows.append(Row("map", str(z), "skipped", exc.problem))
    for fm in found:
        try:
            e = read_map(fm)
        except PspError as exc:
            rows.append(Row("map", str(fm.origin), "skipped", f"not a readable map: {exc.problem}"))
            continue
        if e.song_hash in entries:
            why = f"same map (hash {e.song_hash[:12]}) as {entries[e.song_hash].origin}"
            rows.append(Row("map", str(fm.origin), "skipped", why))
            continue
        entries[e.song_hash] = e
        given.append((fm.origin, e.song_hash))
        catalog.setdefault(e.song_hash, str(e.folder))
    return entries, given


def _new_replays(req: IngestRequest, index: pd.DataFrame, rows: list[Row]) -> list[tuple[Path, str]]:
    """The (path, file hash) of each replay not ingested before and not a duplicate of one earlier in this run;
    rows for the rest."""
    replay_files, bad = find_replays([Path(p) for p in req.replays])
    rows.extend(Row("replay", str(p), "skipped", why) for p, why in bad)
    known = dict(zip(index["file_hash"].astype(str), index["map_id"].astype(str))) if len(index) else {}
    todo: list[tuple[Path, str]] = []
    seen_hash: dict[str, str] = {}
    for p in replay_files:
        try:
            h = file_hash(p)
        except OSError as exc:
            rows.append(Row("replay", str(p), "skipped", f"unreadable file ({exc.strerror or exc})"))
            continue
        if h in known:
            r = index[index["file_hash"].astype(str) == h].iloc[0]
            rec = _int_or_none(r["recorded_score"])
            rows.append(
                Row(
                    "replay",
                    str(p),
                    "present",
                    "ingested before",
                    str(r["player_id"]),
                    str(r["map_id"]),
                    float(r["score"]),
                    rec,
                )
            )
        elif h in seen_hash:
            rows.append(Row("replay", str(p), "skipped", f"same file as {seen_hash[h]}"))
        else:
            seen_hash[h] = str(p)
            todo.append((p, h))
    return todo


def _plays_key(index: pd.DataFrame) -> dict[tuple, str]:
    """(player, map, recorded score, frames) → file for the plays already indexed: one play in two formats."""
    if not len(index):
        return {}
    return {
        (str(r.player_id), str(r.map_id), _int_or_none(r.recorded_score), int(r.n_frames)): str(r.file)
        for r in index.itertuples()
    }


def _store_play(ws: Workspace, store: _Store, path: Path, fh: str, h: dict) -> Row:
    """Store one scored replay (copying its map in on first use) and index it; or say why it is skipped."""
    if "skip" in h:
        return Row("replay", str(path), "skipped", h["skip"])
    if not h["player_id"]:
        return Row("replay", str(path), "skipped", "the replay names no player id")
    song = h["song_hash"]
    folder = store.stored.get(song)
    if folder is None:
        folder = _folder_name(store.entries[song], store.taken)
        store.taken[folder] = song
        store.stored[song] = folder
        _copy_map(store.entries[song], ws.replay_maps_dir / folder)
    mid = map_id_for(folder, h["difficulty"], h["characteristic"])
    key = (h["player_id"], mid, _int_or_none(h["recorded_score"]), h["n_frames"])
    if key in store.plays_key:
        return Row("replay", str(path), "skipped", f"the same play as {store.plays_key[key]} (other format)")
    store.plays_key[key] = str(path)
    if mid not in store.map_rows:
        store.map_rows[mid] = {
            "map_id": mid,
            "folder": folder,
            "song_hash": song,
            "characteristic": h["characteristic"],
            "difficulty": h["difficulty"],
            **h["map"],
        }
    write_play(play_path(ws.replay_plays_dir, fh), h["arrays"])
    store.new_index.append(
        {"file_hash": fh, "file": str(path), "map_id": mid, **{k: h[k] for k in INDEX_COLUMNS if k in h}}
    )
    return Row("replay", str(path), "ingested", "", h["player_id"], mid, h["score"], _int_or_none(h["recorded_score"]))


def _skip_unused_maps(
    given: list[tuple[Path, str]], map_rows: dict[str, dict], replay_songs: set[str], rows: list[Row]
) -> None:
    """A skipped row for each given map that no ingested replay uses, saying whether any replay named it."""
    used_hashes = {str(r["song_hash"]).upper() for r in map_rows.values()}
    for origin, song in given:
        if song in used_hashes:
            continue
        why = (
            f"no replay of this map (hash {song[:12]})"
            if song not in replay_songs
            else f"none of its replays was ingested (hash {song[:12]}; see their reasons)"
        )
        rows.append(Row("map", str(origin), "skipped", why))


def _write_outputs(ws: Workspace, index: pd.DataFrame, store: _Store, result: IngestResult) -> None:
    """Write the tables when there are new plays (or an index without a manifest), and the skipped list."""
    new_index = store.new_index
    if new_index or (len(index) and not ws.manifest.exists()):
        parts = [f for f in (index, pd.DataFrame(new_index)) if len(f)]
        full = pd.concat(parts, ignore_index=True).reindex(columns=INDEX_COLUMNS)
        _write_tables(ws, full, pd.DataFrame(list(store.map_rows.values())).reindex(columns=MAP_COLUMNS))
        result.written = True
    if len(index) or new_index:
        skipped = pd.DataFrame(
            [{"kind": r.kind, "file": r.file, "reason": r.reason} for r in result.rows if r.status == "skipped"],
            columns=["kind", "file", "reason"],
        )
        write_csv_atomic(ws.replay_skipped, skipped)


def _int_or_none(v):
    try:
        if v is None or (isinstance(v, float) and not np.isfinite(v)):
            return None
        return int(v)
    except (TypeError, ValueError):
        return None


def _write_tables(ws: Workspace, index: pd.DataFrame, maps: pd.DataFrame) -> None:
    index = index.copy()
    write_csv_atomic(ws.replay_index, index)
    used = set(index["map_id"].astype(str))
    maps = maps[maps["map_id"].astype(str).isin(used)].sort_values("map_id").reset_index(drop=True)
    write_csv_atomic(ws.maps_csv, maps)
    g = index.groupby("player_id")
    players = pd.DataFrame(
        {"player_id": list(g.groups), "n_plays": g.size().to_numpy(), "height": g["height"].median().to_numpy()}
    )
    write_csv_atomic(ws.players_csv, players)
    human = index.groupby(["player_id", "map_id"], as_index=False, sort=True)["score"].mean()
    human["source"] = "human"
    write_csv_atomic(ws.human_csv, human[["player_id", "map_id", "score", "source"]])
    man = {
        "kind": STORE_KIND,
        "store_version": STORE_VERSION,
        "psp_version": __version__,
        "made_by": "psp ingest",
        "updated": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "counts": {
            "plays": int(len(index)),
            "pairs": int(len(human)),
            "players": int(len(players)),
            "maps": int(len(maps)),
        },
        "score": "TorchSaber map score (mean swing share over colour notes) of the replay's motion",
        "files": {
            "plays": _rel(ws, ws.replay_index),
            "play_files": _rel(ws, ws.replay_plays_dir),
            "maps_dir": _rel(ws, ws.replay_maps_dir),
            "maps_csv": _rel(ws, ws.maps_csv),
            "players_csv": _rel(ws, ws.players_csv),
            "human_csv": _rel(ws, ws.human_csv),
            "skipped": _rel(ws, ws.replay_skipped),
        },
    }
    write_json_atomic(ws.manifest, man)


def _rel(ws: Workspace, p: Path) -> str:
    return str(p.relative_to(ws.root))
