"""`ppad bench model`'s arithmetic: FLOPs counted by hand on single products, then per stage."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from learned.bench.arithmetic import (
    StageFlops,
    current_frame_only,
    matmul_flops,
    one_shot_config,
    stage_flops,
)
from learned.bench.network import synthetic_inputs
from learned.training.train_config import TrainConfig
from ppad_opt.config import load_config
from tests.learned.models.test_ppad_model import SMALL, TINY

SHAPES = ["data.data.image_size=[32,64]", "data.data.max_agents=4", "data.data.max_map_vectors=3"]


def test_matmul_flops_by_hand() -> None:
    """2 FLOPs per multiply-add: a (4, 3) x (3, 2) linear is 24 multiply-adds, with or
    without its bias; a 3 x 3 convolution over a padded 4 x 4 map 16 x 9; the CPU's fused
    attention of 2 heads, 5 queries and keys, width 4: q k^T and weights v, 2 x 5 x 5 x 4
    each; an elementwise op none."""
    x, w, b = torch.ones(4, 3), torch.ones(2, 3), torch.ones(2)
    assert matmul_flops(lambda: F.linear(x, w)) == 48
    assert matmul_flops(lambda: F.linear(x, w, b)) == 48
    image, kernel = torch.ones(1, 1, 4, 4), torch.ones(1, 1, 3, 3)
    assert matmul_flops(lambda: F.conv2d(image, kernel, padding=1)) == 2 * 16 * 9
    q = torch.randn(1, 2, 5, 4)
    assert matmul_flops(lambda: F.scaled_dot_product_attention(q, q, q)) == 2 * 2 * (2 * 5 * 5 * 4)
    assert matmul_flops(lambda: x * 2 + 1) == 0


def test_the_ratio_is_that_of_equal_flop_rates() -> None:
    f = StageFlops("x", perception_gflop=10.0, planner_gflop=4.0, one_shot_planner_gflop=1.0)
    assert f.ratio == pytest.approx(14.0 / 11.0)


def test_stage_flops_of_a_small_config() -> None:
    """The iterative planner does more arithmetic than the one-shot head, and less with half
    the iterations (still more than the head); the perception is the same for both planners
    (checked inside `stage_flops`)."""
    cfg = load_config(TINY, TrainConfig, [*SMALL, *SHAPES])
    batch = synthetic_inputs(cfg, 1)
    f = stage_flops(cfg, "small", batch)
    assert f.perception_gflop > 0 and f.planner_gflop > f.one_shot_planner_gflop > 0
    n = cfg.model.ppad.prediction_planning.num_iterations
    fewer = load_config(
        TINY,
        TrainConfig,
        [*SMALL, *SHAPES, f"model.ppad.prediction_planning.num_iterations={n // 2}"],
    )
    g = stage_flops(fewer, "fewer", batch)
    assert f.one_shot_planner_gflop < g.planner_gflop < f.planner_gflop
    assert g.perception_gflop == f.perception_gflop
    assert g.one_shot_planner_gflop == f.one_shot_planner_gflop


def test_one_shot_config_swaps_the_planner_only() -> None:
    cfg = load_config(TINY, TrainConfig, [*SMALL])
    one = one_shot_config(cfg)
    assert one.model.ppad.planner == "one_shot"
    assert not one.model.ppad.noisy_trajectory.enabled
    assert one.model.ppad.camera == cfg.model.ppad.camera and one.data == cfg.data


def test_the_current_frame_alone_costs_the_perception_of_one_frame() -> None:
    """With a queue of 1 previous frame, `plan` runs the backbone on 2 frames: without it the
    perception does less (about half: the BEV encoder's temporal attention reads no previous
    BEV then), the planners the same."""
    cfg = load_config(TINY, TrainConfig, [*SMALL, *SHAPES, "data.data.queue_length=1"])
    current = current_frame_only(cfg)
    assert current.data.data.queue_length == 0
    f = stage_flops(cfg, "queue", synthetic_inputs(cfg, 1))
    g = stage_flops(current, "current", synthetic_inputs(current, 1))
    assert 0.3 * f.perception_gflop < g.perception_gflop < 0.7 * f.perception_gflop
    assert g.planner_gflop == f.planner_gflop
    assert g.one_shot_planner_gflop == f.one_shot_planner_gflop
