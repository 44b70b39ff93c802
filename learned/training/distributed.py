"""torchrun / torch.distributed plumbing: the process group, reductions, and a resumable sampler.

`torchrun --nproc_per_node N -m learned.training.train --config ...` sets RANK, WORLD_SIZE and
LOCAL_RANK; `DistContext.from_env` opens the process group (nccl on CUDA, gloo on CPU) unless
one is already open (then it is reused and left open). Without those variables everything is a
one-process no-op.
"""

from __future__ import annotations

import datetime
import logging
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
from torch.utils.data import Dataset, DistributedSampler, Sampler

__all__ = [
    "DistContext",
    "ResumableDistributedSampler",
    "ShardSampler",
    "resolve_device",
]

log = logging.getLogger(__name__)


def resolve_device(name: str, local_rank: int) -> torch.device:
    """`auto` -> cuda:LOCAL_RANK when CUDA is available, else cpu; `cuda` without CUDA raises."""
    if name == "cpu" or (name == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise RuntimeError("device 'cuda' was asked for but torch.cuda.is_available() is False")
    return torch.device("cuda", local_rank % torch.cuda.device_count())


@dataclass
class DistContext:
    """rank / world_size / local_rank of this process; `owns_group`: we opened the group."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    owns_group: bool = False

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_env(cls, backend: str, device: torch.device) -> DistContext:
        """Join the torchrun process group (`backend` auto: nccl on CUDA, gloo on CPU)."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if dist.is_available() and dist.is_initialized():
            return cls(dist.get_rank(), dist.get_world_size(), _local_rank(), owns_group=False)
        if world <= 1:
            return cls()
        if backend == "auto":
            backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group(backend=backend, timeout=datetime.timedelta(minutes=30))
        ctx = cls(dist.get_rank(), dist.get_world_size(), _local_rank(), owns_group=True)
        log.info("process group %s: rank %d of %d", backend, ctx.rank, ctx.world_size)
        return ctx

    def close(self) -> None:
        """Destroy the process group if this context opened it."""
        if self.owns_group and dist.is_initialized():
            dist.destroy_process_group()

    def barrier(self) -> None:
        if self.enabled:
            dist.barrier()

    def sum(self, values: torch.Tensor) -> torch.Tensor:
        """Element-wise sum over processes (a copy; float64 on the caller's device)."""
        out = values.detach().to(torch.float64).clone()
        if self.enabled:
            if dist.get_backend() == "nccl":
                out = out.cuda()
            dist.all_reduce(out)
        return out.to(values.device)

    def mean(self, values: torch.Tensor) -> torch.Tensor:
        return self.sum(values) / self.world_size

    def gather_objects(self, obj: Any) -> list[Any]:
        """Every process's `obj` (picklable), in rank order, on every process."""
        if not self.enabled:
            return [obj]
        out: list[Any] = [None] * self.world_size
        dist.all_gather_object(out, obj)
        return out

    def broadcast_object(self, obj: Any) -> Any:
        """Rank 0's `obj` on every process."""
        if not self.enabled:
            return obj
        box = [obj]
        dist.broadcast_object_list(box, src=0)
        return box[0]


def _local_rank() -> int:
    return int(os.environ.get("LOCAL_RANK", "0"))


class ResumableDistributedSampler(DistributedSampler[Any]):
    """`DistributedSampler` (same order for the same seed and epoch) that can start mid-epoch.

    `set_position(epoch, skip)` selects the epoch's permutation and drops the first `skip`
    indices of this process's share, so a resumed run sees exactly the batches an
    uninterrupted run would have seen next.
    """

    def __init__(
        self,
        dataset: Dataset[Any],
        num_replicas: int,
        rank: int,
        shuffle: bool = True,
        seed: int = 0,
    ) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed)
        self.skip = 0

    def set_position(self, epoch: int, skip: int) -> None:
        self.set_epoch(epoch)
        self.skip = int(skip)

    def __iter__(self) -> Iterator[int]:
        return iter(list(super().__iter__())[self.skip :])

    def __len__(self) -> int:
        return max(self.num_samples - self.skip, 0)


class ShardSampler(Sampler[int]):
    """Indices rank, rank + world, ... of `range(n)`: a partition without padding (evaluation
    sums over processes and divides by the true count, so nothing is counted twice)."""

    def __init__(self, n: int, world_size: int, rank: int) -> None:
        self.indices: Sequence[int] = range(rank, n, world_size)

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)
