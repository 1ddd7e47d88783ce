"""``psp ingest --scores``'s library half: a leaderboard (score table + map files [+ per-note outcomes]) → a
workspace of kind ``psp-leaderboard``.

Inputs:

* a score table (:mod:`psp.leaderboard.scoretable`): ``player_id, map_id`` and one score column — ``score`` in
  0–1, ``accuracy`` in 0–1 or 0–100 (per cent when the column's maximum is above 1; the summary says which), or
  ``base_score``, the game's points before modifiers, divided by the map's maximum with the combo ramp
  (``generator.torchsaber.scoring.max_game_score`` over the difficulty's note kinds) — and optionally
  ``difficulty`` (and ``characteristic``, default Standard);
* map folders or BeatSaver zips, one per ``map_id``: the folder's or zip's name is the map_id (a name in
  BeatSaver's form ``<key> (<song> - <mapper>)`` also answers to its key). With a
  ``difficulty`` column the row's difficulty of that map is used, else its only Standard difficulty (several
  without the column is an error that says so);
* optionally per-note outcomes ``map_id, player_id, t, good``.

Ids: without a ``difficulty`` column a workspace map_id is the user's map_id; with one it is
``<map_id>-<Difficulty>`` (``psp.ingest.map_id_for``: one difficulty of one map, as the world names its maps).

Rows that cannot be used are skipped with a reason (``WS/leaderboard/skipped.csv``, counted in the summary): a
map with no folder or zip, a map that does not parse, a difficulty the map lacks, a score outside its range, a
duplicate play (the first row is kept), notes of plays that are not ingested. Malformed input (a missing column,
a cell that is not a number, an empty id) is a :class:`~generator.errors.TableError` naming file, line and
field. The workspace is built in a temporary folder beside ``--out`` and renamed into place, so a failed run
leaves nothing.

Layout written (``psp.workspace``): ``scores/human.csv`` (source human), ``world/maps.csv`` (one row per map
difficulty: ``folder``, ``difficulty``, ``characteristic``, ``source_map_id``, counts, ``max_score``),
``world/maps/<folder>/`` (Info and difficulty files as given), ``world/players.csv`` (ids and play counts),
``leaderboard/notes.csv``, ``leaderboard/skipped.csv`` and ``manifest.json``.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from generator.beatmap import load_beatmap
from generator.beatmap.types import Beatmap
from generator.errors import MapError, PspError, TableError, WorkspaceError
from generator.ingest.maps import FoundMap, MapEntry, extract_zip, find_map_inputs, read_map
from generator.io import write_csv_atomic, write_json_atomic
from generator.torchsaber.scoring import max_game_score
from psp import __version__
from psp.ingest import MAP_COLUMNS, map_id_for
from psp.leaderboard.scoretable import RawScores, read_notes, read_scores
from psp.tables import HUMAN, ScoreTable
from psp.workspace import Workspace

KIND = "psp-leaderboard"
VERSION = 1
LB_MAP_COLUMNS = MAP_COLUMNS + ["source_map_id", "max_score"]  # + n_plays (0: a map nobody has scored)
# BeatSaver's download / CustomLevels name: a hexadecimal key, a space, "(song - mapper)" (beatsaver.com downloads)
BEATSAVER_NAME = re.compile(r"^([0-9a-fA-F]+) \(.*\)$")
NOTES_COLUMNS = ["player_id", "map_id", "t", "good", "note"]  # note: index in the map's time-sorted colour notes
SKIP_COLUMNS = ["table", "line", "player_id", "map_id", "reason", "detail"]
LOCK_PREFIX = Workspace.at(".").lock_file.name  # psp.locks' lock and its sidecar, made in --out by the CLI first
# a note row's t may be this far from its note's time: exports that round to 2 decimals are off by ≤ 5 ms, and
# 20 ms is under a 1/16 beat at 180 BPM (21 ms), so a stream's neighbouring notes are not taken for it
NOTE_MATCH_S = 0.02


@dataclass(frozen=True)
class LeaderboardRequest:
    scores: Path
    maps: list[Path]
    out: Path
    notes: Path | None = None


@dataclass
class LeaderboardResult:
    workspace: Path
    summary: dict = field(default_factory=dict)
    skipped: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=SKIP_COLUMNS))

    def to_dict(self) -> dict:
        return {"workspace": str(self.workspace), **self.summary}


@dataclass
class _Map:
    """One difficulty of one given map, loaded."""

    map_id: str
    source_map_id: str
    entry: MapEntry
    beatmap: Beatmap
    max_score: int


def _own_files(out: Path) -> list[Path]:
    """What ``out`` holds besides the workspace lock psp's CLI takes on it (``psp.locks``: ``.psp.lock*``)."""
    return [p for p in out.iterdir() if not p.name.startswith(LOCK_PREFIX)] if out.is_dir() else []


def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or _own_files(out)):
        raise WorkspaceError(
            "--out exists and is not an empty folder",
            file=out,
            hint="give psp ingest --scores a new --out folder: it writes a whole workspace",
        )


def _move_into(stage: Path, out: Path) -> None:
    """Put the staged workspace at ``out``: one rename when ``out`` is absent; when it exists (empty but for the
    CLI's lock) each staged entry is renamed into it, the manifest last, so a workspace with a manifest is whole."""
    if not out.exists():
        os.replace(stage, out)
        return
    entries = sorted(stage.iterdir(), key=lambda p: p.name == "manifest.json")
    for p in entries:
        os.replace(p, out / p.name)


def _map_candidates(roots: list[Path]) -> tuple[dict[str, list[Path]], list[tuple[Path, str]]]:
    """name → [folder or zip] for every map input under ``roots`` (folder or zip name = map_id). A name in
    BeatSaver's download form, ``<key> (<song> - <mapper>)``, also answers to its key alone, unless an input is
    named exactly that key (CustomLevels folders and BeatSaver zips are named so; tables name maps by key)."""
    folders, zips, bad = find_map_inputs([Path(p) for p in roots])
    names: dict[str, list[Path]] = {}
    keys: dict[str, list[Path]] = {}
    for p in folders + zips:
        name = p.resolve().name if p.is_dir() else p.stem
        names.setdefault(name, []).append(p)
        key = BEATSAVER_NAME.match(name)
        if key:
            keys.setdefault(key.group(1), []).append(p)
    for key, paths in keys.items():
        names.setdefault(key, paths)
    return names, bad


def _open_map(name: str, paths: list[Path], tmp: Path, k: int) -> MapEntry:
    """The one map named ``name`` read (a zip extracted under ``tmp``); MapError when it does not read."""
    if len(paths) > 1:
        raise TableError(
            f"map_id {name!r} names several map inputs: {', '.join(map(str, paths))}",
            field="map_id",
            hint="give each map folder or zip a distinct name",
        )
    p = paths[0]
    folder = extract_zip(p, tmp / f"zip{k:05d}") if p.is_file() else p
    return read_map(FoundMap(p, folder, name))


def _difficulty(entry: MapEntry, name: str, difficulty: str | None, characteristic: str) -> tuple[str, str]:
    """(difficulty, characteristic) of a row: the named one, else the map's only one in ``characteristic``."""
    if difficulty is not None:
        di = entry.info.find(difficulty, characteristic)
        return di.difficulty, di.characteristic
    match = [d for d in entry.info.difficulties if d.characteristic.lower() == characteristic.lower()]
    if not match:
        raise MapError(
            f"no {characteristic} difficulty (it has {', '.join(entry.info.characteristics()) or 'none'})",
            file=entry.info.info_file,
            field="characteristic",
        )
    if len(match) > 1:
        raise TableError(
            f"map {name!r} has several {characteristic} difficulties "
            f"({', '.join(d.difficulty for d in match)}) and the score table has no difficulty column",
            file=entry.info.info_file,
            field="difficulty",
            hint="add a difficulty column (Easy, Normal, Hard, Expert, ExpertPlus) to the score table",
        )
    return match[0].difficulty, match[0].characteristic


def _resolve_maps(raw: RawScores, names: dict[str, list[Path]], tmp: Path):
    """Each row's workspace map (or its skip reason): (list of _Map | None per row, reasons per row, maps)."""
    entries: dict[str, MapEntry | str] = {}
    loaded: dict[tuple[str, str, str], _Map | str] = {}
    row_map: list[_Map | None] = []
    reasons: list[tuple[str, str] | None] = []
    for r in raw.frame.itertuples():
        name = r.map_id
        if name not in entries:
            if name not in names:
                entries[name] = "no map: no map folder or zip named this map_id among --maps"
            else:
                try:
                    entries[name] = _open_map(name, names[name], tmp, len(entries))
                except MapError as exc:
                    entries[name] = f"map does not parse: {exc.message()}"
        e = entries[name]
        if isinstance(e, str):
            row_map.append(None)
            reasons.append(tuple(e.split(": ", 1)))
            continue
        key = (name, r.difficulty or "", r.characteristic)
        if key not in loaded:
            loaded[key] = _load(e, name, r.difficulty, r.characteristic, raw.has_difficulty)
        m = loaded[key]
        row_map.append(m if isinstance(m, _Map) else None)
        reasons.append(None if isinstance(m, _Map) else tuple(m.split(": ", 1)))
    return row_map, reasons, [m for m in loaded.values() if isinstance(m, _Map)], entries


def _load(entry: MapEntry, name: str, difficulty, characteristic: str, by_difficulty: bool) -> _Map | str:
    """One difficulty loaded, or the reason it cannot be used (TableError for an ambiguous row passes up)."""
    try:
        diff, char = _difficulty(entry, name, difficulty, characteristic)
        bm = load_beatmap(entry.folder, diff, char)
    except MapError as exc:
        what = (
            "difficulty not in map"
            if difficulty is not None and "no difficulty" in exc.problem
            else "map does not parse"
        )
        return f"{what}: {exc.message()}"
    if len(bm.notes) == 0:
        return f"map does not parse: {name} {diff} has no colour notes to score"
    mid = map_id_for(name, diff, char) if by_difficulty else name
    return _Map(mid, name, entry, bm, int(max_game_score(bm.notes.kind)))


def _scores(raw: RawScores, row_map: list, reasons: list) -> tuple[pd.DataFrame, list[dict]]:
    """The usable plays (player_id, map_id, score, line) and the skipped rows."""
    keep, skipped, seen = [], [], {}
    for r, m, why in zip(raw.frame.itertuples(), row_map, reasons):
        base = {"table": "scores", "line": r.line, "player_id": r.player_id, "map_id": r.map_id}
        if m is None:
            skipped.append({**base, "reason": why[0], "detail": why[1] if len(why) > 1 else ""})
            continue
        v = float(r.value)
        score = v / m.max_score if raw.column == "base_score" else v / raw.scale
        if not (0.0 <= score <= 1.0):
            limit = f"0-{m.max_score} (the map's maximum)" if raw.column == "base_score" else f"0-{raw.scale:g}"
            skipped.append({**base, "reason": "score out of range", "detail": f"{raw.column} {v!r} outside {limit}"})
            continue
        key = (r.player_id, m.map_id)
        if key in seen:
            skipped.append(
                {
                    **base,
                    "reason": "duplicate play",
                    "detail": f"{r.player_id} on {m.map_id} again (line {seen[key]} kept)",
                }
            )
            continue
        seen[key] = r.line
        keep.append({"player_id": r.player_id, "map_id": m.map_id, "score": score, "line": r.line})
    return pd.DataFrame(keep, columns=["player_id", "map_id", "score", "line"]), skipped


def _match_notes(times: np.ndarray, ts: list[float]) -> list[int]:
    """For each t of one play (row order), the index of the nearest map note within NOTE_MATCH_S that no earlier
    row of the play took (so the two rows of a double take its two notes), else −1."""
    used: set[int] = set()
    out = []
    for t in ts:
        lo = np.searchsorted(times, t - NOTE_MATCH_S, side="left")
        hi = np.searchsorted(times, t + NOTE_MATCH_S, side="right")
        pick = next(
            (k for k in sorted(range(int(lo), int(hi)), key=lambda k: (abs(times[k] - t), k)) if k not in used), -1
        )
        used.add(pick)
        out.append(int(pick))
    return out


def _notes(path: Path, plays: pd.DataFrame, maps: dict[str, _Map], by_difficulty: bool) -> tuple[pd.DataFrame, list]:
    """Per-note outcomes of ingested plays (workspace map ids, each row matched to its note of the map) and the
    skipped note rows."""
    notes = read_notes(path)
    played = set(zip(plays["player_id"], plays["map_id"]))
    rows, skipped = [], []
    for r in notes.itertuples():
        mid = _note_map_id(r, maps, by_difficulty)
        base = {"table": "notes", "line": r.line, "player_id": r.player_id, "map_id": r.map_id}
        if (r.player_id, mid) not in played:
            skipped.append(
                {
                    **base,
                    "reason": "note of a play not ingested",
                    "detail": f"no ingested play of {r.player_id} on {mid}",
                }
            )
            continue
        rows.append({**base, "mid": mid, "t": r.t, "good": r.good})
    keep = []
    frame = pd.DataFrame(rows, columns=["table", "line", "player_id", "map_id", "mid", "t", "good"])
    for (pid, mid), group in frame.groupby(["player_id", "mid"], sort=False):
        for r, k in zip(group.itertuples(), _match_notes(maps[mid].beatmap.notes.time, list(group["t"]))):
            if k < 0:
                skipped.append(
                    {
                        "table": "notes",
                        "line": r.line,
                        "player_id": pid,
                        "map_id": r.map_id,
                        "reason": "no note at that time",
                        "detail": f"t {r.t:g} s: no note of {mid} within {NOTE_MATCH_S:g} s left to match",
                    }
                )
                continue
            keep.append({"player_id": pid, "map_id": mid, "t": r.t, "good": r.good, "note": k})
    return pd.DataFrame(keep, columns=NOTES_COLUMNS), skipped


def _note_map_id(r, maps: dict[str, _Map], by_difficulty: bool) -> str:
    """A note row's workspace map id: with its own difficulty column ``<map_id>-<Difficulty>``; else the id as
    given, or — when the scores were by difficulty — the one ingested difficulty of that map, if only one."""
    if r.difficulty is not None:
        return map_id_for(r.map_id, r.difficulty, r.characteristic)
    if by_difficulty and r.map_id not in maps:
        hits = [m.map_id for m in maps.values() if m.source_map_id == r.map_id]
        if len(hits) == 1:
            return hits[0]
    return r.map_id


def _map_row(m: _Map, folder: str) -> dict:
    bm, info = m.beatmap, m.entry.info
    return {
        "map_id": m.map_id,
        "folder": folder,
        "song_hash": m.entry.song_hash,
        "characteristic": bm.characteristic,
        "difficulty": bm.difficulty,
        "song_name": info.song_name,
        "song_author": info.song_author,
        "level_author": info.level_author,
        "bpm": float(info.bpm),
        "njs": float(bm.njs),
        "n_notes": int(len(bm.notes)),
        "n_bombs": int(len(bm.bombs)),
        "n_walls": int(len(bm.walls)),
        "duration_s": float(bm.song_duration),
        "source_map_id": m.source_map_id,
        "max_score": m.max_score,
    }


def _copy_map(entry: MapEntry, dest: Path) -> None:
    """The map's Info and difficulty files (in Info order) into ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in entry.files():
        src = entry.folder / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest / name)


def ingest_leaderboard(req: LeaderboardRequest) -> LeaderboardResult:
    """Run ``psp ingest --scores`` (see the module docstring). Raises a PspError for malformed input or when no
    row is usable; otherwise writes the whole workspace at ``req.out`` and returns its summary."""
    out = Path(req.out)
    _check_out(out)
    raw = read_scores(req.scores)
    with tempfile.TemporaryDirectory(prefix="psp-lb-") as tmpdir:
        tmp = Path(tmpdir)
        names, bad_inputs = _map_candidates(req.maps)
        row_map, reasons, maps, entries = _resolve_maps(raw, names, tmp)
        plays, skipped = _scores(raw, row_map, reasons)
        if not len(plays):
            why = pd.Series([s["reason"] for s in skipped]).value_counts().to_dict()
            raise TableError(
                f"no usable play: {len(skipped)} rows skipped ({_counts_text(why)})",
                file=req.scores,
                hint="check that each map_id names a map folder or zip given with --maps",
            )
        used = {m.map_id: m for m in maps if m.map_id in set(plays["map_id"])}
        notes = pd.DataFrame(columns=NOTES_COLUMNS)
        if req.notes is not None:
            notes, note_skips = _notes(Path(req.notes), plays, used, raw.has_difficulty)
            skipped += note_skips
        skipped_frame = pd.DataFrame(skipped, columns=SKIP_COLUMNS)
        unscored = _unscored_maps(names, entries, used, raw.has_difficulty, tmp)
        summary = _summary(raw, plays, used, skipped_frame, unscored, len(notes), bad_inputs)
        _write(
            out,
            plays,
            {**used, **{m.map_id: m for m in unscored if isinstance(m, _Map)}},
            notes,
            skipped_frame,
            summary,
            req,
        )
    return LeaderboardResult(out, summary, skipped_frame)


def _unscored_maps(
    names: dict[str, list[Path]], entries: dict, used: dict[str, _Map], by_difficulty: bool, tmp: Path
) -> list[_Map | str]:
    """The given maps no usable play is on — the maps a user wants predicted — loaded so the workspace keeps them:
    with a difficulty column every Standard difficulty not scored, else a map's only Standard difficulty. A map
    that cannot be kept is its name plus the reason instead."""
    out: list[_Map | str] = []
    for name in sorted(names):
        key = BEATSAVER_NAME.match(name)
        if key and names.get(key.group(1)) == names[name]:
            continue  # the same input under its key: seen as that
        e = entries.get(name)
        if e is None:
            try:
                e = _open_map(name, names[name], tmp, len(entries) + len(out))
            except (MapError, TableError) as exc:
                e = f"map does not parse: {exc.message()}"
        if isinstance(e, str):
            out.append(f"{name} ({e})")
            continue
        diffs = [d.difficulty for d in e.info.difficulties if d.characteristic == "Standard"]
        if not by_difficulty and len(diffs) != 1:
            if name not in {m.source_map_id for m in used.values()}:
                out.append(f"{name} (not kept: {len(diffs)} Standard difficulties and no difficulty column)")
            continue
        for diff in diffs if by_difficulty else diffs[:1]:
            mid = map_id_for(name, diff, "Standard") if by_difficulty else name
            if mid not in used:
                m = _load(e, name, diff if by_difficulty else None, "Standard", by_difficulty)
                out.append(m if isinstance(m, _Map) else f"{mid} (not kept: {m})")
    return out


def _counts_text(counts: dict) -> str:
    return ", ".join(f"{v} {k}" for k, v in counts.items()) or "none"


def _few_above(raw: RawScores) -> str:
    """A warning for a per-cent reading that most values contradict (a fraction table with a stray per cent)."""
    low = int((raw.frame["value"].abs() <= 1.0).sum())
    if low * 2 <= len(raw.frame):
        return ""
    return (
        f" — but {low} of {len(raw.frame)} values are at most 1: if they are fractions, the values above 1 are "
        f"the mistake"
    )


def _summary(
    raw: RawScores,
    plays: pd.DataFrame,
    maps: dict,
    skipped: pd.DataFrame,
    unscored: list,
    n_notes: int,
    bad_inputs: list,
) -> dict:
    per = plays.groupby("player_id").size()
    scale = {
        "score": "score: fractions of the map's maximum (0-1)",
        "accuracy": (
            "accuracy in per cent (0-100): the column's maximum is above 1" + _few_above(raw)
            if raw.scale == 100
            else "accuracy as a fraction (0-1): the column's maximum is at most 1"
        ),
        "base_score": "base_score divided by each map's maximum (115 a note, chain links 20, combo ramp)",
    }
    by_table = {t: skipped[skipped["table"] == t]["reason"].value_counts().to_dict() for t in ("scores", "notes")}
    return {
        "kind": KIND,
        "players": int(plays["player_id"].nunique()),
        "maps": int(len(maps)),
        "plays": int(len(plays)),
        "rows_read": int(len(raw.frame)),
        "plays_per_player": {"min": int(per.min()), "median": float(per.median()), "max": int(per.max())},
        "score_column": raw.column,
        "score_columns_present": list(raw.columns),
        "score_scale": scale[raw.column],
        "by_difficulty": raw.has_difficulty,
        "maps_without_scores": {
            "count": len(unscored),
            "kept": sorted(m.map_id for m in unscored if isinstance(m, _Map)),
            "not_kept": [m for m in unscored if isinstance(m, str)],
        },
        "skipped_rows": {
            "scores": {k: int(v) for k, v in by_table["scores"].items()},
            "notes": {k: int(v) for k, v in by_table["notes"].items()},
        },
        "map_inputs_not_maps": [f"{p}: {why}" for p, why in bad_inputs],
        "notes": int(n_notes),
    }


def _write(
    out: Path,
    plays: pd.DataFrame,
    maps: dict,
    notes: pd.DataFrame,
    skipped: pd.DataFrame,
    summary: dict,
    req: LeaderboardRequest,
) -> None:
    """The whole workspace into a temporary folder beside ``out``, then one rename."""
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        ws = Workspace.at(stage)
        folders = {}
        for m in maps.values():
            if m.source_map_id not in folders:
                folders[m.source_map_id] = m.source_map_id
                _copy_map(m.entry, ws.maps_dir / m.source_map_id)
        n_plays = plays.groupby("map_id").size()
        rows = pd.DataFrame([_map_row(m, folders[m.source_map_id]) for m in maps.values()], columns=LB_MAP_COLUMNS)
        rows["n_plays"] = rows["map_id"].map(n_plays).fillna(0).astype(int)
        write_csv_atomic(ws.maps_csv, rows.sort_values("map_id").reset_index(drop=True))
        human = plays.sort_values(["player_id", "map_id"]).reset_index(drop=True)
        human = ScoreTable.from_frame(human[["player_id", "map_id", "score"]].assign(source=HUMAN)).frame
        write_csv_atomic(ws.human_csv, human)
        g = human.groupby("player_id")
        write_csv_atomic(ws.players_csv, pd.DataFrame({"player_id": list(g.groups), "n_plays": g.size().to_numpy()}))
        write_csv_atomic(ws.leaderboard_notes, notes.sort_values(["map_id", "player_id", "t"], kind="stable"))
        write_csv_atomic(ws.leaderboard_skipped, skipped)
        write_json_atomic(ws.manifest, _manifest(ws, summary, req))
        _move_into(stage, out)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)


def _manifest(ws: Workspace, summary: dict, req: LeaderboardRequest) -> dict:
    rel = lambda p: str(Path(p).relative_to(ws.root))  # noqa: E731
    return {
        "kind": KIND,
        "leaderboard_version": VERSION,
        "psp_version": __version__,
        "made_by": "psp ingest --scores",
        "updated": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "inputs": {
            "scores": str(req.scores),
            "maps": [str(p) for p in req.maps],
            "notes": None if req.notes is None else str(req.notes),
        },
        "counts": {
            "plays": summary["plays"],
            "pairs": summary["plays"],
            "players": summary["players"],
            "maps": summary["maps"],
            "notes": summary["notes"],
        },
        "score": summary["score_scale"],
        "files": {
            "maps_dir": rel(ws.maps_dir),
            "maps_csv": rel(ws.maps_csv),
            "players_csv": rel(ws.players_csv),
            "human_csv": rel(ws.human_csv),
            "notes": rel(ws.leaderboard_notes),
            "skipped": rel(ws.leaderboard_skipped),
        },
    }


def read_leaderboard_notes(ws: Workspace) -> pd.DataFrame:
    """``WS/leaderboard/notes.csv`` (player_id, map_id, t, good); empty when the leaderboard had no notes."""
    if not ws.leaderboard_notes.exists():
        return pd.DataFrame(columns=NOTES_COLUMNS)
    return pd.read_csv(ws.leaderboard_notes, dtype={"player_id": str, "map_id": str})


def is_leaderboard(ws: Workspace) -> bool:
    """Whether ``ws`` was made by ``psp ingest --scores``."""
    try:
        return ws.read_manifest().get("kind") == KIND
    except PspError:
        return False


__all__ = [
    "KIND",
    "LeaderboardRequest",
    "LeaderboardResult",
    "ingest_leaderboard",
    "read_leaderboard_notes",
    "is_leaderboard",
]
