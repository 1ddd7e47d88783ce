"""Data-parallel training across processes launched by ``torchrun``: who this process is, and the few
collectives training needs (gradient all-reduce comes from DDP itself).

Gloo on CPU, NCCL on CUDA. Rank 0 decides (the schedule's end under a time budget, when to checkpoint,
when to stop) and broadcasts its decision, so every rank takes the same number of steps and the run
behaves as one process would: one wall clock, one checkpoint writer.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch

from generator.errors import ModelError

TORCHRUN_ENV = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


@dataclass(frozen=True)
class Dist:
    """This process's place in a data-parallel run (``world == 1``: a plain single process)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def active(self) -> bool:
        return self.world > 1

    @property
    def is_writer(self) -> bool:
        """Rank 0 writes checkpoints, curves and validation; the others only train."""
        return self.rank == 0

    def device(self, requested: str) -> str:
        """CUDA runs put one rank on each local GPU; CPU ranks share the host."""
        return f"cuda:{self.local_rank}" if requested.startswith("cuda") else requested

    def barrier(self) -> None:
        if self.active:
            torch.distributed.barrier()

    def mean(self, values: list[float]) -> list[float]:
        """The mean over ranks of each value (the loss of the global batch, for the curve)."""
        if not self.active:
            return values
        t = torch.tensor(values, dtype=torch.float64, device=self._comm_device())
        torch.distributed.all_reduce(t)
        return (t / self.world).tolist()

    def from_rank0(self, values: list[int]) -> list[int]:
        """Rank 0's ``values`` on every rank (its decisions: schedule end, checkpoint now, stop)."""
        if not self.active:
            return values
        t = torch.tensor(values, dtype=torch.int64, device=self._comm_device())
        torch.distributed.broadcast(t, src=0)
        return [int(v) for v in t.tolist()]

    def agree(self, value: float) -> bool:
        """Whether every rank holds the same ``value`` (e.g. a weight checksum: DDP keeps ranks in step)."""
        if not self.active:
            return True
        t = torch.tensor([value, -value], dtype=torch.float64, device=self._comm_device())
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
        return float(t[0]) == -float(t[1])

    def _comm_device(self) -> torch.device:
        nccl = torch.distributed.get_backend() == "nccl"
        return torch.device(f"cuda:{self.local_rank}") if nccl else torch.device("cpu")


def init_distributed(device: str) -> Dist:
    """Join the process group ``torchrun`` set up (env:// rendezvous); an error when not under torchrun."""
    missing = [k for k in TORCHRUN_ENV if k not in os.environ]
    if missing:
        raise ModelError(
            f"--distributed needs the environment torchrun sets ({', '.join(missing)} missing)",
            field="--distributed",
            hint="launch with: torchrun --nproc-per-node N $(which psp) train-generator ... --distributed",
        )
    dist = Dist(int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]), int(os.environ["LOCAL_RANK"]))
    if not torch.distributed.is_initialized():
        if device.startswith("cuda"):
            torch.cuda.set_device(dist.local_rank)
        torch.distributed.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo")
    return dist


def shutdown(dist: Dist) -> None:
    if dist.active and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
