"""The arithmetic of the network's stages, for `ppad bench model`: what bounds a latency ratio.

`stage_flops` counts the floating-point operations of the matrix products (linear layers,
convolutions, batched products, fused attention; `torch.utils.flop_counter`) of one batch-1
eval forward of a config, split into the perception (the scene tokens) and the planner, for
the iterative planner and for the one-shot head at the same sizes. It runs on the meta device:
nothing is computed or allocated, so the paper-size config is counted as cheaply as the tiny
one (the spatial cross-attention is told the most BEV queries one camera sees, as for
`network.activation_estimate`). Elementwise ops and grid sampling are not counted (a few
percent of the products).

The arithmetic ratio (P + F_iterative) / (P + F_one_shot) is what the latency ratio would be
if every FLOP took the same time. A faster implementation of the same network gets below it
only by removing products or by running the planner's small products faster per FLOP than
the perception's convolutions (`ppad bench model` prints the rates it measured: on this
project's CPU about equal, the planner's slightly slower).
`current_frame_only` gives the same count for a perception that keeps the previous BEV
instead of recomputing the temporal queue as `plan` does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode, sdpa_flop_count

from learned.models.build import build_model
from learned.perception.bev_grid import bev_pillar_points
from learned.perception.spatial_cross_attention import SpatialCrossAttention, project_pillars
from learned.training.train_config import TrainConfig
from ppad_opt.data.batch import Batch

__all__ = [
    "StageFlops",
    "current_frame_only",
    "matmul_flops",
    "meta_model",
    "one_shot_config",
    "stage_flops",
]


def _cpu_attention_flop(
    query_shape: Any, key_shape: Any, value_shape: Any, *args: Any, **kwargs: Any
) -> int:
    """The CPU's fused attention kernel has no formula in torch's counter; its arithmetic is
    that of the other fused kernels (q k^T, then weights v)."""
    return int(sdpa_flop_count(query_shape, key_shape, value_shape))


_CUSTOM_FORMULAS = {torch.ops.aten._scaled_dot_product_flash_attention_for_cpu: _cpu_attention_flop}


@dataclass(frozen=True)
class StageFlops:
    """Matrix-product GFLOP (1e9 floating-point operations) of one batch-1 eval forward of
    `config`: perception_gflop, the scene tokens (the same for both planners); planner_gflop
    and one_shot_planner_gflop, the iterative planner and the one-shot head."""

    config: str
    perception_gflop: float
    planner_gflop: float
    one_shot_planner_gflop: float

    @property
    def ratio(self) -> float:
        """(perception + iterative) / (perception + one-shot): the latency ratio if every FLOP
        took the same time (module docstring)."""
        p = self.perception_gflop
        return (p + self.planner_gflop) / (p + self.one_shot_planner_gflop)


def matmul_flops(call: Callable[[], Any]) -> int:
    """Floating-point operations of the matrix products `call()` runs (2 per multiply-add)."""
    counter = FlopCounterMode(display=False, custom_mapping=_CUSTOM_FORMULAS)
    with counter:
        call()
    return int(counter.get_total_flops())


def one_shot_config(cfg: TrainConfig) -> TrainConfig:
    """`cfg` with the one-shot head as planner (no noisy-trajectory branch: it needs the
    iterative planner's start override), everything else the same."""
    ppad = cfg.model.ppad
    if ppad is None:
        raise ValueError("one_shot_config needs a PPAD model config (model.name: ppad)")
    noisy = replace(ppad.noisy_trajectory, enabled=False)
    one = replace(ppad, planner="one_shot", noisy_trajectory=noisy)
    return replace(cfg, model=replace(cfg.model, ppad=one))


def current_frame_only(cfg: TrainConfig) -> TrainConfig:
    """`cfg` without previous frames in the temporal queue (queue_length 0): the perception
    of an online loop that keeps the previous BEV (VAD's test mode), where `plan` recomputes
    the whole queue."""
    return replace(cfg, data=replace(cfg.data, data=replace(cfg.data.data, queue_length=0)))


def _most_seen_queries(cfg: TrainConfig, batch: Batch) -> int:
    """The most BEV queries one camera of `batch` sees (computed on the CPU)."""
    assert cfg.model.ppad is not None
    grid = cfg.model.ppad.camera.bev.grid
    pillars = bev_pillar_points(grid)
    _, hit = project_pillars(pillars, batch.lidar2img[:, -1], cfg.data.data.image_size)
    return int(hit.any(-1).sum(-1).max())


def meta_model(cfg: TrainConfig, cpu_batch: Batch) -> Any:
    """`cfg`'s model on the meta device, its spatial cross-attention told the most queries
    one camera of `cpu_batch` sees (on the meta device the hits cannot be read)."""
    with torch.device("meta"):
        model = build_model(cfg.model)
    if cfg.model.ppad is not None and cfg.model.ppad.perception == "camera":
        most = _most_seen_queries(cfg, cpu_batch)
        for module in model.modules():
            if isinstance(module, SpatialCrossAttention):
                module.meta_max_len = most
    return model


def _split_flops(cfg: TrainConfig, cpu_batch: Batch) -> tuple[int, int]:
    """(perception, planner) FLOPs of `cfg`'s model on `cpu_batch`, on the meta device."""
    model = meta_model(cfg, cpu_batch).eval()
    for p in model.parameters():  # the counter's module hooks need leaves without gradients
        p.requires_grad_(False)
    batch = cpu_batch.to("meta")
    with torch.no_grad():
        tokens: list[Any] = []
        perception = matmul_flops(lambda: tokens.append(model.scene_tokens(batch)[0]))
        planner = matmul_flops(lambda: model.planner(tokens[0]))
    return perception, planner


def stage_flops(cfg: TrainConfig, name: str, cpu_batch: Batch) -> StageFlops:
    """`StageFlops` of `cfg` (a PPAD camera or oracle config) on `cpu_batch` (batch 1)."""
    perception, planner = _split_flops(cfg, cpu_batch)
    perception_one, one_shot = _split_flops(one_shot_config(cfg), cpu_batch)
    if perception_one != perception:
        raise RuntimeError(
            f"{name}: the perception's FLOPs differ between the planners ({perception} vs "
            f"{perception_one}); they share every module but the planner"
        )
    return StageFlops(name, perception / 1e9, planner / 1e9, one_shot / 1e9)
