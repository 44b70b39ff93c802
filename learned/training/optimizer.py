"""AdamW over the model's named parameter groups (backbone lr factor), and parameter freezing."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from learned.models.model_api import param_groups_of
from learned.training.train_config import OptimizerConfig

__all__ = ["freeze_parameters", "make_optimizer"]


def freeze_parameters(model: nn.Module, prefixes: Sequence[str]) -> int:
    """Set requires_grad False on parameters whose name starts with any of `prefixes`.

    Returns how many were frozen; ValueError names a prefix that matches nothing.
    """
    frozen = 0
    for prefix in prefixes:
        hits = [p for name, p in model.named_parameters() if name.startswith(prefix)]
        if not hits:
            raise ValueError(f"frozen_prefixes: no parameter name starts with {prefix!r}")
        for p in hits:
            p.requires_grad_(False)
        frozen += len(hits)
    return frozen


def make_optimizer(model: nn.Module, cfg: OptimizerConfig) -> torch.optim.AdamW:
    """AdamW with one param group per named group of `param_groups_of(model)`; each group's
    `name` is kept in the group dict (logged as `lr/<name>`), the `backbone` group's lr is
    lr x backbone_lr_factor. Weight decay applies to every parameter, as in VAD."""
    groups = [
        {
            "params": params,
            "name": name,
            "lr": cfg.lr * (cfg.backbone_lr_factor if name == "backbone" else 1.0),
        }
        for name, params in param_groups_of(model).items()
    ]
    return torch.optim.AdamW(
        groups, lr=cfg.lr, betas=cfg.betas, eps=cfg.eps, weight_decay=cfg.weight_decay
    )
