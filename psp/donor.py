"""A player model from elsewhere: a workspace without motion (a leaderboard made by ``psp ingest --scores``) plays
the agent panel of another workspace's player model — the donor, usually a synthetic world.

``psp generate --workspace LB --generator WORLD --synthetic K --agents-per-map A`` names the donor; the run records
the link in LB's manifest (key ``generator``), so later ``psp recommend`` and ``psp playtest`` on LB find it
without the flag. What the donor gives:

- its checkpoint, checked against the donor's own world and paper split (the identity it was trained on), never
  against the leaderboard's (which has no plays to train on: that check is skipped explicitly, and the donor's
  identity is recorded in K.json instead);
- its agent panel (``psp.agents.agent_panel`` of the donor's split): the panel's skill strata are the donor's
  population, and every agent plays with its own exemplars, drawn from the donor's plays;
- its players' heights.

What it does not give: the leaderboard players' own style. They have no exemplars in the donor, so no own-player
K rows exist on a leaderboard; its players enter a fit through their scores alone, and the panel's rows tie the
maps together. Agent rows carry player ids ``donor:<donor player id>`` so they never merge with a leaderboard
player of the same name (an exported world has the donor's id scheme).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from generator.beatmap import load_beatmap
from generator.errors import WorkspaceError
from generator.ingest.store import STORE_KIND
from generator.io import file_digest, write_json_atomic
from generator.world import WorldReader, fresh_plays
from generator.world.motion import map_geometry
from generator.world.oracle import outside_map_index
from psp.workspace import Workspace

DONOR_PREFIX = "donor:"  # agent rows of a donor's panel: ids apart from the workspace's own players
LINK_KEY = "generator"  # the manifest key psp generate --generator writes
WORLD_BATCH = 8  # agents one world-motion call plays at once (a 4-min map is 14 400 frames an agent)


@dataclass(frozen=True)
class ModelHome:
    """Where a workspace's player model and agent panel live: the workspace itself, or a donor workspace."""

    ws: Workspace  # the workspace holding checkpoint, cache and paper split
    donor: bool = False

    def row_id(self, model_id: str) -> str:
        """A model player's id as it appears in the workspace's synthetic rows."""
        return f"{DONOR_PREFIX}{model_id}" if self.donor else str(model_id)

    def model_id(self, row_id: str) -> str:
        """The model's player id of a synthetic row's player (the inverse of :meth:`row_id`)."""
        row_id = str(row_id)
        if self.donor and row_id.startswith(DONOR_PREFIX):
            return row_id[len(DONOR_PREFIX) :]
        return row_id


def model_home(ws: Workspace, generator: str | Path | None = None) -> ModelHome:
    """The donor named by ``generator`` (``--generator``), else the one linked in ws's manifest, else ws itself.

    Raises WorkspaceError naming the folder (or the manifest field) when the donor folder is not there."""
    if generator is not None:
        donor = Workspace.at(generator)
        if not donor.root.is_dir():
            raise WorkspaceError("donor workspace folder not found", file=donor.root, field="--generator")
        return _home(ws, donor)
    link = ws.generator_link() if ws.manifest.exists() else None
    if not link:
        return ModelHome(ws)
    root = link.get("workspace") if isinstance(link, dict) else None
    if not root or not Path(root).is_dir():
        raise WorkspaceError(
            f"the linked donor workspace {root!r} is not there",
            file=ws.manifest,
            field=f"{LINK_KEY}.workspace",
            hint="give --generator WS again (psp generate records it)",
        )
    return _home(ws, Workspace.at(root))


def _home(ws: Workspace, donor: Workspace) -> ModelHome:
    same = donor.root.resolve() == ws.root.resolve()
    return ModelHome(ws if same else donor, donor=not same)


def donor_identity(home: ModelHome, identity: dict) -> dict:
    """What K.json and the manifest link keep about a donor: its folder, checkpoint digest and ``identity``, the
    world + split fingerprint its checkpoint was trained on (the loaded checkpoint's ``identity``)."""
    ck = home.ws.generator_paths().checkpoint
    return {"workspace": str(home.ws.root.resolve()), "checkpoint": file_digest(ck), "identity": dict(identity)}


def record_link(ws: Workspace, record: dict) -> bool:
    """Keep the donor link in ws's manifest (key ``generator``); False when ws has no manifest to keep it in."""
    if not ws.manifest.exists():
        return False
    man = ws.read_manifest()
    if man.get(LINK_KEY) != record:
        write_json_atomic(ws.manifest, {**man, LINK_KEY: record})
    return True


def workspace_maps(ws: Workspace) -> tuple[list[str], Callable[[str], object]]:
    """(map ids, beatmap loader) of every map a workspace knows: a world's maps, psp ingest's matched replay maps,
    or a leaderboard's map folders (WS/world/maps.csv: map_id, folder, difficulty[, characteristic]; the folders
    under WS/world/maps/)."""
    kind = ws.read_manifest().get("kind")
    if kind == "psp-world":
        reader = WorldReader.open(ws.world_paths())
        return sorted(reader.maps["map_id"].astype(str)), reader.beatmap
    if kind == STORE_KIND:
        return _table_maps(ws, ws.maps_csv, ws.replay_maps_dir)
    return _table_maps(ws, ws.maps_csv, ws.maps_dir)  # psp ingest --scores: WS/world/maps.csv + map folders


def _table_maps(ws: Workspace, maps_csv: Path, maps_dir: Path):
    ws.require(maps_csv, "map table", hint="make the workspace with psp world or psp ingest")
    maps = pd.read_csv(maps_csv, dtype={"map_id": str, "folder": str, "difficulty": str})
    missing = [c for c in ("map_id", "folder", "difficulty") if c not in maps.columns]
    if missing:
        raise WorkspaceError(f"map table lacks column {missing[0]!r}", file=maps_csv, field=missing[0])
    rows = maps.drop_duplicates("map_id").set_index("map_id")

    def beatmap(map_id: str):
        if map_id not in rows.index:
            raise WorkspaceError(f"unknown map_id {map_id!r}", file=maps_csv, field="map_id")
        r = rows.loc[map_id]
        char = (
            r["characteristic"]
            if "characteristic" in rows.columns and isinstance(r["characteristic"], str)
            else "Standard"
        )
        return load_beatmap(maps_dir / str(r["folder"]), str(r["difficulty"]), char)

    return sorted(rows.index.astype(str)), beatmap


def world_players(home: ModelHome, field: str = "--motion") -> pd.DataFrame:
    """The player traits of ``home``'s world, what the world's own motion model moves. Only a world has them, so
    any other workspace is refused with an error naming ``field`` (the flag that asked for the world's motion)."""
    if not home.ws.manifest.exists() or home.ws.read_manifest().get("kind") != "psp-world":
        raise WorkspaceError(
            "the world's motion model plays only a world's players: this workspace has no player traits",
            file=home.ws.manifest,
            field=field,
            hint="give a world as --generator",
        )
    return WorldReader.open(home.ws.world_paths()).players


def world_panel_plays(players: pd.DataFrame, ids, beatmap, map_id: str, seed: int, device: str = "cpu"):
    """The world's own motion model playing the players ``ids`` (rows of ``players``, their true traits) on a map
    outside the world, keyed by its id (generator.world.fresh_plays): yields (ids, poses (C, F, 3, 7), times (F,),
    SimResults) per batch of ``WORLD_BATCH``. The plays depend on (seed, map id, player), not on the batch."""
    index = pd.Series(np.arange(len(players)), index=players["player_id"].astype(str))
    pidx = index[pd.Index([str(p) for p in ids])].to_numpy()
    geom, key = map_geometry(beatmap), outside_map_index(map_id)
    for s in range(0, len(pidx), WORLD_BATCH):
        part = pidx[s : s + WORLD_BATCH]
        poses, times, res = fresh_plays(beatmap, geom, players, part, seed, key, device=device)
        yield players["player_id"].astype(str).to_numpy()[part], poses, times, res
