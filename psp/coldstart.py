"""Brand-new maps: read map folders or BeatSaver zips nobody has played, roll the player model out on them for a
player and the population agents' panel, and keep the scores in the workspace by map hash.

A new map is one Standard difficulty of a map folder (the player model plays the Standard characteristic; a
map with only 360Degree/90Degree difficulties is refused by the loader). Its ``map_id`` is
``<folder slug>-<first 6 hex digits of the BeatSaver hash>-<difficulty>``, so two folders of the same name
differ. Rollouts use the prediction variant of the workspace's K rows (5 exemplars, 32 candidates per chunk, and
K.csv's prediction selection — skill-matched where it has such rows, else best: the recommender was fitted on those
rows; without K rows, skill-matched, psp generate's default); a job's seed comes from the run's seed and its key
(grid.job_seed), so a cached row equals a recomputed one. The cache,
``WS/synthetic/new-maps/<hash>-<Characteristic>-<Difficulty>.csv``, keys its rows by player, role (own or agent),
checkpoint digest, seed, candidates and selection; rows of another checkpoint are never reused.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from generator.beatmap.info import ROTATING_CHARACTERISTICS
from generator.beatmap.load import load_beatmap
from generator.errors import MapError, ModelError, TableError, WorkspaceError
from generator.ingest.maps import FoundMap, extract_zip, find_map_inputs, read_map, slug
from generator.io import file_digest, write_csv_atomic
from generator.rollout.grid import JobMaker, Variant, plan
from generator.rollout.rollout import RolloutConfig, rollout_many
from generator.rollout.selection import DEFAULT_SELECTION, prediction_selection
from psp.agents import AGENT, panel_players
from psp.donor import ModelHome, model_home
from psp.playermodel import load_generator
from psp.recommend import Ensemble, check_player, fold_in, recommend
from psp.sources.agents import SOURCE as AGENTS
from psp.sources.k import SOURCE as K
from psp.tables import load_scores
from psp.workspace import Workspace

STANDARD = "Standard"
CACHE_COLUMNS = ["player_id", "map_id", "score", "role", "model", "seed", "n_traj", "selection"]
CACHE_KEY = ["player_id", "role", "model", "seed", "n_traj", "selection"]
N_REF, N_TRAJ = 5, 32  # the prediction rows: psp.tables.DEFAULT_N_REF exemplars, generate's 32 candidates
BATCH = 48  # jobs stepped together, as psp generate's default shard: 666 at once held 16 GB


@dataclass(frozen=True)
class NewMap:
    map_id: str
    song_hash: str
    characteristic: str
    difficulty: str
    origin: Path  # the folder or zip the user gave
    beatmap: object  # generator.beatmap.types.Beatmap

    @property
    def cache_name(self) -> str:
        return f"{self.song_hash}-{self.characteristic}-{self.difficulty}.csv"


def read_new_maps(root: str | Path, difficulty: str | None = None) -> list[NewMap]:
    """Every Standard difficulty (or only ``difficulty``) of the map folders and zips under ``root``.

    Raises MapError naming the file and field for a folder that does not parse, a map without a Standard
    difficulty (360/90 maps), or a ``difficulty`` a map lacks; WorkspaceError when ``root`` holds no map."""
    root = Path(root)
    if not root.exists():
        raise WorkspaceError("not found", file=root, field="--maps")
    folders, zips, bad = find_map_inputs([root])
    if bad:
        raise MapError(bad[0][1], file=bad[0][0])
    if not folders and not zips:
        raise MapError("no map folder (with Info.dat) or .zip here", file=root, field="--maps")
    scratch = Path(tempfile.mkdtemp(prefix="psp-newmaps-"))
    try:
        found = [FoundMap(d, d, d.name) for d in folders]
        found += [FoundMap(z, extract_zip(z, scratch / f"{i:03d}"), z.stem) for i, z in enumerate(zips)]
        return [m for f in found for m in _map_difficulties(f, difficulty)]
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _map_difficulties(found, difficulty: str | None) -> list[NewMap]:
    entry = read_map(found)
    info = entry.info
    if not any(d.characteristic == STANDARD for d in info.difficulties):
        chars = info.characteristics()
        rotating = [c for c in chars if c in ROTATING_CHARACTERISTICS]
        why = (
            f"{rotating[0]} maps rotate the lanes around the player, which psp does not model"
            if rotating
            else f"no Standard difficulty (it has {', '.join(chars) or 'none'})"
        )
        raise MapError(
            why, file=info.info_file, field="characteristic", hint="psp plays the Standard characteristic only"
        )
    wanted = (
        [info.find(difficulty, STANDARD)]
        if difficulty is not None
        else [d for d in info.difficulties if d.characteristic == STANDARD]
    )
    name = slug(found.name) or "map"
    return [
        NewMap(
            f"{name}-{entry.song_hash[:6].lower()}-{d.difficulty}",
            entry.song_hash,
            STANDARD,
            d.difficulty,
            found.origin,
            load_beatmap(info.map_dir, d.difficulty, STANDARD),
        )
        for d in wanted
    ]


def workspace_selection(ws: Workspace, home: ModelHome | None = None) -> str:
    """The selection of the K source's prediction rows (its table, WS/synthetic/K.csv; psp.tables.select_synthetic's
    default): the one new maps are rolled out with, so they match the rows the recommender was fitted on (new maps
    are the player model's rollouts: K's rows). Without K.csv, a donor's (``home``) K.csv says, else psp generate's
    default (``DEFAULT_SELECTION``: skill-matched); K rows made before the selection column are best-of-n."""
    path = K.csv(ws)
    if not path.exists() and home is not None and home.donor:
        return workspace_selection(home.ws)
    if not path.exists():
        return DEFAULT_SELECTION
    if "selection" not in pd.read_csv(path, nrows=0).columns:
        return "best"
    return prediction_selection(pd.read_csv(path, usecols=["selection"], dtype=str)["selection"].dropna()) or "best"


def _read_cache(path: Path) -> pd.DataFrame:
    rows = pd.read_csv(path, dtype={"player_id": str, "map_id": str, "role": str, "model": str, "selection": str})
    return rows if "selection" in rows.columns else rows.assign(selection="best")  # made before the column


def cached_rows(
    ws: Workspace, m: NewMap, model_digest: str | None, seed: int, n_traj: int = N_TRAJ, selection: str = "best"
) -> pd.DataFrame:
    """The cached rollout scores of ``m`` made by the checkpoint ``model_digest`` (any, when None), ``seed``,
    ``n_traj`` candidates per chunk and ``selection``."""
    path = ws.coldstart_dir / m.cache_name
    if not path.exists():
        return pd.DataFrame(columns=CACHE_COLUMNS)
    rows = _read_cache(path)
    keep = (rows["seed"] == int(seed)) & (rows["n_traj"] == int(n_traj)) & (rows["selection"] == selection)
    if model_digest is not None:
        keep &= rows["model"] == model_digest
    return rows[keep].assign(map_id=m.map_id).reset_index(drop=True)


def _store(ws: Workspace, m: NewMap, new: pd.DataFrame) -> None:
    path = ws.coldstart_dir / m.cache_name
    old = _read_cache(path) if path.exists() else None
    rows = new[CACHE_COLUMNS] if old is None else pd.concat([old[CACHE_COLUMNS], new[CACHE_COLUMNS]])
    write_csv_atomic(path, rows.drop_duplicates(CACHE_KEY, keep="last"))


def panel_of(ws: Workspace) -> list[str]:
    """The agent panel recorded by psp generate (the agents source's record, WS/synthetic/K.json), or [] when none
    was generated."""
    return panel_players(AGENTS.meta(ws)) or []


def missing_jobs(
    ws: Workspace,
    maps: list[NewMap],
    wanted: dict[str, str],
    model_digest: str | None,
    seed: int,
    n_traj: int = N_TRAJ,
    selection: str = "best",
) -> pd.DataFrame:
    """(player_id, map_id, role) of ``wanted`` (player → role) not cached yet for each map."""
    out = []
    for m in maps:
        have = set(cached_rows(ws, m, model_digest, seed, n_traj, selection)["player_id"])
        out += [(p, m.map_id, role) for p, role in wanted.items() if p not in have]
    return pd.DataFrame(out, columns=["player_id", "map_id", "role"])


def roll_new_maps(
    ws: Workspace,
    maps: list[NewMap],
    wanted: dict[str, str],
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    n_traj: int = N_TRAJ,
    generator: str | Path | None = None,
):
    """Scores of every player in ``wanted`` (player → role ``own``/``agent``; a donor's agents by their row ids,
    psp.donor) on every map, from the cache or rolled out now (then cached) by ws's player model or the donor's
    (``generator``, else the manifest's link). Returns (rows with ``CACHE_COLUMNS``, the rollouts made now by
    (player, map_id))."""
    home = model_home(ws, generator)
    digest, selection = _checkpoint_digest(home.ws), workspace_selection(ws, home)
    todo = missing_jobs(ws, maps, wanted, digest, seed, n_traj, selection)
    rollouts = {}
    if len(todo):
        made, _ = roll_out(
            ws,
            maps,
            todo.assign(player_id=todo["player_id"].map(home.model_id)),
            seed,
            progress,
            n_traj,
            selection,
            home=home,
        )
        rollouts = {(home.row_id(p), mid): r for (p, mid), r in made.items()}
        by_map = {m.map_id: m for m in maps}
        scores = pd.DataFrame(
            [(p, mid, r.score) for (p, mid), r in rollouts.items()], columns=["player_id", "map_id", "score"]
        ).merge(todo, on=["player_id", "map_id"])
        for mid, part in scores.groupby("map_id"):
            _store(ws, by_map[mid], part.assign(model=digest, seed=int(seed), n_traj=int(n_traj), selection=selection))
    rows = pd.concat([cached_rows(ws, m, digest, seed, n_traj, selection) for m in maps], ignore_index=True)
    rows = rows[rows["player_id"].isin(list(wanted))].reset_index(drop=True)
    return rows, rollouts


def _checkpoint_digest(ws: Workspace) -> str:
    ck = ws.generator_paths().checkpoint
    if not ck.exists():
        raise ModelError("no trained player model", file=ck, hint="train one: psp train-generator --workspace WS")
    return file_digest(ck)


def roll_out(
    ws: Workspace,
    maps: list[NewMap],
    todo: pd.DataFrame,
    seed: int = 0,
    progress=None,
    n_traj: int = N_TRAJ,
    selection: str | None = None,
    home: ModelHome | None = None,
):
    """Roll out ``todo`` (player_id — the model's ids —, map_id, role; batches of one role, at most ``BATCH``
    jobs) with the workspace's model, or the donor's of ``home``, and ``selection`` (default
    :func:`workspace_selection`): ({(player, map_id): Rollout}, {player: height}). ``progress(done, total)`` as
    jobs finish. A job's result does not depend on its batch (generator.rollout.rollout)."""
    _, model, cache, reader, _ = load_generator(ws, home=home)
    heights = dict(zip(reader.players["player_id"].astype(str), reader.players["height"].astype(float)))
    unknown = sorted(set(todo["player_id"]) - set(heights))
    if unknown:
        raise TableError(f"unknown player {unknown[0]!r}: not in the workspace's play source", field="--player")
    beatmaps = {m.map_id: m.beatmap for m in maps}
    maker = JobMaker(cache, model, beatmaps.__getitem__, heights)
    selection = selection or workspace_selection(ws, home)
    out, done = {}, 0
    batches = []
    for role in ("own", AGENT):
        variant = Variant(N_REF, int(n_traj), selection, role)
        jobs = plan(todo[todo["role"] == role], [variant], seed) if (todo["role"] == role).any() else todo.iloc[:0]
        batches += [(variant, jobs.iloc[s : s + BATCH]) for s in range(0, len(jobs), BATCH)]
    for variant, jobs in batches:
        made = [maker.job(r)[0] for r in jobs.itertuples()]

        def step(chunk, active, n=len(made), base=done):
            if progress is not None:
                progress(base + n - active, len(todo))

        res = rollout_many(model, made, variant.config(RolloutConfig()), on_step=step)
        out.update({(r.player_id, r.map_id): x for r, x in zip(jobs.itertuples(), res)})
        done += len(made)
        if progress is not None:
            progress(done, len(todo))
    return out, heights


MIN_BAND_WIDTH = 0.10  # a default band narrower than this holds too few plays to rank by (a tenth of the scale)


def default_band(ws: Workspace, player_id: str) -> tuple[float, float]:
    """The middle half (25th-75th percentile) of the player's human scores, widened about its centre to at least
    ``MIN_BAND_WIDTH``: maps where the player is expected to score as they usually do. The tables hold no play
    dates, so every play counts as recent."""
    human = load_scores(ws.require(ws.human_csv, "human score table")).human.frame
    mine = human.loc[human["player_id"].astype(str) == str(player_id), "score"].to_numpy(float)
    if not len(mine):
        raise TableError(f"unknown player {player_id!r}: no human scores", file=ws.human_csv, field="player_id")
    lo, hi = np.quantile(mine, [0.25, 0.75])
    if hi - lo < MIN_BAND_WIDTH:
        mid = (lo + hi) / 2
        lo, hi = mid - MIN_BAND_WIDTH / 2, mid + MIN_BAND_WIDTH / 2
    lo, hi = max(0.0, float(lo)), min(1.0, float(hi))
    return round(lo, 3), round(hi, 3)


def recommend_new_maps(
    ws: Workspace,
    player_id: str,
    maps_dir,
    band: tuple[float, float] | None = None,
    difficulty: str | None = None,
    seed: int = 0,
    progress=None,
    ensemble=None,
    n_traj: int = N_TRAJ,
    by: str = "band",
    generator: str | Path | None = None,
) -> dict:
    """Rank brand-new maps for ``player_id`` by the probability of scoring in ``band`` (default
    :func:`default_band`; ``by="score"``: by predicted score): simulate the player and the agent panel (cached),
    fold the maps into the recommender (WS/fit/recommender) from those rows, predict. With a donor's player model
    (``generator`` or the manifest's link; psp.donor) only the donor's panel plays: ws's players have no
    exemplars there. Returns {"band", "recommendations", "notes", "simulated"}."""
    ens = ensemble or Ensemble.load(ws.fit_dir / "recommender")
    player_id = check_player(ens, player_id, field="--player")
    band = band if band is not None else default_band(ws, player_id)
    home = model_home(ws, generator)
    maps = read_new_maps(maps_dir, difficulty)
    panel = [p for p in panel_of(ws) if p in set(ens.players)]
    if home.donor and not panel:
        raise WorkspaceError(
            "a donor's player model folds new maps in from its agent panel, and the recommender "
            "holds none of its agents",
            file=AGENTS.meta(ws),
            field="agents",
            hint="psp generate --generator WS --agents-per-map A, then psp fit",
        )
    wanted = {**{p: AGENT for p in panel}, **({} if home.donor else {player_id: "own"})}
    rows, made = roll_new_maps(ws, maps, wanted, seed, progress, n_traj, generator=generator)
    notes = (
        []
        if panel
        else [
            "no agent panel in the recommender: new maps are folded in from the player's own "
            "rollout only (psp generate --agents-per-map A, then psp fit)"
        ]
    )
    if home.donor:
        notes.append(
            f"player model of {home.ws.root}: new maps are folded in from its {len(panel)}-agent panel; "
            "the player is not simulated (no motion of theirs in the donor)"
        )
    fold_in(ens, rows.assign(source=K.name)[["player_id", "map_id", "score", "source"]])
    table = recommend(ens, player_id, top=None, band=band, maps=[m.map_id for m in maps], include_played=True, by=by)
    info = {m.map_id: m for m in maps}
    own = rows[rows["player_id"] == player_id].set_index("map_id")["score"]
    recs = [
        dict(
            map_id=r.map_id,
            folder=str(info[r.map_id].origin),
            difficulty=info[r.map_id].difficulty,
            song_hash=info[r.map_id].song_hash,
            y_pred=float(r.y_pred),
            y_std=float(r.y_std),
            p_band=float(r.p_band),
            simulated_score=float(own[r.map_id]) if r.map_id in own.index else None,
        )
        for r in table.itertuples()
    ]
    return dict(
        player_id=player_id,
        band=list(band),
        agents=len(panel),
        recommendations=recs,
        notes=notes,
        simulated=len(made),
        generator=str(home.ws.root) if home.donor else None,
    )
