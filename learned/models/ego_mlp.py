"""`EgoMLP`: the AD-MLP-style shortcut baseline (Zhai et al. 2023, "Rethinking the Open-Loop
Evaluation of End-to-End Autonomous Driving in nuScenes").

An MLP that sees only the ego: the 9-value ego status (`EgoStatusIndex`), optionally the ego
past positions, and a one-hot driving command. It is run once per command (the same weights,
the command one-hot differs), so it gives the three command-conditioned plans that every
planner of this project returns: (B, 3, T, 2) absolute positions in the planning frame,
predicted as per-step offsets and cumulated from the ego origin. The loss is VAD's planning L1
on the GT-command plan over the valid future steps (`loss_plan_reg`, `cmd_onehot x fut_mask`),
here averaged over the supervised coordinates rather than over all 3 x T x 2 slots as VAD's
mean reduction does (VAD's value is that divided by 3 for a full future).

No images are needed: train it with `DataConfig.load_images: false` (or `perception: oracle`).
Inputs are standardised with statistics of the training cache (`fit_normalisation`), stored as
buffers, hence in every checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from learned.models.model_api import LossOutput
from ppad_opt.data.batch import Batch
from ppad_opt.types import Command, EgoStatusIndex

__all__ = ["EgoMLP", "EgoMLPConfig", "EgoMLPOutput"]

_MIN_STD = 1e-6  # statistics with a smaller spread (e.g. the constant ego length) get std 1


@dataclass(frozen=True)
class EgoMLPConfig:
    """hidden_dims: widths of the hidden layers; status_slots: the ego status values used;
    use_past: also feed the P past positions [m] and their validity; past_steps / num_steps:
    P and T of the cache (2 and 6 at 0.5 s); dropout after each hidden layer;
    plan_l1_weight: weight of the planning L1 in the total (VAD `loss_plan_reg` 1.0)."""

    hidden_dims: tuple[int, ...] = (256, 256)
    status_slots: tuple[EgoStatusIndex, ...] = tuple(EgoStatusIndex)
    use_past: bool = True
    past_steps: int = 2
    num_steps: int = 6
    dropout: float = 0.0
    plan_l1_weight: float = 1.0

    def __post_init__(self) -> None:
        if not self.hidden_dims or min(self.hidden_dims) < 1:
            raise ValueError(f"hidden_dims must be positive widths, got {self.hidden_dims}")
        if len(set(self.status_slots)) != len(self.status_slots):
            raise ValueError(f"status_slots repeats a slot: {self.status_slots}")
        if self.past_steps < 0 or self.num_steps < 1:
            raise ValueError("past_steps must be >= 0 and num_steps >= 1")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")


@dataclass(frozen=True)
class EgoMLPOutput:
    """plans: (B, 3, T, 2) [m] absolute positions in the planning frame, `Command` order."""

    plans: torch.Tensor


class EgoMLP(nn.Module):
    """The ego-only MLP planner (see the module docstring)."""

    uses_images = False
    ego_status_in_planner = True  # what the plans header reports (METRICS.md flags)
    ego_status_in_bev = False
    status_slots: torch.Tensor  # (S,) int64 EgoStatusIndex values (buffer)
    status_mean: torch.Tensor  # (S,) (buffer)
    status_std: torch.Tensor  # (S,) (buffer)
    past_mean: torch.Tensor  # (2P,) [m] x, y per past step (buffer)
    past_std: torch.Tensor  # (2P,) [m] (buffer)

    def __init__(self, cfg: EgoMLPConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.num_commands = len(Command)
        n_status = len(cfg.status_slots)
        n_past = 2 * cfg.past_steps if cfg.use_past else 0
        self.register_buffer("status_slots", torch.tensor([int(s) for s in cfg.status_slots]))
        self.register_buffer("status_mean", torch.zeros(n_status))
        self.register_buffer("status_std", torch.ones(n_status))
        self.register_buffer("past_mean", torch.zeros(n_past))
        self.register_buffer("past_std", torch.ones(n_past))
        in_dim = n_status + n_past + (cfg.past_steps if cfg.use_past else 0) + self.num_commands
        layers: list[nn.Module] = []
        for width in cfg.hidden_dims:
            layers += [nn.Linear(in_dim, width), nn.ReLU()]
            if cfg.dropout > 0:
                layers.append(nn.Dropout(cfg.dropout))
            in_dim = width
        self.mlp = nn.Sequential(*layers)
        self.head = nn.Linear(in_dim, cfg.num_steps * 2)

    # ------------------------------------------------------------------ normalisation

    def fit_normalisation(self, dataset: Any) -> None:
        """Standardise inputs with the mean/std over `dataset` (a `PlanningDataset`): the ego
        status slots over all its samples, the past positions over the valid past steps."""
        cache = dataset.cache
        status, past, past_ok = [], [], []
        for i in dataset.indices:
            record = cache.record(i)
            status.append(record.ego_state.as_vector())
            past.append(record.ego_past.xy)
            past_ok.append(record.ego_past.valid)
        if not status:
            raise ValueError("fit_normalisation: the training dataset is empty")
        slots = [int(s) for s in self.cfg.status_slots]
        s = np.stack(status)[:, slots].astype(np.float64)
        self.status_mean.copy_(torch.from_numpy(s.mean(0)))
        self.status_std.copy_(torch.from_numpy(_safe_std(s)))
        if self.cfg.use_past:
            xy, ok = np.stack(past), np.stack(past_ok)  # (N, P, 2), (N, P)
            if xy.shape[1] != self.cfg.past_steps:
                raise ValueError(
                    f"the cache has {xy.shape[1]} past steps, EgoMLPConfig.past_steps is "
                    f"{self.cfg.past_steps}"
                )
            mean = np.zeros((self.cfg.past_steps, 2))
            std = np.ones((self.cfg.past_steps, 2))
            for k in range(self.cfg.past_steps):
                if ok[:, k].any():
                    mean[k] = xy[ok[:, k], k].mean(0)
                    std[k] = _safe_std(xy[ok[:, k], k].astype(np.float64))
            self.past_mean.copy_(torch.from_numpy(mean.reshape(-1)))
            self.past_std.copy_(torch.from_numpy(std.reshape(-1)))

    def normalisation(self) -> dict[str, Any]:
        """The input statistics (also in the state dict as buffers), for the checkpoint."""
        return {
            "status_slots": [s.name for s in self.cfg.status_slots],
            "status_mean": self.status_mean.tolist(),
            "status_std": self.status_std.tolist(),
            "past_mean": self.past_mean.tolist(),
            "past_std": self.past_std.tolist(),
        }

    # ------------------------------------------------------------------ model

    def features(self, batch: Batch) -> torch.Tensor:
        """(B, F) standardised ego inputs (status, past positions and their validity)."""
        dtype = self.status_mean.dtype
        status = batch.ego_status.to(dtype)[:, self.status_slots]
        parts = [(status - self.status_mean) / self.status_std]
        if self.cfg.use_past:
            if batch.ego_past_xy.shape[1] != self.cfg.past_steps:
                raise ValueError(
                    f"batch.ego_past_xy has {batch.ego_past_xy.shape[1]} steps, the model "
                    f"expects past_steps {self.cfg.past_steps}"
                )
            ok = batch.ego_past_valid
            past = (batch.ego_past_xy.to(dtype).flatten(1) - self.past_mean) / self.past_std
            past = past * ok.repeat_interleave(2, dim=1)  # missing steps read as the mean
            parts += [past, ok.to(dtype)]
        return torch.cat(parts, dim=1)

    def forward(self, batch: Batch) -> EgoMLPOutput:
        """Plans for every command: (B, 3, T, 2) [m], offsets cumulated from the ego origin."""
        x = self.features(batch)  # (B, F)
        b, c = x.shape[0], self.num_commands
        onehot = torch.eye(c, dtype=x.dtype, device=x.device).expand(b, c, c)
        inputs = torch.cat([x[:, None].expand(b, c, x.shape[1]), onehot], dim=-1)
        offsets = self.head(self.mlp(inputs)).view(b, c, self.cfg.num_steps, 2)
        return EgoMLPOutput(plans=offsets.cumsum(dim=2))

    def loss(self, batch: Batch, outputs: EgoMLPOutput) -> LossOutput:
        """Planning L1 [m] on the GT-command plan, mean over valid steps and both coordinates."""
        plans = outputs.plans
        if plans.shape[2] != batch.ego_fut_xy.shape[1]:
            raise ValueError(
                f"the model plans {plans.shape[2]} steps, the batch has "
                f"{batch.ego_fut_xy.shape[1]} future steps"
            )
        rows = torch.arange(plans.shape[0], device=plans.device)
        chosen = plans[rows, batch.command].float()  # (B, T, 2)
        valid = batch.ego_fut_valid[..., None].expand_as(chosen)
        err = torch.where(valid, (chosen - batch.ego_fut_xy.float()).abs(), 0.0)
        l1 = err.sum() / valid.sum().clamp(min=1)
        return LossOutput(total=self.cfg.plan_l1_weight * l1, terms={"plan_l1": l1})

    @torch.no_grad()
    def plan(self, batch: Batch) -> torch.Tensor:
        """(B, 3, T, 2) [m] plans in `Command` order (the GT command's is `[:, batch.command]`)."""
        return self.forward(batch).plans


def _safe_std(x: np.ndarray) -> np.ndarray:
    std = x.std(axis=0)
    return np.where(std < _MIN_STD, 1.0, std)
