"""The one place that knows where files live in a workspace.

Layout::

    WS/manifest.json            what built the workspace (seed, scale, versions, counts); ``generator``: the donor
                                player model psp generate --generator recorded (psp.donor)
    WS/world/maps/<map_id>/     procedural map folders (Info.dat + difficulty files)
    WS/world/plays/             simulated human trajectories, chunked
    WS/world/players.csv        latent player parameters (analysis only, never model input); ingest: ids, plays, height
    WS/world/maps.csv           map statistics (analysis only); ingest: map_id → folder, difficulty, characteristic
    WS/replays/                 psp ingest's play store: plays.csv (index), plays/<file_hash>.npz (60 Hz poses,
                                per-note outcomes), maps/<folder>/ (the matched maps' files), skipped.csv
    WS/scores/human.csv         player_id,map_id,score,source
    WS/synthetic/K.csv, P.csv   Robo-Saber scores (kinematic, physics-tracked); K.json says what made K.csv
    WS/synthetic/K.runs/<plan>/ psp generate's shards, jobs.csv, plan.json (resumable runs)
    WS/synthetic/oracle.csv     world only: the world's motion model replaying each pair (a diagnostic)
    WS/synthetic/new-maps/      rollouts of brand-new maps by BeatSaver hash + difficulty (psp recommend --maps)
    WS/splits/                  split protocol outputs
    WS/generator/               the Robo-Saber player model: checkpoint.pt, config.json, curve.csv,
                                validation.json, cache.npz (keyframes of the plays it reads; derived, rebuildable)
    WS/fit/                     metrics.json, predictions.csv, models
    WS/report/                  report.html, report.pdf
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from generator.errors import WorkspaceError


@dataclass(frozen=True)
class Workspace:
    root: Path

    @staticmethod
    def at(root: str | Path) -> Workspace:
        return Workspace(Path(root))

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.json"

    @property
    def world(self) -> Path:
        return self.root / "world"

    @property
    def maps_dir(self) -> Path:
        return self.world / "maps"

    @property
    def plays_dir(self) -> Path:
        return self.world / "plays"

    @property
    def players_csv(self) -> Path:
        return self.world / "players.csv"

    @property
    def maps_csv(self) -> Path:
        return self.world / "maps.csv"

    @property
    def replays_dir(self) -> Path:
        """psp ingest's play store (generator.ingest.store)."""
        return self.root / "replays"

    @property
    def replay_index(self) -> Path:
        return self.replays_dir / "plays.csv"

    @property
    def replay_plays_dir(self) -> Path:
        return self.replays_dir / "plays"

    @property
    def replay_maps_dir(self) -> Path:
        return self.replays_dir / "maps"

    @property
    def replay_skipped(self) -> Path:
        return self.replays_dir / "skipped.csv"

    @property
    def leaderboard_dir(self) -> Path:
        """psp ingest --scores's extra tables (psp.leaderboard): notes.csv, skipped.csv."""
        return self.root / "leaderboard"

    @property
    def leaderboard_notes(self) -> Path:
        """Per-note outcomes of a leaderboard's plays: player_id, map_id, t (song seconds), good (1/0)."""
        return self.leaderboard_dir / "notes.csv"

    @property
    def leaderboard_skipped(self) -> Path:
        """The score and note rows psp ingest --scores skipped: table, line, ids, reason, detail."""
        return self.leaderboard_dir / "skipped.csv"

    @property
    def map_features_csv(self) -> Path:
        """Features read from every map file of the workspace (psp.mapfeatures; derived, rebuildable)."""
        return self.world / "map_features.csv"

    @property
    def human_csv(self) -> Path:
        return self.root / "scores" / "human.csv"

    @property
    def synthetic_dir(self) -> Path:
        """Every synthetic source's table, record and runs (psp.sources: one ``<table>.csv`` each)."""
        return self.root / "synthetic"

    def synthetic_csv(self, source: str) -> Path:
        return self.synthetic_dir / f"{source}.csv"

    def synthetic_meta(self, source: str) -> Path:
        """What made ``synthetic_csv(source)``: the model, the runs merged into it."""
        return self.synthetic_dir / f"{source}.json"

    def synthetic_runs(self, source: str) -> Path:
        """Run folders of ``psp generate`` (one per plan: shards, jobs.csv, plan.json)."""
        return self.synthetic_dir / f"{source}.runs"

    @property
    def coldstart_dir(self) -> Path:
        """Rollouts of brand-new maps (psp recommend --maps, psp playtest), one CSV per map hash + difficulty."""
        return self.synthetic_dir / "new-maps"

    @property
    def splits_dir(self) -> Path:
        return self.root / "splits"

    @property
    def generator_dir(self) -> Path:
        return self.root / "generator"

    def generator_paths(self):
        """Where ``psp train-generator`` writes (a generator.model.train.TrainPaths)."""
        # inner import: keeps psp.workspace (a path table) light: generator.model.train pulls in torch (~6 s)
        from generator.model.train import TrainPaths

        g = self.generator_dir
        return TrainPaths(
            checkpoint=g / "checkpoint.pt",
            config=g / "config.json",
            curve=g / "curve.csv",
            validation=g / "validation.json",
            cache=g / "cache.npz",
        )

    def world_paths(self):
        """The world's files (a generator.world.WorldPaths)."""
        # inner import: keeps psp.workspace (a path table) light: the generator.world package pulls in torch (~6 s)
        from generator.world import WorldPaths

        return WorldPaths(
            maps_dir=self.maps_dir,
            plays_dir=self.plays_dir,
            players_csv=self.players_csv,
            maps_csv=self.maps_csv,
            human_csv=self.human_csv,
            manifest=self.manifest,
        )

    @property
    def fit_dir(self) -> Path:
        return self.root / "fit"

    def selection_fit_dir(self, selection: str) -> Path:
        """A fit of one selection rule's rows (``psp fit --selection S --out WS/fit-S``), which the report's
        per-rule questions read beside WS/fit."""
        return self.root / f"fit-{selection}"

    @property
    def report_dir(self) -> Path:
        return self.root / "report"

    @property
    def lock_file(self) -> Path:
        """The writers' lock (psp.locks); ``.psp.lock.json`` beside it names the holder."""
        return self.root / ".psp.lock"

    def read_manifest(self) -> dict:
        if not self.manifest.exists():
            return {}
        try:
            return json.loads(self.manifest.read_text())
        except json.JSONDecodeError as exc:
            raise WorkspaceError(f"not valid JSON ({exc.msg} at line {exc.lineno})", file=self.manifest) from None

    def generator_link(self) -> dict | None:
        """The donor player model ``psp generate --generator WS`` recorded in the manifest (key ``generator``:
        workspace, checkpoint digest, identity; psp.donor), or None."""
        return self.read_manifest().get("generator")

    def require(self, path: Path, what: str, hint: str | None = None) -> Path:
        """Return ``path`` or raise a WorkspaceError saying which file is missing and how to make it."""
        if not path.exists():
            raise WorkspaceError(f"missing {what}", file=path, hint=hint)
        return path
