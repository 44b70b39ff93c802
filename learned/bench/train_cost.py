"""What one training step of a config costs, for comparing ablation rows at equal compute.

`train_step_cost` counts the floating-point operations of one training step (forward, loss,
backward; the optimizer update is negligible) with `torch.utils.flop_counter.FlopCounterMode`
on the config's first training batch, and the parameters of the model and of its planning
head. The counter counts matrix products, convolutions and attention (the ops it has
formulas for); element-wise ops, `grid_sample` and the Hungarian matching are not counted, so
the number is the compute of the layers, the part that changes between ablation rows. The
counter has no formula for the CPU's fused attention kernel, so the step runs with
`scaled_dot_product_attention`'s math backend, whose matrix products it counts. The count does
not depend on timing, so it is the same on every machine and every run.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from learned.models.build import build_model
from learned.training.train_config import TrainConfig
from learned.training.train_data import planning_dataset
from ppad_opt.data.batch import collate

__all__ = ["TrainStepCost", "train_step_cost"]


@dataclass(frozen=True)
class TrainStepCost:
    """flops: counted FLOPs of one training step at batch_size; params: all trainable
    parameters of the model; planner_params: those of its planning head (`model.planner`;
    0 for a model without one)."""

    flops: int
    batch_size: int
    params: int
    planner_params: int


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def train_step_cost(cfg: TrainConfig) -> TrainStepCost:
    """`TrainStepCost` of `cfg` on the first `cfg.data.batch_size` samples of its train cache
    (CPU, float32; the model is freshly built from `cfg.seed`)."""
    if cfg.data.train_cache is None:
        raise ValueError("data.train_cache is not set: the cost is measured on a training batch")
    with torch.random.fork_rng():
        torch.manual_seed(cfg.seed)
        model = build_model(cfg.model).train()
        dataset = planning_dataset(cfg, cfg.data.train_cache)
        n = min(cfg.data.batch_size, len(dataset))
        batch = collate([dataset[i] for i in range(n)])
        with sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
            out = model.loss(batch, model(batch))  # type: ignore[operator]
            out.total.backward()
    planner = getattr(model, "planner", None)
    return TrainStepCost(
        flops=int(counter.get_total_flops()),
        batch_size=n,
        params=_count(model),
        planner_params=_count(planner) if isinstance(planner, torch.nn.Module) else 0,
    )
