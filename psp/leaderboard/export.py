"""A world workspace exported as a real leaderboard would come: a score table, map folders, per-note outcomes.

What a user of a real leaderboard has, made from a world (``psp world``) so the leaderboard path can be
measured against the world's truth: ``scores.csv`` (``player_id, map_id, difficulty, score``: map_id is the map
folder's name, as a user's export names a BeatSaver map, and difficulty the game's name), ``maps/<folder>/``
(the world's map folders as written, real formats), ``notes.csv`` (``map_id, difficulty, player_id, t, good``:
every colour note of every play, t its song time, good 1 for a good cut) — and no motion. ``psp ingest --scores
OUT/scores.csv --maps OUT/maps --notes OUT/notes.csv`` reads it back into the world's own map ids
(``<folder>-<Difficulty>``), plays and scores.

The world stores each play's random draws, not its per-note verdicts (``generator.world.store``), so the notes
are regenerated: each map's stored plays are rebuilt from their draws and rescored by TorchSaber, exactly as the
world builder scored them; a play whose rescored score or good-cut count differs from the stored one is a
WorldError (the world would not be the one that was built). The rows of both tables are shuffled by ``seed``: a
real export's row order means nothing, and the ingest must not lean on it.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import WorkspaceError, WorldError
from generator.executor import Backend, run_jobs
from generator.io import write_csv_atomic, write_json_atomic
from generator.torchsaber.types import OUTCOME_GOOD
from generator.world.scoring import score_plays
from generator.world.store import WorldReader
from psp.workspace import Workspace

SCORE_TOLERANCE = 1e-5  # batched float32 arithmetic moves TorchSaber scores by < 1e-6 (docs/ARCHITECTURE.md)
BATCH = 64  # plays regenerated at once, as the world builder's default batch


@dataclass(frozen=True)
class Export:
    """Where an export went and what it holds."""

    out: Path
    scores: Path
    maps_dir: Path
    notes: Path | None
    n_plays: int
    n_maps: int
    n_notes: int


def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise WorkspaceError("the export folder exists and is not empty", file=out, hint="give a new folder")


def _scores(human: pd.DataFrame, maps: pd.DataFrame, top: int | None) -> pd.DataFrame:
    rows = human[["player_id", "map_id", "score"]].merge(
        maps[["map_id", "folder", "difficulty"]], on="map_id", how="left", validate="many_to_one"
    )
    if rows["folder"].isna().any():
        raise WorldError(
            f"human.csv names map {rows.loc[rows['folder'].isna(), 'map_id'].iloc[0]!r} that maps.csv lacks",
            field="map_id",
        )
    if top is not None:
        rows = rows.sort_values(["map_id", "score"], ascending=[True, False], kind="stable").groupby("map_id").head(top)
    return rows


@dataclass(frozen=True)
class NotesContext:
    """What every per-map notes job reads (``generator.executor``: forked workers share it)."""

    reader: WorldReader
    plays: dict  # map_id → its exported plays (player_id, score[, n_good])


def notes_job(ctx: NotesContext, map_id: str) -> pd.DataFrame:
    """One map's per-note outcomes (player_id, t, good): a job of :func:`generator.executor.run_jobs`."""
    return _map_notes(ctx.reader, map_id, ctx.plays[map_id])


def _map_notes(reader: WorldReader, map_id: str, plays: pd.DataFrame) -> pd.DataFrame:
    """Per-note outcomes of the given stored plays (player_id, score, n_good) of one map, checked."""
    bm = reader.beatmap(map_id)
    parts = []
    ids = plays["player_id"].tolist()
    for s in range(0, len(ids), BATCH):
        batch = ids[s : s + BATCH]
        poses, times, heights = reader.map_trajectories(map_id, batch, bm)
        for pid, res, (_, want) in zip(
            batch, score_plays(bm, poses, times, heights, batch, map_id), plays.iloc[s : s + BATCH].iterrows()
        ):
            good = (np.asarray(res.outcome) == OUTCOME_GOOD).astype(int)
            if abs(float(res.score) - float(want["score"])) > SCORE_TOLERANCE or (
                "n_good" in want and int(good.sum()) != int(want["n_good"])
            ):
                raise WorldError(
                    f"the play of {pid} on {map_id} rescored {res.score:.6f} ({good.sum()} good cuts); "
                    f"stored {want['score']:.6f}",
                    field="score",
                    hint="the world no longer regenerates as built; rebuild it with psp world",
                )
            parts.append(pd.DataFrame({"player_id": pid, "t": bm.notes.time, "good": good}))
    out = pd.concat(parts, ignore_index=True)
    return out


def export_leaderboard(
    workspace: str | Path,
    out_dir: str | Path,
    seed: int = 0,
    *,
    notes: bool = True,
    top: int | None = None,
    backend: Backend | None = None,
) -> Export:
    """Export the world at ``workspace`` as a leaderboard into the new folder ``out_dir`` (see the module
    docstring). ``top``: keep each map's ``top`` best plays only (a public leaderboard's cut; None keeps every
    play); ``notes=False`` skips the per-note table (its regeneration costs about what building the plays did;
    ``backend``, e.g. ``Backend(workers=2)``, runs it one job per map through ``generator.executor``).
    Every map folder is exported, so maps nobody played stay maps nobody has scored. Written into a temporary
    folder beside ``out_dir`` and renamed, so a failed export leaves nothing."""
    ws = Workspace.at(workspace)
    out = Path(out_dir)
    _check_out(out)
    reader = WorldReader.open(ws.world_paths())
    human = pd.read_csv(
        ws.require(ws.human_csv, "world scores", "build the world with psp world"),
        dtype={"player_id": str, "map_id": str},
    )
    maps = reader.maps.astype({"map_id": str, "folder": str, "difficulty": str})
    rows = _scores(human, maps, top)
    rng = np.random.default_rng([int(seed), 24])
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for folder in sorted(maps["folder"].unique()):
            shutil.copytree(ws.maps_dir / folder, stage / "maps" / folder)
        table = rows[["player_id", "folder", "difficulty", "score"]].rename(columns={"folder": "map_id"})
        write_csv_atomic(stage / "scores.csv", table.iloc[rng.permutation(len(table))])
        n_notes = 0
        if notes:
            keep = human.merge(rows[["player_id", "map_id"]], on=["player_id", "map_id"])
            by_map = {str(m): g.reset_index(drop=True) for m, g in keep.groupby("map_id", sort=True)}
            found = run_jobs(notes_job, NotesContext(reader, by_map), list(by_map), backend or Backend())
            where = maps.set_index("map_id")
            parts = [
                nt.assign(map_id=where.loc[mid, "folder"], difficulty=where.loc[mid, "difficulty"])
                for mid, nt in zip(by_map, found)
            ]
            frame = pd.concat(parts, ignore_index=True)[["map_id", "difficulty", "player_id", "t", "good"]]
            write_csv_atomic(stage / "notes.csv", frame.iloc[rng.permutation(len(frame))])
            n_notes = len(frame)
        write_json_atomic(
            stage / "export.json",
            {
                "made_by": "psp.leaderboard.export",
                "world": str(ws.root),
                "world_seed": int(reader.seed),
                "seed": int(seed),
                "top": top,
                "plays": int(len(table)),
                "maps": int(len(maps)),
                "notes": int(n_notes),
            },
        )
        if out.exists():
            out.rmdir()
        os.replace(stage, out)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    return Export(
        out,
        out / "scores.csv",
        out / "maps",
        out / "notes.csv" if notes else None,
        int(len(table)),
        int(len(maps)),
        int(n_notes),
    )
