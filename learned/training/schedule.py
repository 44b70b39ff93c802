"""Linear warm-up + cosine decay of the learning rate, per optimizer step (mmcv's
`CosineAnnealingLrUpdaterHook` with `warmup='linear'`, as VAD configures it; VAD anneals per
epoch, this per step, which is smoother and the same at epoch boundaries up to the warm-up)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch.optim.lr_scheduler import LambdaLR

from learned.training.train_config import ScheduleConfig

__all__ = ["WarmupCosine", "make_scheduler"]


@dataclass
class WarmupCosine:
    """lr factor at optimizer step s (0-based) of a run of `total_steps` steps.

    cosine(s) = min_lr_ratio + (1 - min_lr_ratio) (1 + cos(pi s / total_steps)) / 2;
    during warm-up (s < warmup_steps) it is multiplied by
    1 - (1 - s / warmup_steps) (1 - warmup_ratio), rising linearly from warmup_ratio to 1.
    A plain dataclass, so `LambdaLR.state_dict()` stores its fields.
    """

    total_steps: int
    warmup_steps: int
    warmup_ratio: float
    min_lr_ratio: float

    def __call__(self, step: int) -> float:
        progress = min(max(step, 0), self.total_steps) / max(self.total_steps, 1)
        factor = self.min_lr_ratio + (1.0 - self.min_lr_ratio) * 0.5 * (
            1.0 + math.cos(math.pi * progress)
        )
        if step < self.warmup_steps:
            factor *= 1.0 - (1.0 - step / self.warmup_steps) * (1.0 - self.warmup_ratio)
        return factor


def make_scheduler(
    optimizer: torch.optim.Optimizer, cfg: ScheduleConfig, total_steps: int
) -> LambdaLR:
    """LambdaLR applying `WarmupCosine` to every param group's initial lr (call `.step()` once
    per optimizer step)."""
    fn = WarmupCosine(total_steps, cfg.warmup_steps, cfg.warmup_ratio, cfg.min_lr_ratio)
    return LambdaLR(optimizer, lr_lambda=fn)
