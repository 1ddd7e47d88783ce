"""The play store of ingested replays, and :class:`ReplayPlays`, the PlaySource over it.

Layout (under the store folder, ``WS/replays/``)::

    plays/<file_hash>.npz   one ingested replay: times (F,) at 60 Hz, poses (F, 3, 7) float32 in the game's
                            coordinates as recorded (not mirrored, not normalised), height, left_handed, and the
                            per-note outcomes in map order: outcome (TorchSaber), recorded (the game's, −1 when
                            unmatched), pre, post, swing
    plays.csv               the index: one row per ingested replay (file_hash, file, format, player_id, map_id,
                            score = TorchSaber, recorded_score, note counts, agreement, ...)
    maps/<folder>/          the matched maps' Info and difficulty files, so later commands can load them
    skipped.csv             the last run's skipped inputs: kind, file, reason

Each play file and each table is written atomically (temp + rename), play files before the index that names
them, so an interrupted run leaves only whole files and an index that names only whole plays.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from generator.beatmap import load_beatmap
from generator.beatmap.types import Beatmap
from generator.errors import WorkspaceError
from generator.io import write_npz_atomic
from generator.model.plays import Trajectory

STORE_KIND = "psp-replays"
STORE_VERSION = 1
INDEX_COLUMNS = [
    "file_hash",
    "file",
    "format",
    "player_id",
    "map_id",
    "song_hash",
    "characteristic",
    "difficulty",
    "score",
    "recorded_score",
    "game_score_estimate",
    "n_notes",
    "n_good",
    "n_bad",
    "n_miss",
    "bomb_hits",
    "wall_hits",
    "good_agreement",
    "n_frames",
    "rate",
    "height",
    "left_handed",
]
PLAY_ARRAYS = ("times", "poses", "outcome", "recorded", "pre", "post", "swing")


def play_path(plays_dir: Path, file_hash: str) -> Path:
    return Path(plays_dir) / f"{file_hash}.npz"


def write_play(path: Path, arrays: dict) -> None:
    write_npz_atomic(path, arrays)


def read_play(path: Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError) as exc:
        raise WorkspaceError(
            f"unreadable play file ({exc})", file=path, hint="delete it and its row in plays.csv, then rerun psp ingest"
        ) from None


def read_index(path: Path) -> pd.DataFrame:
    if not Path(path).exists():
        return pd.DataFrame(columns=INDEX_COLUMNS)
    try:
        return pd.read_csv(path, dtype={"file_hash": str, "player_id": str, "map_id": str, "song_hash": str})
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise WorkspaceError(f"unreadable play index ({exc})", file=path) from None


@dataclass
class ReplayPlays:
    """Ingested replays as a PlaySource: one play per (player, map) — the first ingested when there are repeats;
    the score is the mean TorchSaber score of the pair's plays (as ``scores/human.csv`` holds)."""

    index_csv: Path
    plays_dir: Path
    maps_dir: Path
    maps_csv: Path
    players_csv: Path | None = None
    _index: pd.DataFrame = field(init=False, repr=False)
    maps: pd.DataFrame = field(init=False, repr=False)
    players: pd.DataFrame = field(init=False, repr=False)

    def __post_init__(self):
        for p in (self.index_csv, self.maps_csv):
            if not Path(p).exists():
                raise WorkspaceError("missing ingested-replay table", file=p, hint="run psp ingest --out WS")
        self._index = read_index(self.index_csv)
        if self._index.empty:
            raise WorkspaceError(
                "the workspace holds no ingested plays",
                file=self.index_csv,
                hint="run psp ingest with replays that match your maps",
            )
        self.maps = pd.read_csv(self.maps_csv, dtype={"map_id": str, "folder": str, "song_hash": str})
        self._maps = self.maps.set_index("map_id")
        if self.players_csv is not None and Path(self.players_csv).exists():
            self.players = pd.read_csv(self.players_csv, dtype={"player_id": str})
        else:
            self.players = self._index.groupby("player_id", as_index=False)["height"].median()
        first = self._index.drop_duplicates(["player_id", "map_id"], keep="first")
        self._first = {(r.player_id, r.map_id): r.file_hash for r in first.itertuples()}

    def plays(self) -> pd.DataFrame:
        g = self._index.groupby(["player_id", "map_id"], sort=False, as_index=False)["score"].mean()
        return g[["player_id", "map_id", "score"]].reset_index(drop=True)

    def beatmap(self, map_id: str) -> Beatmap:
        if map_id not in self._maps.index:
            raise WorkspaceError(f"unknown map_id {map_id!r}", file=self.maps_csv, field="map_id")
        row = self._maps.loc[map_id]
        return load_beatmap(Path(self.maps_dir) / row["folder"], row["difficulty"], row["characteristic"])

    def trajectories(
        self, map_id: str, player_ids: list[str], beatmap: Beatmap | None = None, every: int = 1
    ) -> list[Trajectory]:
        """Recorded plays: every frame is read, whatever ``every`` says (``PlaySource.trajectories``)."""
        # inner import: keeps the store torch-free (psp ingest, psp.mapfeatures): torchsaber.simulate pulls in torch
        from generator.torchsaber.simulate import mirror_poses

        out = []
        for p in player_ids:
            key = self._first.get((str(p), map_id))
            if key is None:
                raise WorkspaceError(f"player {p} did not play {map_id}", file=self.index_csv, field="player_id")
            d = read_play(play_path(self.plays_dir, key))
            poses = d["poses"].astype(np.float64)
            if bool(d["left_handed"]):  # as played on the unmirrored map (what TorchSaber scored)
                poses = mirror_poses(poses)
            out.append(Trajectory(d["times"].astype(np.float64), poses, float(d["height"])))
        return out

    def identity(self) -> dict:
        keys = sorted(self._first.values())
        fp = hashlib.sha256("\n".join(keys).encode()).hexdigest()[:16]
        return {
            "kind": STORE_KIND,
            "store_version": STORE_VERSION,
            "plays": len(keys),
            "maps": int(self._index["map_id"].nunique()),
            "players": int(self._index["player_id"].nunique()),
            "fingerprint": fp,
        }
