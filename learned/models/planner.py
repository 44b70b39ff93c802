"""`CheckpointPlanner`: ego plans for Batches from a training checkpoint (`ppad plan
--checkpoint CKPT`).

The model is rebuilt from the config stored in the checkpoint, its weights (and input
normalisation buffers) loaded, and run in eval mode without gradients. Build the dataset of the
cache to plan with `planner.dataset(cache_path)`, so the images are prepared exactly as in
training (the checkpoint's `DataConfig`: image size, mean/std, queue length). `predictions`
gives, for models that have them (PPAD), the agents, forecasts and map behind the plans too.
"""

from __future__ import annotations

from pathlib import Path

import torch

from learned.models.build import build_model
from learned.models.model_api import PlanningModel
from learned.models.predictions import PPADPredictions
from learned.training.checkpoint import CheckpointError, load_checkpoint, load_model_state
from ppad_opt.data.batch import Batch
from ppad_opt.data.cache import open_cache
from ppad_opt.data.data_config import DataConfig
from ppad_opt.data.dataset import PlanningDataset
from ppad_opt.types import Command

__all__ = ["CheckpointPlanner"]


class CheckpointPlanner:
    """Plans of the model in the checkpoint at `path` (a `.pt` file or a run directory).

    Attributes: `config` (TrainConfig), `config_hash`, `checkpoint` (the resolved file),
    `step`, `model_name`, `data_config` (DataConfig the model was trained with), `model`,
    `ego_status_in_planner` / `ego_status_in_bev` (what the model feeds the ego status to).
    """

    def __init__(self, path: str | Path, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        ck = load_checkpoint(path, map_location="cpu")
        self.checkpoint: Path = ck.path
        self.config = ck.config
        self.config_hash = ck.config_hash
        self.step = ck.step
        self.model_name = ck.config.model.name
        self.data_config: DataConfig = ck.config.data.data
        model = build_model(ck.config.model)
        load_model_state(model, ck.model_state, f"checkpoint {ck.path}")
        if not isinstance(model, PlanningModel):
            raise CheckpointError(f"{ck.path}: model {self.model_name} has no plan()")
        self.model = model.to(self.device).eval()
        self.ego_status_in_planner = bool(getattr(model, "ego_status_in_planner", True))
        self.ego_status_in_bev = bool(getattr(model, "ego_status_in_bev", False))

    def dataset(self, cache: str | Path) -> PlanningDataset:
        """A `PlanningDataset` of the cache directory `cache` with the checkpoint's DataConfig."""
        return PlanningDataset(open_cache(cache), self.data_config)

    @torch.no_grad()
    def plan(self, batch: Batch) -> torch.Tensor:
        """(B, 3, T, 2) float32 [m] on the CPU: absolute positions in the planning frame, one
        plan per command in `Command` order. Raises ValueError on non-finite plans."""
        return self._checked(self.model.plan(batch.to(self.device)).float().cpu(), batch)

    @torch.no_grad()
    def predictions(self, batch: Batch) -> PPADPredictions | None:
        """Everything the model predicts for export (`learned.models.predictions.PPADPredictions`,
        on the CPU; its ego plans checked as `plan`'s), or None for a model without
        `predictions` (ego_mlp: plans only)."""
        predict = getattr(self.model, "predictions", None)
        if predict is None:
            return None
        out: PPADPredictions = predict(batch.to(self.device))
        self._checked(out.ego_plans, batch)
        return out

    def _checked(self, plans: torch.Tensor, batch: Batch) -> torch.Tensor:
        """`plans` unchanged; ValueError for a shape other than (B, 3, T, 2) or non-finite
        values (naming the samples)."""
        expect = (batch.batch_size, len(Command))
        if plans.ndim != 4 or tuple(plans.shape[:2]) != expect or plans.shape[-1] != 2:
            raise ValueError(
                f"{self.model_name}.plan returned shape {tuple(plans.shape)}, expected "
                f"({expect[0]}, {expect[1]}, T, 2)"
            )
        bad = ~torch.isfinite(plans).flatten(1).all(dim=1)
        if bad.any():
            tokens = [t for t, b in zip(batch.sample_token, bad.tolist(), strict=True) if b]
            raise ValueError(f"{self.model_name} gave non-finite plans for samples {tokens}")
        return plans

    def plan_for_command(self, batch: Batch) -> torch.Tensor:
        """(B, T, 2) [m]: each sample's plan for its own `batch.command` (what metrics use)."""
        plans = self.plan(batch)
        return plans[torch.arange(plans.shape[0]), batch.command.cpu()]
