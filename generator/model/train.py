"""Training the player model: AdamW with warm-up and cosine decay, per-network clipping, EMA weights,
a wall-clock budget, atomic checkpoints and exact resumption.

Determinism: the model is initialised under ``torch.manual_seed(seed)``; the items of step ``k`` come from
``default_rng([seed, 7, k])`` and its Gumbel noise from a torch generator seeded with (seed, k), so a run that
is killed and resumed from its last checkpoint replays the same steps and ends with the same weights (on CPU;
CUDA kernels may differ in the last bits). With a time budget the schedule's end is estimated from the speed
so far (first after 20 steps, then every 50) and stored in the checkpoint; such runs are not bit-reproducible,
since their length depends on the machine's speed — use ``steps`` for that.

Data-parallel (``dist`` from ``torchrun``): each rank draws ``batch / world`` items of its own players
(streams keyed by its rank as well), DDP averages the gradients, so every rank holds the same weights, EMA
and optimiser state; rank 0 decides the schedule and stopping and writes the checkpoints; all ranks resume
from it. The curve logs the loss averaged over ranks (the global batch's).
"""

from __future__ import annotations

import copy
import csv
import io
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from generator.errors import ModelError
from generator.io import write_bytes_atomic, write_json_atomic

from .cache import PlayCache
from .ccm import PlayerModel
from .checkpoint import check_compatible, load_checkpoint, save_checkpoint
from .config import ModelConfig, TrainConfig
from .distributed import Dist
from .sampler import ItemSampler

LOSS_KEYS = ("loss", "mse", "jsd", "style", "skill")  # logged per step and in the curve's windows
CURVE_FIELDS = ("step", "samples", "seconds", "lr", *LOSS_KEYS, "samples_per_s")
CALIBRATION_STEPS = 20


@dataclass(frozen=True)
class TrainPaths:
    """Where a training run writes (the CLI fills this from psp.workspace; the library never guesses)."""

    checkpoint: Path
    config: Path
    curve: Path
    validation: Path
    cache: Path


def lr_at(step: int, total: int, cfg: TrainConfig) -> float:
    """Linear warm-up to ``cfg.lr``, then cosine decay to ``cfg.lr × min_lr_ratio`` at ``total``."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    frac = min(1.0, (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps))
    return cfg.lr * (cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * frac)))


def step_keys(seed: int, stream: int, step: int, dist: Dist) -> list[int]:
    """The random-stream key of a step: (seed, stream, step), plus the rank when several ranks train."""
    return [int(seed), stream, int(step)] + ([dist.rank] if dist.active else [])


def step_generator(seed: int, step: int, device, dist: Dist = Dist()) -> torch.Generator:
    g = torch.Generator(device=device)
    g.manual_seed(int(np.random.SeedSequence(step_keys(seed, 8, step, dist)).generate_state(1)[0]))
    return g


class Trainer:
    """One training run's state: model, EMA copy, optimiser, step counters and curve."""

    def __init__(
        self, cache: PlayCache, mcfg: ModelConfig, tcfg: TrainConfig, seed: int, device="cpu", dist: Dist = Dist()
    ):
        if tcfg.batch % dist.world:
            raise ModelError(f"the batch ({tcfg.batch}) must divide evenly over {dist.world} ranks", field="batch")
        self.cache, self.mcfg, self.tcfg, self.seed, self.dist = cache, mcfg, tcfg, int(seed), dist
        self.device = torch.device(device)
        torch.manual_seed(self.seed)
        self.model = PlayerModel(mcfg)
        self.model.set_normalisation(
            torch.as_tensor(cache.mean, dtype=torch.float32), torch.as_tensor(cache.std, dtype=torch.float32)
        )
        self.model.to(self.device)
        self.ema = copy.deepcopy(self.model).eval()
        for p in self.ema.parameters():
            p.requires_grad_(False)
        # foreach: the same per-tensor arithmetic as the default loop on CPU (bit for bit), in fewer calls
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay, foreach=True)
        self.sampler = ItemSampler(cache, mcfg, "train", "train", shard=(dist.rank, dist.world))
        self.forward = self.model
        if dist.active:  # same initial weights on every rank (seeded above; DDP also broadcasts rank 0's)
            from torch.nn.parallel import DistributedDataParallel

            ids = [self.device.index] if self.device.type == "cuda" else None
            # some networks get no gradient in a step (e.g. the style encoder when no item has exemplars)
            self.forward = DistributedDataParallel(self.model, device_ids=ids, find_unused_parameters=True)
        self.step = 0
        self.samples = 0
        self.elapsed = 0.0
        self.total_steps: int | None = None
        self.curve: list[dict] = []

    # --- one step ---------------------------------------------------------------------------------------
    def train_step(self) -> dict:
        rng = np.random.default_rng(step_keys(self.seed, 7, self.step, self.dist))
        batch = self.sampler.sample(rng, self.tcfg.batch // self.dist.world).to(self.device)
        lr = lr_at(self.step, self.total_steps or self.step + 1, self.tcfg)
        for g in self.opt.param_groups:
            g["lr"] = lr
        self.model.train()
        _, losses = self.forward(batch, generator=step_generator(self.seed, self.step, self.device, self.dist))
        self.opt.zero_grad(set_to_none=True)
        losses["objective"].backward()
        for params in self.model.networks().values():
            torch.nn.utils.clip_grad_norm_(params, self.tcfg.grad_clip)
        self.opt.step()
        n = batch.size * self.dist.world  # the global batch: EMA decays as in one process
        self._update_ema(n)
        self.step += 1
        self.samples += n
        return {"lr": lr, **dict(zip(LOSS_KEYS, self.dist.mean([float(losses[k].detach()) for k in LOSS_KEYS])))}

    @torch.no_grad()
    def _update_ema(self, n: int) -> None:
        decay = 0.5 ** (n / self.tcfg.ema_half_life)
        ema, live = list(self.ema.parameters()), [p.detach() for p in self.model.parameters()]
        torch._foreach_mul_(ema, decay)  # per tensor: ema·decay + live·(1 − decay), as mul_/add_
        torch._foreach_add_(ema, live, alpha=1 - decay)
        for be, bm in zip(self.ema.buffers(), self.model.buffers()):
            be.copy_(bm)

    # --- state ------------------------------------------------------------------------------------------
    def state(self, identity: dict) -> dict:
        return {
            "identity": identity,
            "model_config": self.mcfg.to_dict(),
            "train_config": self.tcfg.to_dict(),
            "seed": self.seed,
            "step": self.step,
            "samples": self.samples,
            "elapsed": self.elapsed,
            "total_steps": self.total_steps,
            "curve": self.curve,
            "model": {k: v.cpu() for k, v in self.model.state_dict().items()},
            "ema": {k: v.cpu() for k, v in self.ema.state_dict().items()},
            "optimizer": self.opt.state_dict(),
        }

    def load_state(self, ck: dict) -> None:
        self.model.load_state_dict(ck["model"])
        self.ema.load_state_dict(ck["ema"])
        self.opt.load_state_dict(ck["optimizer"])
        self.step, self.samples, self.elapsed = int(ck["step"]), int(ck["samples"]), float(ck["elapsed"])
        self.total_steps = None if ck["total_steps"] is None else int(ck["total_steps"])
        self.curve = list(ck["curve"])


def write_curve(path: Path, curve: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CURVE_FIELDS, lineterminator="\n")
    w.writeheader()
    for row in curve:
        w.writerow({k: row.get(k, "") for k in CURVE_FIELDS})  # a run resumed from before a field: blank
    write_bytes_atomic(path, buf.getvalue().encode())


def train(
    cache: PlayCache,
    identity: dict,
    mcfg: ModelConfig,
    tcfg: TrainConfig,
    paths: TrainPaths,
    *,
    seed: int = 0,
    minutes: float | None = None,
    steps: int | None = None,
    device: str = "cpu",
    progress: bool = True,
    log_every: int = 10,
    dist: Dist = Dist(),
) -> Trainer:
    """Train (or continue training) into ``paths``; returns the trainer with the final weights.

    Exactly one of ``minutes`` (a wall-clock budget for the training steps) or ``steps`` fixes the run length;
    an existing checkpoint in ``paths`` must match ``identity`` and the configs, and the run continues from it
    (on every rank of a data-parallel run; only rank 0 writes).
    """
    from tqdm.auto import tqdm

    _check_length(minutes, steps)
    tr = Trainer(cache, mcfg, tcfg, seed, device, dist)
    if paths.checkpoint.exists():
        _resume(tr, paths, identity, mcfg, seed)
    resumed_at = tr.step
    if steps is not None:
        tr.total_steps = int(steps) if tr.total_steps is None else tr.total_steps
    budget = None if minutes is None else 60.0 * float(minutes)
    if dist.is_writer:
        write_json_atomic(
            paths.config, {"model": mcfg.to_dict(), "train": tcfg.to_dict(), "seed": int(seed), "identity": identity}
        )
    bar = tqdm(
        total=tr.total_steps, initial=tr.step, desc="train", unit="step", disable=not progress or not dist.is_writer
    )
    last_ck = time.perf_counter()
    window, t_win = [], time.perf_counter()
    while tr.total_steps is None or tr.step < tr.total_steps:
        t0 = time.perf_counter()
        row = tr.train_step()
        tr.elapsed += time.perf_counter() - t0
        window.append(row)
        if budget is not None and tr.step >= CALIBRATION_STEPS and (tr.total_steps is None or tr.step % 50 == 0):
            # the schedule's end follows the measured speed (the machine's speed drifts over minutes)
            per_step = tr.elapsed / tr.step
            tr.total_steps = max(tr.step + 1, int(tr.step + (budget - tr.elapsed) / per_step))
        save_now = time.perf_counter() - last_ck >= tcfg.checkpoint_seconds
        out_of_time = budget is not None and tr.elapsed >= budget
        total, save_now, out_of_time = dist.from_rank0(
            [-1 if tr.total_steps is None else tr.total_steps, save_now, out_of_time]
        )  # rank 0's clock decides
        tr.total_steps = None if total < 0 else total
        bar.total = tr.total_steps
        if tr.step % log_every == 0 or tr.step == tr.total_steps:
            window, t_win = [], _log_window(tr, window, t_win, bar)
        bar.update(1)
        if out_of_time:
            tr.total_steps = tr.step  # the budget ends the run here; the schedule's end moves with it
        if save_now or out_of_time:
            _save(tr, identity, paths)
            last_ck = time.perf_counter()
        if out_of_time:
            break
    bar.close()
    if tr.step != resumed_at or not paths.checkpoint.exists():  # a finished run resumed keeps its bytes
        _save(tr, identity, paths)
    dist.barrier()  # no rank returns before the final checkpoint exists
    return tr


def _check_length(minutes: float | None, steps: int | None) -> None:
    """Exactly one of a positive, finite time budget or a step count >= 1."""
    if (minutes is None) == (steps is None):
        raise ModelError("give exactly one of a time budget (minutes) or a step count", field="minutes")
    if steps is not None and (isinstance(steps, bool) or int(steps) < 1):
        raise ModelError(f"expected steps >= 1, got {steps!r}", field="steps")
    if minutes is not None and not (minutes > 0 and math.isfinite(minutes)):
        raise ModelError(f"expected a positive number of minutes, got {minutes!r}", field="minutes")


def _resume(tr: Trainer, paths: TrainPaths, identity: dict, mcfg: ModelConfig, seed: int) -> None:
    """Load the checkpoint in ``paths`` into ``tr``, refusing one of another identity, config or seed."""
    ck = load_checkpoint(paths.checkpoint)
    check_compatible(ck, paths.checkpoint, identity=identity, preset=mcfg.preset, model_cfg=mcfg)
    if int(ck["seed"]) != int(seed):
        raise ModelError(
            f"checkpoint was trained with seed {ck['seed']}, not {seed}",
            file=paths.checkpoint,
            field="seed",
            hint="use the same --seed to continue, or train into another workspace",
        )
    tr.load_state(ck)


def _log_window(tr: Trainer, window: list[dict], t_win: float, bar) -> float:
    """Append the mean losses and throughput of the steps since the last log to the curve and the progress bar;
    returns the time the next window starts."""
    now = time.perf_counter()
    rate = len(window) * tr.tcfg.batch / max(now - t_win, 1e-9)
    mean = {k: float(np.mean([w[k] for w in window])) for k in LOSS_KEYS}
    tr.curve.append(
        {
            "step": tr.step,
            "samples": tr.samples,
            "seconds": round(tr.elapsed, 3),
            "lr": window[-1]["lr"],
            **mean,
            "samples_per_s": round(rate, 1),
        }
    )
    bar.set_postfix(mse=f"{mean['mse']:.4f}", jsd=f"{mean['jsd']:.3f}", style=f"{mean['style']:.2f}", sps=f"{rate:.0f}")
    return now


def _save(tr: Trainer, identity: dict, paths: TrainPaths) -> None:
    if tr.dist.active:
        with torch.no_grad():
            checksum = float(sum(p.double().sum() for p in tr.model.parameters()))
        if not tr.dist.agree(checksum):
            raise ModelError(
                f"rank {tr.dist.rank}'s weights differ from the other ranks' (checksum "
                f"{checksum!r}): the data-parallel ranks fell out of step",
                field="--distributed",
            )
    if tr.dist.is_writer:
        save_checkpoint(paths.checkpoint, tr.state(identity))
        write_curve(paths.curve, tr.curve)


def load_model(
    path: str | Path, identity: dict | None = None, preset: str | None = None, device="cpu", ema: bool = True
) -> tuple[PlayerModel, dict]:
    """The trained model of a checkpoint (EMA weights by default), checked against ``identity``/``preset``."""
    ck = load_checkpoint(path)
    check_compatible(ck, path, identity=identity, preset=preset)
    model = PlayerModel(ModelConfig.from_dict(ck["model_config"]))
    try:
        model.load_state_dict(ck["ema" if ema else "model"])
    except RuntimeError as exc:
        raise ModelError(
            f"checkpoint weights do not fit the model ({str(exc).splitlines()[0][:200]})", file=path, field="model"
        ) from None
    return model.to(device).eval(), ck
