"""Build a synthetic world into explicit paths: maps, players, who-plays-what, plays and human scores.

Stages (each deterministic for the seed, each resumable):

1. songs → map folders (Info.dat v2 + v3 difficulties), skipped when a folder exists; ``maps.csv``;
2. players → ``players.csv`` (re-read with exact float parsing: motion depends on those values);
3. the play matrix (heavy-tailed popularity, skill-matched choices);
4. plays, one chunk per ``maps_per_chunk`` map difficulties: each map is read back through the
   project's map parser, its plays' draws sampled (keyed by seed, map and player, so chunking and
   worker count never change them), trajectories generated and scored by TorchSaber; a chunk file
   is written atomically and skipped on rerun, so a killed build continues where it stopped; chunks
   are jobs of ``generator.executor`` (in process, forked workers or Ray tasks: the same files);
5. ``human.csv`` and the manifest, from the chunks.

Random streams: ``default_rng([seed, stream, ...keys])`` — songs (1, song), players (2), popularity
(3), play matrix (4), play draws (5, map, player).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from generator.beatmap import jump_distance, load_beatmap
from generator.errors import WorldError
from generator.executor import Backend, run_jobs
from generator.io import remove_leftovers, write_csv_atomic, write_json_atomic

from . import motion
from .config import WorldConfig
from .mapfiles import write_song
from .mapgen import generate_song
from .players import player_arrays, sample_players
from .playmatrix import map_difficulty, sample_plays
from .scoring import score_plays
from .store import chunk_path, play_motions, read_chunk, read_table, sample_draws, write_chunk
from .version import WORLD_VERSION  # written into build.json and the manifest (its home: version.py)


@dataclass(frozen=True)
class WorldPaths:
    """Where a world goes (the CLI fills this from psp.workspace; the library never guesses)."""

    maps_dir: Path
    plays_dir: Path
    players_csv: Path
    maps_csv: Path
    human_csv: Path
    manifest: Path

    @property
    def build_state(self) -> Path:
        return Path(self.plays_dir).parent / "build.json"


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not (0 <= int(seed) < 2**32):
        raise WorldError(f"expected an integer seed in [0, 2**32), got {seed!r}", field="seed")
    return int(seed)


def build_maps(cfg: WorldConfig, seed: int, maps_dir: Path, progress: bool = True) -> pd.DataFrame:
    """Generate and write every song; the maps table (one row per difficulty), sorted by map_id."""
    rows = []
    pop_rng = np.random.default_rng([seed, 3])
    song_pop = np.exp(pop_rng.normal(0.0, cfg.popularity_sigma, cfg.n_songs))
    for i in tqdm(range(cfg.n_songs), desc="maps", unit="song", disable=not progress):
        specs = generate_song(i, cfg, np.random.default_rng([seed, 1, i]))
        write_song(Path(maps_dir) / specs[0].song, specs)
        diff_pop = np.exp(np.random.default_rng([seed, 3, i]).normal(0.0, 0.4, len(specs)))
        for spec, dp in zip(specs, diff_pop):
            n = len(spec.notes["b"])
            row = {
                "map_id": spec.map_id,
                "song": spec.song,
                "folder": spec.song,
                "difficulty": spec.difficulty,
                "level": spec.level,
                "bpm": spec.bpm,
                "njs": spec.njs,
                "offset": spec.offset,
                "jump_distance": jump_distance(spec.bpm, spec.njs, spec.offset),
                "duration": spec.duration,
                "n_notes": n,
                "nps": n / spec.duration,
                "n_bombs": len(spec.bombs["b"]),
                "n_walls": len(spec.walls["b"]),
                "difficulty_value": float(map_difficulty(spec.level, spec.style["stars"])),
                "popularity": float(song_pop[i] * dp),
            }
            row.update({f"style_{k}": v for k, v in spec.style.items()})
            rows.append(row)
    return pd.DataFrame(rows).sort_values("map_id", kind="stable").reset_index(drop=True)


@dataclass(frozen=True)
class ChunkContext:
    """What every chunk job reads: the world's tables and where its files go (one copy per worker)."""

    maps: pd.DataFrame
    plays: dict  # map index → player indices, sorted
    players: pd.DataFrame
    traits: dict  # player_arrays(players)
    seed: int
    maps_dir: str
    plays_dir: str
    per_chunk: int
    device: str
    batch: int


def simulate_chunk(c: ChunkContext, k: int) -> int:
    """Simulate and write chunk ``k`` (its maps' plays) unless it exists; returns plays written."""
    path = chunk_path(c.plays_dir, k)
    if path.exists():
        return 0
    out = {
        key: []
        for key in (
            "map_index",
            "player_index",
            "note_draws",
            "play_draws",
            "wall_draws",
            "score",
            "n_good",
            "n_bad",
            "n_miss",
            "bomb_hits",
            "wall_hits",
            "game_score",
            "n_notes",
            "n_walls",
        )
    }
    batches = []  # (beatmap, map_id, player ids, motion item) per batch of one map's plays
    for mi, bm, pidx, draws in _chunk_maps(c, k):
        N, W = len(bm.notes), len(bm.walls)
        geom = motion.map_geometry(bm)
        nd, pdr, wd = (np.stack([d[i] for d in draws]) for i in range(3))
        traits = {key: v[pidx] for key, v in c.traits.items()}
        for s in range(0, len(pidx), c.batch):  # bound memory on very popular maps
            sl = slice(s, s + c.batch)
            t_sub = {key: v[sl] for key, v in traits.items()}
            batches.append(
                (
                    bm,
                    c.maps["map_id"].iloc[mi],
                    c.players["player_id"].to_numpy()[pidx[sl]],
                    (geom, t_sub, nd[sl], pdr[sl], wd[sl]),
                )
            )
        for key, v in (
            ("map_index", [mi] * len(pidx)),
            ("player_index", [int(p) for p in pidx]),
            ("note_draws", [d[0] for d in draws]),
            ("play_draws", [d[1] for d in draws]),
            ("wall_draws", [d[2] for d in draws]),
            ("n_notes", [N] * len(pidx)),
            ("n_walls", [W] * len(pidx)),
        ):
            out[key].extend(v)
    # the chunk's plays planned together (the arm's solves batched across its maps), then made and scored map by map
    for (bm, map_id, pids, item), (poses, times, _) in zip(batches, play_motions(b[3] for b in batches)):
        for r in score_plays(bm, poses, times, item[1]["height"], pids, map_id, device=c.device):
            for key, v in (
                ("score", float(r.score)),
                ("n_good", r.n_good),
                ("n_bad", r.n_bad),
                ("n_miss", r.n_miss),
                ("bomb_hits", r.bomb_hits),
                ("wall_hits", r.wall_hits),
                ("game_score", int(r.game_score_estimate)),
            ):
                out[key].append(v)
    arrays = _chunk_arrays(out)
    write_chunk(path, arrays)
    return len(arrays["score"])


def _chunk_maps(c: ChunkContext, k: int):
    """(map index, beatmap, player indices, their plays' draws) of chunk ``k``'s maps that someone plays."""
    for mi in range(k * c.per_chunk, min((k + 1) * c.per_chunk, len(c.maps))):
        pidx = c.plays.get(mi)
        if pidx is None or not len(pidx):
            continue
        row = c.maps.iloc[mi]
        bm = load_beatmap(Path(c.maps_dir) / row["folder"], row["difficulty"])
        yield mi, bm, pidx, [sample_draws(c.seed, mi, int(p), len(bm.notes), len(bm.walls)) for p in pidx]


def _chunk_arrays(out: dict) -> dict:
    """A chunk file's arrays from the per-play lists ``simulate_chunk`` collected."""
    n_notes = np.asarray(out["n_notes"], dtype=np.int64)
    n_walls = np.asarray(out["n_walls"], dtype=np.int64)
    arrays = {
        "map_index": np.asarray(out["map_index"], dtype=np.int32),
        "player_index": np.asarray(out["player_index"], dtype=np.int32),
        "note_off": np.concatenate([[0], np.cumsum(n_notes)]).astype(np.int64),
        "note_draws": (
            np.concatenate(out["note_draws"]) if out["note_draws"] else np.zeros((0, motion.N_NOTE_DRAWS), np.float16)
        ),
        "play_draws": (
            np.stack(out["play_draws"]) if out["play_draws"] else np.zeros((0, motion.N_PLAY_DRAWS), np.float16)
        ),
        "wall_off": np.concatenate([[0], np.cumsum(n_walls)]).astype(np.int64),
        "wall_draws": np.concatenate(out["wall_draws"]) if out["wall_draws"] else np.zeros(0, np.float16),
        "score": np.asarray(out["score"], dtype=np.float64),
        "game_score": np.asarray(out["game_score"], dtype=np.int64),
    }
    for key in ("n_good", "n_bad", "n_miss", "bomb_hits", "wall_hits"):
        arrays[key] = np.asarray(out[key], dtype=np.int32)
    return arrays


def build_world(
    cfg: WorldConfig,
    seed: int,
    paths: WorldPaths,
    *,
    workers: int = 1,
    progress: bool = True,
    device: str = "cpu",
    versions: dict | None = None,
    max_chunks: int | None = None,
    batch: int = 64,
    backend: Backend | None = None,
) -> dict:
    """Build (or continue building) the world; returns the manifest.

    The chunks run on ``backend`` (default: ``workers`` local processes); every backend writes the
    same files. ``max_chunks`` stops after that many new chunks (for tests of resumption: the result
    of a stopped build followed by a full one is identical to one full build).
    """
    seed = _check_seed(seed)
    cfg = cfg.validate()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise WorldError(f"expected workers >= 1, got {workers!r}", field="workers")
    backend = (backend or Backend(workers=workers)).preflight()
    t0 = time.time()
    state = _claim_folder(cfg, seed, paths)
    maps = build_maps(cfg, seed, paths.maps_dir, progress)
    write_csv_atomic(paths.maps_csv, maps)
    maps = read_table(paths.maps_csv)
    players = sample_players(cfg.n_players, np.random.default_rng([seed, 2]), skill_tail=cfg.skill_tail)
    write_csv_atomic(paths.players_csv, players)
    players = read_table(paths.players_csv)
    plays = sample_plays(maps, players, cfg, np.random.default_rng([seed, 4]))
    by_map = _plays_by_map(plays, maps, players)
    n_chunks = (len(maps) + cfg.maps_per_chunk - 1) // cfg.maps_per_chunk
    Path(paths.plays_dir).mkdir(parents=True, exist_ok=True)
    todo = [k for k in range(n_chunks) if not chunk_path(paths.plays_dir, k).exists()]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    ctx = ChunkContext(
        maps=maps,
        plays=by_map,
        players=players,
        traits=player_arrays(players),
        seed=seed,
        maps_dir=str(paths.maps_dir),
        plays_dir=str(paths.plays_dir),
        per_chunk=cfg.maps_per_chunk,
        device=device,
        batch=int(batch),
    )
    bar = tqdm(total=len(todo), desc="plays", unit="chunk", disable=not progress)
    run_jobs(simulate_chunk, ctx, todo, backend, on_done=lambda i, n: bar.update(1))
    bar.close()
    _remove_leftovers(paths)  # no writer is live now: temp files are those of workers that died
    done = [k for k in range(n_chunks) if chunk_path(paths.plays_dir, k).exists()]
    if len(done) < n_chunks:
        return {"complete": False, "chunks_done": len(done), "chunks": n_chunks}
    human = assemble_scores(paths.plays_dir, n_chunks, maps, players)
    write_csv_atomic(paths.human_csv, human)
    manifest = _manifest(cfg, seed, paths, state, versions, maps, players, human, n_chunks)
    write_json_atomic(paths.manifest, manifest)
    manifest["build_seconds"] = time.time() - t0  # reported, not written: files stay deterministic
    return manifest


def _claim_folder(cfg: WorldConfig, seed: int, paths: WorldPaths) -> dict:
    """Record this build's seed and config in the folder, refusing one that holds another world; clear the
    temp files of an interrupted build. Returns the recorded state."""
    state = {"world_version": WORLD_VERSION, "seed": seed, "config": json.loads(json.dumps(cfg.to_dict()))}
    if paths.build_state.exists():
        old = json.loads(paths.build_state.read_text())
        if old != state:
            raise WorldError(
                f"this folder holds a world built with seed {old.get('seed')} and scale "
                f"{old.get('config', {}).get('scale')!r}; refusing to mix worlds",
                file=paths.build_state,
                hint="choose a new --out folder or delete the old world",
            )
    write_json_atomic(paths.build_state, state)
    _remove_leftovers(paths)
    return state


def _manifest(cfg, seed, paths, state, versions, maps, players, human, n_chunks) -> dict:
    """The complete world's manifest: its seed, config, versions, counts and file names."""
    return {
        "kind": "psp-world",
        "world_version": WORLD_VERSION,
        "seed": seed,
        "scale": cfg.scale,
        "config": state["config"],
        "versions": dict(versions or {}),
        "complete": True,
        "counts": {
            "songs": int(maps["song"].nunique()),
            "maps": int(len(maps)),
            "players": int(len(players)),
            "plays": int(len(human)),
            "maps_played": int(human["map_id"].nunique()),
            "players_playing": int(human["player_id"].nunique()),
            "chunks": int(n_chunks),
        },
        "files": {
            "maps_csv": Path(paths.maps_csv).name,
            "players_csv": Path(paths.players_csv).name,
            "human_csv": Path(paths.human_csv).name,
            "plays_chunk_pattern": "chunk-{k:05d}.npz",
            "maps_per_chunk": cfg.maps_per_chunk,
        },
    }


def _plays_by_map(plays: pd.DataFrame, maps: pd.DataFrame, players: pd.DataFrame) -> dict[int, np.ndarray]:
    """Map index → the sorted indices of the players who play it (maps nobody plays are absent)."""
    map_idx = pd.Series(np.arange(len(maps)), index=maps["map_id"])[plays["map_id"]].to_numpy()
    pl_idx = pd.Series(np.arange(len(players)), index=players["player_id"])[plays["player_id"]].to_numpy()
    by_map: dict[int, np.ndarray] = {}
    order = np.lexsort((pl_idx, map_idx))
    mi_sorted, pi_sorted = map_idx[order], pl_idx[order]
    bounds = np.flatnonzero(np.diff(mi_sorted)) + 1
    for grp_m, grp_p in zip(np.split(mi_sorted, bounds), np.split(pi_sorted, bounds)):
        if len(grp_m):
            by_map[int(grp_m[0])] = grp_p.astype(np.int64)
    return by_map


def _remove_leftovers(paths: WorldPaths) -> None:
    """Delete temporary files and folders a killed build left behind."""
    for folder in (paths.maps_dir, paths.plays_dir):
        remove_leftovers(folder)


def assemble_scores(plays_dir: Path, n_chunks: int, maps: pd.DataFrame, players: pd.DataFrame) -> pd.DataFrame:
    """human.csv rows (player_id, map_id, score, source) from every chunk, in chunk order."""
    parts = []
    for k in range(n_chunks):
        ch = read_chunk(chunk_path(plays_dir, k))
        parts.append(
            pd.DataFrame(
                {
                    "player_id": players["player_id"].to_numpy()[ch["player_index"]],
                    "map_id": maps["map_id"].to_numpy()[ch["map_index"]],
                    "score": ch["score"],
                    "source": "human",
                    "n_good": ch["n_good"],
                    "n_bad": ch["n_bad"],
                    "n_miss": ch["n_miss"],
                    "bomb_hits": ch["bomb_hits"],
                    "wall_hits": ch["wall_hits"],
                    "game_score": ch["game_score"],
                }
            )
        )
    return (
        pd.concat(parts, ignore_index=True)
        if parts
        else pd.DataFrame(columns=["player_id", "map_id", "score", "source"])
    )
