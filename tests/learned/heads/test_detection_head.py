"""Detection head: output shapes, the box code, refinement inside the grid, per-sample
independence, dtype, gradients of every parameter from the detection loss, and config
validation."""

from __future__ import annotations

import math
from typing import Any

import pytest
import torch
from torch import nn

from learned.heads.detection_head import (
    BOX_CODE_SIZE,
    BoxIndex,
    DetectionHead,
    DetectionHeadConfig,
    DetectionOutput,
    decode_boxes,
    encode_boxes,
)
from learned.heads.detection_loss import detection_loss
from learned.heads.vector_decoder import PRIOR_PROB
from learned.perception.bev_grid import BEVGridConfig
from ppad_opt.types import DetectionClass
from tests.learned.head_batch import make_batch

GRID = BEVGridConfig(x_range_m=(-15.0, 15.0), y_range_m=(-30.0, 30.0), bev_h=10, bev_w=6)
CFG = DetectionHeadConfig(
    embed_dims=16, num_queries=6, num_layers=2, num_heads=2, num_points=2, ffn_dims=32
)
CAR = {"center": [1.0, 5.0, -0.5], "size": [1.9, 4.5, 1.6], "yaw": 0.4, "label": 0}
PED = {"center": [-3.0, -8.0, 0.0], "size": [0.6, 0.7, 1.7], "yaw": -2.0, "label": 5}


def _head(seed: int = 0) -> DetectionHead:
    torch.manual_seed(seed)
    return DetectionHead(CFG, GRID)


def test_box_code_round_trips_through_decode():
    center = torch.tensor([[1.0, -2.0, 0.5]])
    size = torch.tensor([[1.9, 4.5, 1.6]])
    yaw, velocity = torch.tensor([2.5]), torch.tensor([[3.0, -1.0]])
    code = encode_boxes(center, size, yaw, velocity)
    assert code.shape == (1, BOX_CODE_SIZE)
    assert code[0, BoxIndex.L_LOG] == pytest.approx(math.log(4.5))
    assert code[0, BoxIndex.CZ] == pytest.approx(0.5)
    boxes = decode_boxes(code)
    torch.testing.assert_close(boxes.center, center)
    torch.testing.assert_close(boxes.size_wlh, size)
    torch.testing.assert_close(boxes.yaw, yaw)
    torch.testing.assert_close(boxes.velocity, velocity)


@pytest.mark.parametrize("b", [1, 3])
def test_shapes_and_refined_centres_inside_the_grid(b: int):
    head = _head()
    out = head(torch.randn(b, GRID.num_cells, CFG.embed_dims))
    k, nq, layers = CFG.num_classes, CFG.num_queries, CFG.num_layers
    assert out.queries.shape == (b, nq, CFG.embed_dims)
    assert out.logits.shape == (layers, b, nq, k)
    assert out.boxes.shape == (layers, b, nq, BOX_CODE_SIZE)
    xy = out.centers_xy
    assert xy.shape == (b, nq, 2)
    assert ((xy[..., 0] > -15) & (xy[..., 0] < 15) & (xy[..., 1] > -30) & (xy[..., 1] < 30)).all()
    assert out.scores.shape == (b, nq) and ((out.scores > 0) & (out.scores < 1)).all()
    boxes = out.decoded_boxes()
    assert boxes.center.shape == (b, nq, 3) and boxes.size_wlh.shape == (b, nq, 3)
    assert boxes.yaw.shape == (b, nq) and boxes.velocity.shape == (b, nq, 2)
    torch.testing.assert_close(boxes.center[..., :2], xy)


def test_class_bias_starts_at_the_prior():
    head = _head()
    for branch in head.cls_branches:
        last = list(branch.children())[-1]
        assert isinstance(last, nn.Linear)
        bias = last.bias
        torch.testing.assert_close(bias, torch.full_like(bias, math.log(PRIOR_PROB / 0.99)))


def test_samples_are_decoded_independently_and_dtype_follows_the_module():
    head = _head().double().eval()
    bev = torch.randn(3, GRID.num_cells, CFG.embed_dims, dtype=torch.float64)
    whole, first = head(bev), head(bev[:1])
    assert whole.boxes.dtype == torch.float64
    torch.testing.assert_close(whole.boxes[:, :1], first.boxes)
    torch.testing.assert_close(whole.logits[:, :1], first.logits)


@pytest.mark.parametrize("b", [1, 3])
def test_every_parameter_gets_a_finite_gradient_from_the_loss(b: int):
    head = _head()
    agents = [[CAR, {**PED, "velocity": [0.5, 1.0]}]] + [[CAR]] * (b - 1)
    batch = make_batch(agents, batch_size=b)
    terms, match = detection_loss(head(torch.randn(b, GRID.num_cells, CFG.embed_dims)), batch)
    assert set(terms) == {"det_cls", "det_bbox", "det_cls_d0", "det_bbox_d0"}
    assert match.num_matched == b + 1
    torch.stack(list(terms.values())).sum().backward()
    for name, p in head.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_a_bev_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="bev"):
        _head()(torch.randn(1, GRID.num_cells + 1, CFG.embed_dims))


def test_an_output_with_inconsistent_shapes_is_refused():
    with pytest.raises(ValueError, match="boxes"):
        DetectionOutput(torch.zeros(1, 4, 8), torch.zeros(2, 1, 4, 10), torch.zeros(2, 1, 4, 9))


@pytest.mark.parametrize(
    ("field", "value"),
    [("num_queries", 0), ("num_layers", 0), ("embed_dims", 30), ("dropout", 1.0),
     ("num_classes", 0), ("num_points", 0)],
)  # fmt: skip
def test_invalid_configs_name_the_field(field: str, value: Any):
    with pytest.raises(ValueError, match=field):
        DetectionHeadConfig(**{field: value})


def test_default_config_is_vad_base():
    cfg = DetectionHeadConfig()
    assert (cfg.embed_dims, cfg.num_queries, cfg.num_layers, cfg.num_classes) == (256, 300, 6, 10)
    assert cfg.num_classes == len(DetectionClass)
