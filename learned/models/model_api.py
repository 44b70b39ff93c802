"""What the trainer, the checkpoint planner and validation expect of a model.

A model is an `nn.Module` with three methods (`PlanningModel`):

- `forward(batch) -> outputs`: any tensors/dataclasses (the trainer calls it through DDP);
- `loss(batch, outputs) -> LossOutput`: the scalar to minimise and its named terms;
- `plan(batch) -> (B, 3, T, 2)`: ego plans for the three commands in `Command` order,
  absolute positions [m] in the planning frame (T = 6 steps of 0.5 s), evaluated in eval mode.

Optional hooks the trainer uses when present:

- `param_groups() -> Mapping[str, Iterable[nn.Parameter]]`: named groups; the group called
  `backbone` gets `optimizer.backbone_lr_factor`. Without it, a `backbone` submodule forms the
  `backbone` group and everything else `default`.
- `fit_normalisation(dataset)`: called once on a fresh run (not on resume) with the training
  `PlanningDataset`, to compute input statistics; store them as buffers so they travel in the
  state dict. `normalisation() -> dict`: a readable copy for the checkpoint.
- `uses_images: bool` (default True): False lets the trainer warn when images are decoded for
  nothing, True makes it refuse a data config that loads none.
- `ego_status_in_planner` / `ego_status_in_bev: bool` (defaults True / False): whether the
  ego status reaches the planner / the BEV; `CheckpointPlanner` exposes them for the plans
  header.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import torch
from torch import nn

from ppad_opt.data.batch import Batch

__all__ = ["LossOutput", "PlanningModel", "masked_plan_errors", "param_groups_of"]


@dataclass(frozen=True)
class LossOutput:
    """total: () the loss to minimise; terms: named () tensors (logged as `loss/<name>`)."""

    total: torch.Tensor
    terms: Mapping[str, torch.Tensor]

    def __post_init__(self) -> None:
        if self.total.ndim != 0:
            raise ValueError(f"LossOutput.total must be a scalar, got {tuple(self.total.shape)}")
        for name, value in self.terms.items():
            if value.ndim != 0:
                raise ValueError(f"LossOutput.terms[{name!r}] must be a scalar, got {value.shape}")
            if name == "total":
                raise ValueError("LossOutput.terms must not contain 'total' (it is logged anyway)")


@runtime_checkable
class PlanningModel(Protocol):
    """The model interface of the trainer (see the module docstring)."""

    def forward(self, batch: Batch) -> Any: ...

    def loss(self, batch: Batch, outputs: Any) -> LossOutput: ...

    def plan(self, batch: Batch) -> torch.Tensor: ...


def param_groups_of(model: nn.Module) -> dict[str, list[nn.Parameter]]:
    """Named trainable parameter groups of `model` (see the module docstring); no empty group.

    Raises ValueError when the model's own `param_groups()` misses or repeats a parameter.
    """
    trainable = [p for p in model.parameters() if p.requires_grad]
    hook = getattr(model, "param_groups", None)
    if callable(hook):
        given: Mapping[str, Iterable[nn.Parameter]] = hook()
        groups = {name: [p for p in ps if p.requires_grad] for name, ps in given.items()}
    elif isinstance(backbone := getattr(model, "backbone", None), nn.Module):
        backbone_ids = {id(p) for p in backbone.parameters()}
        groups = {
            "backbone": [p for p in trainable if id(p) in backbone_ids],
            "default": [p for p in trainable if id(p) not in backbone_ids],
        }
    else:
        groups = {"default": trainable}
    seen = [id(p) for ps in groups.values() for p in ps]
    if len(seen) != len(set(seen)) or set(seen) != {id(p) for p in trainable}:
        raise ValueError(
            f"{type(model).__name__}.param_groups() must list every trainable parameter once "
            f"({len(seen)} listed, {len(set(seen))} distinct, {len(trainable)} trainable)"
        )
    return {name: ps for name, ps in groups.items() if ps}


def masked_plan_errors(
    plans: torch.Tensor, batch: Batch
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Errors of the GT-command plan over the valid future steps.

    plans: (B, 3, T, 2) [m] absolute, planning frame. Returns (sum of |dx| + |dy| [m], sum of
    Euclidean distances [m], number of valid steps), each a () tensor, so that callers can
    average across batches and processes (L1 per coordinate = first / (2 * third)).
    """
    b = torch.arange(plans.shape[0], device=plans.device)
    chosen = plans[b, batch.command]  # (B, T, 2)
    diff = (chosen - batch.ego_fut_xy.to(chosen.dtype)) * batch.ego_fut_valid[..., None]
    valid = batch.ego_fut_valid.sum()
    return diff.abs().sum(), diff.norm(dim=-1).sum(), valid.to(plans.dtype)
