"""`build_model`: the model named by a `ModelConfig`, one explicit branch per model."""

from __future__ import annotations

from torch import nn

from learned.models.ego_mlp import EgoMLP
from learned.models.ppad_model import PPAD
from learned.training.train_config import ModelConfig

__all__ = ["build_model"]


def build_model(cfg: ModelConfig) -> nn.Module:
    """A freshly initialised model (uses the global torch RNG; seed it first)."""
    if cfg.name == "ego_mlp":
        return EgoMLP(cfg.ego_mlp)
    if cfg.name == "ppad" and cfg.ppad is not None:
        return PPAD(cfg.ppad)
    raise ValueError(f"unknown model name {cfg.name!r}")  # unreachable: ModelConfig checks it
