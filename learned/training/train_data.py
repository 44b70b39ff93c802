"""The data side of training: datasets from the caches of a `TrainConfig`, and the loaders.

The training order depends on (seed, epoch, rank) only: `ResumableDistributedSampler` shuffles
with seed + epoch, and each DataLoader gets its own generator (a DataLoader without one draws
its worker seed from the *global* torch RNG, which would make the model's random stream depend
on how many loaders were created). Dataset randomness, if a dataset ever has any, must be a
function of the sample index and epoch for `--resume` to stay exact with workers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from learned.training.distributed import DistContext, ResumableDistributedSampler, ShardSampler
from learned.training.rng import stream_seed
from learned.training.train_config import TrainConfig
from ppad_opt.data.batch import collate
from ppad_opt.data.cache import open_cache
from ppad_opt.data.dataset import PlanningDataset

__all__ = ["InMemory", "TrainData", "check_model_inputs", "planning_dataset"]


class InMemory(Dataset[dict[str, Any]]):
    """Items of `base` decoded on first read and kept (`DataSection.in_memory`)."""

    def __init__(self, base: PlanningDataset) -> None:
        self.base = base
        self.items: dict[int, dict[str, Any]] = {}

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict[str, Any]:
        if i not in self.items:
            self.items[i] = self.base[i]
        return self.items[i]


def planning_dataset(cfg: TrainConfig, path: Path) -> PlanningDataset:
    """The `PlanningDataset` of the cache at `path` under `cfg.data` (CacheError if bad)."""
    cache = open_cache(path)
    indices = None
    if cfg.data.only_full_future:
        indices = np.flatnonzero(cache.fut_valid).tolist()
        if not indices:
            raise ValueError(f"{path}: no sample has a full future (data.only_full_future)")
    return PlanningDataset(cache, cfg.data.data, indices=indices)


def check_model_inputs(model: Any, cfg: TrainConfig, train_ds: PlanningDataset) -> None:
    """Refuse a camera model without images (naming the data settings, or the missing image
    file); a model that needs none only warns when images are decoded anyway."""
    uses = bool(getattr(model, "uses_images", True))
    d = cfg.data.data
    if uses and not d.uses_images:
        raise ValueError(
            f"model {cfg.model.name} needs camera images, but data.data loads none "
            f"(perception {d.perception!r}, load_images {d.load_images})"
        )
    if uses:
        try:
            train_ds[0]
        except FileNotFoundError as exc:
            raise FileNotFoundError(
                f"{cfg.data.train_cache}: camera images are missing ({exc}); the dataroot "
                f"{train_ds.dataroot} must hold the images in camera mode"
            ) from exc
    elif d.uses_images:
        import logging

        logging.getLogger(__name__).warning(
            "model %s uses no images: set data.data.load_images false", cfg.model.name
        )


class TrainData:
    """Train/val datasets of a run and their loaders for this process.

    steps_per_epoch: optimizer steps per epoch = floor(per-process samples / (batch_size x
    grad_accum_steps)); the leftover samples of an epoch are not used.
    """

    def __init__(self, cfg: TrainConfig, ctx: DistContext) -> None:
        self.cfg, self.ctx = cfg, ctx
        self.train = planning_dataset(cfg, cfg.data.train_cache)
        self.val = planning_dataset(cfg, cfg.data.val_cache) if cfg.data.val_cache else None
        self._train_items: Dataset[dict[str, Any]] = (
            InMemory(self.train) if cfg.data.in_memory else self.train
        )
        self.sampler = ResumableDistributedSampler(
            self.train, ctx.world_size, ctx.rank, shuffle=True, seed=cfg.seed
        )
        self.micro_per_step = cfg.optimizer.grad_accum_steps
        per_step = cfg.data.batch_size * self.micro_per_step
        self.steps_per_epoch = self.sampler.num_samples // per_step
        if self.steps_per_epoch < 1:
            raise ValueError(
                f"{cfg.data.train_cache}: {len(self.train)} samples give "
                f"{self.sampler.num_samples} per process, fewer than batch_size "
                f"{cfg.data.batch_size} x grad_accum_steps {self.micro_per_step}"
            )

    def train_loader(self, epoch: int, step_in_epoch: int, pin_memory: bool) -> DataLoader[Any]:
        """Batches of `epoch` from optimizer step `step_in_epoch` on (earlier ones skipped)."""
        d = self.cfg.data
        self.sampler.set_position(epoch, step_in_epoch * d.batch_size * self.micro_per_step)
        gen = torch.Generator().manual_seed(stream_seed(self.cfg.seed, epoch, self.ctx.rank))
        return DataLoader(
            self._train_items,
            batch_size=d.batch_size,
            sampler=self.sampler,
            drop_last=True,
            collate_fn=collate,
            num_workers=d.num_workers,
            generator=gen,
            pin_memory=pin_memory,
        )

    def val_loader(self) -> DataLoader[Any] | None:
        """This process's disjoint shard of the val cache (None without val_cache)."""
        if self.val is None:
            return None
        return DataLoader(
            self.val,
            batch_size=self.cfg.data.batch_size,
            sampler=ShardSampler(len(self.val), self.ctx.world_size, self.ctx.rank),
            collate_fn=collate,
            num_workers=self.cfg.data.num_workers,
            generator=torch.Generator().manual_seed(self.cfg.seed),
        )
