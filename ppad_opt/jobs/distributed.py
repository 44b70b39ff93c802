"""The torch.distributed group of a `torchrun` launch, for jobs that shard their work by rank
and gather the results (`ppad eval`, `ppad closedloop`): a gloo group for object gathers."""

from __future__ import annotations

import os
from typing import Any, TypeVar

__all__ = ["TorchrunGroup", "launched_distributed"]

T = TypeVar("T")


def launched_distributed() -> bool:
    """True under torchrun with more than one process (WORLD_SIZE > 1)."""
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


class TorchrunGroup:
    """rank / world_size of this process; `gather` concatenates every rank's list in rank
    order (on every rank)."""

    def __init__(self) -> None:
        import torch.distributed as dist

        self.dist = dist
        self.created = not dist.is_initialized()
        if self.created:
            dist.init_process_group("gloo")
        self.group = None if dist.get_backend() == "gloo" else dist.new_group(backend="gloo")
        self.rank = dist.get_rank()
        self.world_size = dist.get_world_size()

    def gather(self, local: list[T]) -> list[T]:
        parts: list[Any] = [None] * self.world_size
        self.dist.all_gather_object(parts, local, group=self.group)
        return [item for part in parts for item in part]

    def barrier(self) -> None:
        self.dist.barrier(group=self.group)

    def close(self) -> None:
        if self.created:
            self.dist.destroy_process_group()
