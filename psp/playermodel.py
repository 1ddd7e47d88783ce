"""Training the Robo-Saber player model on a workspace: the split, the cache, the run, the validation; and
loading it (:func:`load_player_model`, :func:`load_generator`) for the rollouts of psp.sources.k and of the
commands that play new maps.

The model learns only from the ``main`` rows of the paper split that ``psp fit`` evaluates on (the split in
``WS/splits/paper/``; made with ``psp fit``'s defaults when absent), so no held-out player's held-out pair
and no N or R map is ever trained on. Held-out players' exemplars come from their plays on maps that are
neither held out nor dropped. The checkpoint records the split's fingerprint; a model is never reused with
another split or world.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, replace

from generator.errors import ModelError, TableError, WorkspaceError
from generator.ingest.store import STORE_KIND, ReplayPlays
from generator.io import file_digest, stored_json, write_json_atomic
from generator.model.cache import build_cache, cache_identity, load_cache, play_roles, save_cache
from generator.model.config import preset
from generator.model.distributed import Dist, init_distributed, shutdown
from generator.model.plays import WorldPlays
from generator.model.sampler import ItemSampler
from generator.model.train import load_model, train
from generator.model.validate import validate
from generator.rollout.grid import JobMaker
from generator.world import WorldReader
from generator.world.builder import WORLD_VERSION
from psp.donor import ModelHome
from psp.errors import TooFewToSplit
from psp.splits import Split, paper_split, read_split, split_fingerprint, write_split
from psp.tables import load_scores
from psp.workspace import Workspace

DEFAULT_MINUTES = {"micro": 1.0, "cpu": 20.0, "paper": 600.0}


@dataclass(frozen=True)
class TrainRequest:
    preset: str = "cpu"
    minutes: float | None = None  # training budget; None with steps None → DEFAULT_MINUTES[preset]
    steps: int | None = None
    seed: int = 0
    device: str = "cpu"
    workers: int = 1  # processes for the one-off cache build
    restart: bool = False  # discard an existing checkpoint and start over
    checkpoint_seconds: float | None = None
    batch: int | None = None
    distributed: bool = False  # one rank of a torchrun data-parallel run (generator/model/distributed.py)
    skill_weight: float | None = None  # the style tokens' skill target (ModelConfig.skill_weight); None: the preset's


def workspace_split(ws: Workspace):
    """The paper split of ``ws`` (read from WS/splits/paper, or made with `psp fit`'s defaults and written);
    an unwritten :func:`all_plays_split` when the table is too small for one."""
    d = ws.splits_dir / "paper"
    if (d / "split.json").exists():
        try:
            split = read_split(d)
        except (OSError, ValueError, KeyError) as exc:
            raise WorkspaceError(
                f"unreadable split ({exc})",
                file=d / "split.json",
                hint="delete WS/splits/paper and rerun (it is remade with the defaults)",
            ) from None
        if split.name != "paper" or split.main is None:
            raise WorkspaceError(
                f"split is {split.name!r} without main rows, not the paper split", file=d / "split.json", field="name"
            )
        return split, False
    human = load_scores(
        ws.require(ws.human_csv, "human score table", hint="build the world first: psp world --out WS")
    ).human
    try:
        split = paper_split(human, seed=0)
    except TooFewToSplit as exc:
        return all_plays_split(human, reason=str(exc)), False
    write_split(split, d)
    return split, True


def all_plays_split(human, reason: str) -> Split:
    """A workspace too small for the paper split (a few ingested replays) still trains a model: every play is
    a training play, nothing is held out, and no held-out validation is possible. The split is not written to
    WS/splits (``psp fit`` and ``psp generate`` still need a real one); ``reason`` says why it was used."""
    rows = human.frame if hasattr(human, "frame") else human
    rows = rows[["player_id", "map_id", "score"]].sort_values(["player_id", "map_id"]).reset_index(drop=True)
    return Split("all-plays", train=rows, test=rows.iloc[:0], seed=0, params={"reason": reason}, main=rows)


def open_source(ws: Workspace):
    """The workspace's plays as a PlaySource and the reader of its maps and players (``.beatmap``, ``.players``):
    the synthetic world, or psp ingest's play store when the manifest's kind is psp-replays."""
    if not ws.root.is_dir():
        raise WorkspaceError("workspace folder not found", file=ws.root, hint="build one with `psp world --out WS`")
    if ws.read_manifest().get("kind") == STORE_KIND:  # made by psp ingest: real replays
        plays = ReplayPlays(ws.replay_index, ws.replay_plays_dir, ws.replay_maps_dir, ws.maps_csv, ws.players_csv)
        return plays, plays
    reader = WorldReader.open(ws.world_paths())
    if not list(ws.plays_dir.glob("chunk-*.npz")):
        raise WorkspaceError(
            "the workspace holds no plays", file=ws.plays_dir, hint="build the world: psp world --out WS"
        )
    return WorldPlays(reader, WORLD_VERSION), reader


def load_or_build_cache(ws: Workspace, source, split, identity: dict, stride: int, workers: int, progress: bool):
    path = ws.generator_paths().cache
    if path.exists():
        cache = load_cache(path)
        if cache.identity == cache_identity(identity, stride):
            return cache, False
    roles = play_roles(source.plays(), split.main, split.holdout_players, split.holdout_maps, split.dropped_maps)
    cache = build_cache(source, roles, identity, stride=stride, workers=workers, progress=progress)
    save_cache(cache, path)
    return cache, True


def train_player_model(ws: Workspace, req: TrainRequest, progress: bool = True) -> dict:
    """Train (or continue) the player model of ``ws`` and validate it; returns the run's summary."""
    import torch

    asked = (("checkpoint_seconds", req.checkpoint_seconds), ("batch", req.batch), ("skill_weight", req.skill_weight))
    overrides = {k: v for k, v in asked if v is not None}
    mcfg, tcfg = preset(req.preset, **overrides)
    if req.device.startswith("cuda") and not torch.cuda.is_available():
        raise ModelError("--device cuda, but no CUDA device is available", field="--device")
    t_start = time.perf_counter()
    dist = init_distributed(req.device) if req.distributed else Dist()
    device = dist.device(req.device)
    if not dist.is_writer:
        dist.barrier()  # rank 0 makes the split and the cache (and restarts) first; the others read them
    source, reader = open_source(ws)
    split, made = workspace_split(ws)
    identity = {**source.identity(), "split": split_fingerprint(split)}
    paths = ws.generator_paths()
    if req.restart and dist.is_writer:
        for p in (paths.checkpoint, paths.curve, paths.validation):
            p.unlink(missing_ok=True)
    cache, built = load_or_build_cache(ws, source, split, identity, mcfg.stride, req.workers, progress)
    if dist.is_writer:
        dist.barrier()
    t_cache = time.perf_counter() - t_start
    minutes = req.minutes if (req.minutes is not None or req.steps is not None) else DEFAULT_MINUTES[req.preset]
    t0 = time.perf_counter()
    trainer = train(
        cache,
        identity,
        mcfg,
        tcfg,
        paths,
        seed=req.seed,
        minutes=minutes,
        steps=req.steps,
        device=device,
        progress=progress and dist.is_writer,
        dist=dist,
    )
    t_train = time.perf_counter() - t0
    shutdown(dist)
    if dist.active and dist.is_writer and not device.startswith("cuda"):
        torch.set_num_threads(os.cpu_count() or 1)  # the other ranks are done: rank 0 validates on every core
    t0 = time.perf_counter()
    run = {
        "step": trainer.step,
        "samples": trainer.samples,
        "train_seconds": round(trainer.elapsed, 1),
        "preset": mcfg.preset,
        "seed": req.seed,
        "identity": identity,
        "ranks": dist.world,
        "checkpoint": file_digest(paths.checkpoint) if dist.is_writer else None,
    }
    # the validation already written for this very run (same checkpoint bytes, steps, seed, split and world): a
    # finished training rerun (psp demo resumed) then costs no second one, which is deterministic for those inputs
    val = stored_json(paths.validation, "run", run) if dist.is_writer else None
    reused = val is not None
    if not reused:
        val = {**_validation(trainer, cache, split, mcfg, tcfg, req.seed, reader, device, dist), "run": run}
        if dist.is_writer:
            write_json_atomic(paths.validation, val)
    t_val = time.perf_counter() - t0
    res = _summary(made, built, cache, trainer, (t_start, t_cache, t_train, t_val), val, paths)
    return {**res, "validation_reused": reused}


def train_local_ranks(ws: Workspace, req: TrainRequest, processes: int, progress: bool = True) -> dict:
    """Train as ``processes`` data-parallel ranks on this machine (torch's elastic launcher; Gloo on CPU), each
    drawing ``batch / processes`` items a step on ``cores / processes`` threads; returns rank 0's summary.

    Small CPU kernels spread badly over threads: on 2 idle cores two one-thread ranks train 1.36x the samples
    per second of one two-thread process (benchmarks/RESULTS.md, area ``model``). The ranks draw other items
    than one process, so the weights differ from a one-process run's; a given rank count repeats its own."""
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    if processes < 2:
        raise ModelError(f"train_local_ranks launches 2 or more ranks, got {processes}", field="--processes")
    if req.distributed:
        raise ModelError("--processes launches its own ranks; it cannot run under torchrun", field="--processes")
    # one node, a free local port, no restarts (a failed rank's error is the run's), ranks spawned afresh
    config = LaunchConfig(
        min_nodes=1,
        max_nodes=1,
        nproc_per_node=processes,
        run_id=f"psp-train-{os.getpid()}",
        rdzv_backend="c10d",
        rdzv_endpoint="localhost:0",
        max_restarts=0,
        start_method="spawn",
        monitor_interval=0.2,
    )
    threads = max(1, (os.cpu_count() or 1) // processes)
    logs = [logging.getLogger(name) for name in ("torch.distributed.elastic", "torch.multiprocessing")]
    levels = [log.level for log in logs]
    for log in logs:  # a rank's error is reported once, below, not as the launcher's traceback
        log.setLevel(logging.CRITICAL)
    try:
        out = elastic_launch(config, _rank_main)(str(ws.root), replace(req, distributed=True), threads, progress)
    except ChildFailedError as exc:
        rank, failure = exc.get_first_failure()
        why = failure.message.get("message") if isinstance(failure.message, dict) else failure.message
        raise ModelError(f"training rank {rank} of {processes} failed: {why}") from None
    finally:
        for log, level in zip(logs, levels):
            log.setLevel(level)
    return out[0]


def _rank_main(root: str, req: TrainRequest, threads: int, progress: bool) -> dict:
    """One rank of :func:`train_local_ranks` (a spawned process; the launcher set its rank's environment)."""
    import torch
    from torch.distributed.elastic.multiprocessing.errors import record

    torch.set_num_threads(threads)
    return record(train_player_model)(Workspace.at(root), req, progress)


def _validation(trainer, cache, split, mcfg, tcfg, seed: int, reader, device, dist: Dist) -> dict:
    """Validate the trained model's EMA weights on the held-out plays (rank 0 only; skipped with the reason when
    the split holds nothing out)."""
    if not dist.is_writer:
        return {"skipped": f"rank {dist.rank} of {dist.world}: rank 0 validates and writes"}
    if split.name == "all-plays":
        return {"skipped": f"no held-out validation: {split.params['reason']}; trained on all {len(split.main)} plays"}
    train_items = ItemSampler(cache, mcfg, "train", "train") if dist.active else trainer.sampler  # all players
    return validate(
        trainer.ema,
        ItemSampler(cache, mcfg, "val", "ref"),
        train_items,
        mcfg,
        tcfg,
        seed,
        traits=reader.players,
        device=device,
    )


def _summary(made: bool, built: bool, cache, trainer, times: tuple, val: dict, paths) -> dict:
    """The run's summary: what was made, the steps, the seconds per phase and the outputs."""
    t_start, t_cache, t_train, t_val = times
    return {
        "split_made": made,
        "cache_built": built,
        "cache_plays": int(cache.n_plays),
        "steps": trainer.step,
        "samples": trainer.samples,
        "seconds": {
            "cache": round(t_cache, 1),
            "train": round(t_train, 1),
            "validate": round(t_val, 1),
            "total": round(time.perf_counter() - t_start, 1),
        },
        "validation": val,
        "outputs": {k: str(getattr(paths, k)) for k in ("checkpoint", "config", "curve", "validation")},
    }


def summary_lines(res: dict) -> list[str]:
    """A short human-readable summary of ``train_player_model``'s result."""
    v = res["validation"]
    s = res["seconds"]
    done = "reused: its checkpoint is unchanged" if res.get("validation_reused") else f"{s['validate']} s"
    head = (
        f"trained {res['steps']} steps, {res['samples']} samples in {s['train']} s "
        f"(cache {s['cache']} s, validation {done}, total {s['total']} s)"
    )
    if "skipped" in v:
        return [head, v["skipped"]]
    n = v["candidates"]
    lines = [
        head,
        f"validation on {v['items']} held-out chunks of {v['players']} held-out players (position error, cm):",
        f"  VAE reconstruction {v['vae_reconstruction']['pos_cm']:.2f}",
        f"  hold last keyframe {v['baselines']['hold_last']['pos_cm']:.2f}   "
        f"mean motion given history {v['baselines']['mean_motion']['pos_cm']:.2f}",
    ]
    for name, m in v["sampled"].items():
        lines.append(
            f"  {name:<12} best of {n} {m[f'best_of_{n}']['pos_cm']:.2f}"
            f"   mean {m['mean_over_candidates']['pos_cm']:.2f}"
            f"   candidate average {m['candidate_average']['pos_cm']:.2f}   code NLL {m['code_nll']:.4f}"
        )
    for name, t in v["tests"].items():
        lines.append(f"  {name:<36} mean diff {t['mean_diff']:+.4f}  p = {t['p_value']:.2g}")
    probe = v.get("style_probe", {})
    for key, label in (
        ("r2", "style tokens"),
        ("r2_untrained", "untrained net"),
        ("r2_motion_statistics", "motion stats"),
    ):
        if probe.get(key):
            lines.append(f"  probe R² ({label}): " + ", ".join(f"{k} {x:.2f}" for k, x in probe[key].items()))
    return lines


def grid_split(ws: Workspace):
    """The paper split the grid is made of; it must exist (it is what the model was trained against)."""
    d = ws.splits_dir / "paper"
    if not (d / "split.json").exists():
        raise WorkspaceError(
            "no paper split: the grid's pairs (N, R) are not defined",
            file=d / "split.json",
            hint="run `psp fit --workspace WS` (or `psp train-generator`) first",
        )
    try:
        split = read_split(d)
    except (OSError, ValueError, KeyError, TableError) as exc:
        raise WorkspaceError(f"unreadable split ({exc})", file=d / "split.json") from None
    if split.name != "paper" or split.main is None:
        raise WorkspaceError(
            f"split is {split.name!r} without main rows, not the paper split", file=d / "split.json", field="name"
        )
    return split


def load_player_model(ws: Workspace, split, preset: str | None = None, device: str = "cpu"):
    """(model, checkpoint state, cache, reader) of ``ws``'s trained player model, its checkpoint checked
    against the workspace's plays and ``split`` (and ``preset``, when given)."""
    ck = ws.generator_paths().checkpoint
    if not ck.exists():
        raise ModelError("no trained player model", file=ck, hint="train one: psp train-generator --workspace WS")
    source, reader = open_source(ws)
    identity = {**source.identity(), "split": split_fingerprint(split)}
    model, state = load_model(ck, identity=identity, preset=preset, device=device)
    cache, _ = load_or_build_cache(ws, source, split, identity, model.cfg.stride, 1, False)
    return model, state, cache, reader


def load_generator(ws: Workspace, home: ModelHome | None = None, preset: str | None = None, device: str = "cpu"):
    """(split, model, cache, reader, checkpoint digest) of the player model that plays ``ws`` — its own, checked
    against its world and paper split, or a donor's (``home``: psp.donor.model_home), checked against the donor's
    own — for rollouts outside the grid (psp.coldstart, psp.playtest)."""
    src = (home or ModelHome(ws)).ws
    split = grid_split(src)
    model, _, cache, reader = load_player_model(src, split, preset, device)
    return split, model, cache, reader, file_digest(src.generator_paths().checkpoint)


def job_maker(cache, model, reader):
    """The JobMaker of a workspace's cache and model, with maps and player heights from its reader."""
    heights = dict(zip(reader.players["player_id"].astype(str), reader.players["height"].astype(float)))
    return JobMaker(cache, model, reader.beatmap, heights)
