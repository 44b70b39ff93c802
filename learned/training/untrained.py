"""A checkpoint of a freshly initialised network: for tests and for benchmarks whose cost does
not depend on the weights (`ppad bench closedloop`'s oracle PPAD)."""

from __future__ import annotations

from pathlib import Path

import torch

from learned.models.build import build_model
from learned.training.checkpoint import checkpoint_path, save_checkpoint
from learned.training.train_config import TrainConfig

__all__ = ["untrained_checkpoint"]


def untrained_checkpoint(cfg: TrainConfig, out_dir: Path, seed: int = 0) -> Path:
    """Write step 0 of `cfg`'s model, initialised with torch seed `seed`, under `out_dir`
    (a zero-learning-rate optimizer and scheduler, as a training run would store them)."""
    torch.manual_seed(seed)
    model = build_model(cfg.model)
    opt = torch.optim.SGD(model.parameters(), lr=0.0)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)
    return save_checkpoint(
        checkpoint_path(out_dir, 0), model=model, optimizer=opt, scheduler=sched, cfg=cfg,
        step=0, epoch=0, step_in_epoch=0, rng=[{}], nonfinite_steps=0, metrics={},
    ).path  # fmt: skip
