"""Data-parallel training across processes (``torchrun``): which rank a process is, and the
few collectives a run needs.

``torchrun --nproc-per-node K -m uplift train ...`` starts K processes with ``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK`` and a rendezvous in the environment; ``Ranks.from_env``
joins them (gloo on the CPU, nccl on CUDA: the one place the backend is chosen). A run
started without torchrun gets ``SINGLE``, whose collectives return their input, so the
training loop has one code path.

What a rank does (``uplift.train``): it loads its share of every step's windows (a
contiguous ``1 / K`` of the stream positions, each window followed by its in-batch
mirror on the same rank: ``uplift.data.WindowStream``), DistributedDataParallel averages
the gradients, so every rank takes the same optimiser step and keeps the same weights
and EMA. The step's loss and the stop request (Ctrl-C, ``on_step``) are reduced every
step, so all ranks stop after the same step. Validation windows are scored a share per
rank and gathered in their order. Rank 0 alone writes files and prints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from mocap_pipeline.errors import ConfigError


@dataclass(frozen=True)
class Ranks:
    """The processes of a run: this one is `rank` of `world` (0 of 1 without torchrun);
    `local_rank` is its index on its machine (its GPU)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        """Whether this process writes files and prints (rank 0)."""
        return self.rank == 0

    @property
    def parallel(self) -> bool:
        return self.world > 1

    @classmethod
    def from_env(cls, device: str = "auto") -> Ranks:
        """The ranks torchrun describes in the environment, the process group joined (gloo
        for the CPU, nccl for CUDA, by where `device` resolves); ``SINGLE`` without one.

        Parameters
        ----------
        device : str, the recipe's ``device`` (auto, cpu, cuda, cuda:N)
        """
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return SINGLE
        ranks = cls(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))
        if not dist.is_initialized():
            cuda = ranks.device(device).type == "cuda"
            dist.init_process_group("nccl" if cuda else "gloo")
        return ranks

    def device(self, name: str) -> torch.device:
        """The device of this rank (data-parallel runs) for the recipe's ``device``
        `name`: the CPU, or on CUDA the GPU of its local rank (``cuda:LOCAL_RANK``)."""
        if name == "cpu" or (name == "auto" and not torch.cuda.is_available()):
            return torch.device("cpu")
        if name not in ("auto", "cuda"):
            raise ConfigError(f"device {name!r}: under torchrun each rank takes the GPU of "
                              "its LOCAL_RANK; use --device cuda (or auto)")
        if self.local_rank >= torch.cuda.device_count():
            raise ConfigError(f"rank {self.rank}: LOCAL_RANK {self.local_rank}, but only "
                              f"{torch.cuda.device_count()} GPU(s) are visible; start at "
                              "most that many processes per node")
        return torch.device(f"cuda:{self.local_rank}")

    def check_share(self, windows_per_step: int) -> None:
        """ConfigError when the windows a step loads do not divide among the ranks."""
        if windows_per_step % self.world:
            raise ConfigError(f"batch_size: a step loads {windows_per_step} windows, which do "
                              f"not divide among {self.world} ranks; choose a batch_size "
                              f"whose windows per step are a multiple of {self.world}")

    def wrap(self, model: torch.nn.Module, device: torch.device) -> torch.nn.Module:
        """`model` as the steps run it: itself, or DistributedDataParallel over it (its
        state dict keeps the unwrapped model's keys: checkpoints save `model`)."""
        if not self.parallel:
            return model
        ids = [device.index] if device.type == "cuda" else None
        return torch.nn.parallel.DistributedDataParallel(model, device_ids=ids)

    def step_end(self, loss: torch.Tensor, stop: bool) -> tuple[float, bool]:
        """(the step's loss averaged over ranks, whether any rank asked to stop): one
        all-reduce, so every rank stops after the same step."""
        if not self.parallel:
            return float(loss), stop
        both = torch.stack([loss.detach().float().reshape(()),
                            torch.tensor(float(stop), device=loss.device)])
        dist.all_reduce(both)
        return float(both[0]) / self.world, bool(both[1] > 0)

    def gather(self, value: Any) -> list[Any]:
        """`value` of every rank, in rank order (a picklable object)."""
        if not self.parallel:
            return [value]
        out: list[Any] = [None] * self.world
        dist.all_gather_object(out, value)
        return out

    def rows(self, n: int) -> np.ndarray:
        """(≈ n / world,) int64: the rows of `n` this rank scores (every world-th)."""
        return np.arange(self.rank, n, self.world, dtype=np.int64)

    def join_rows(self, part: np.ndarray, n: int) -> np.ndarray:
        """The (n, ...) array whose rows ``rows(n)`` of each rank are that rank's `part`,
        on every rank (rank r's rows are r, r + world, ...)."""
        parts = self.gather(np.asarray(part))
        if not self.parallel:
            return parts[0]
        out = np.empty((n, *parts[0].shape[1:]), dtype=parts[0].dtype)
        for r, p in enumerate(parts):
            out[r::self.world] = p
        return out

    def close(self) -> None:
        """Leave the process group (torchrun's processes end after it)."""
        if self.parallel and dist.is_initialized():
            dist.destroy_process_group()


#: a run in one process
SINGLE = Ranks()
