"""Detection loss: a named scene with perfect predictions (zero box loss, the intended
matching, invariance to swapping queries), unknown velocities, padding, empty samples,
the aux-layer terms and config validation."""

from __future__ import annotations

from typing import Any

import pytest
import torch

from learned.heads.detection_head import BOX_CODE_SIZE, BoxIndex, DetectionOutput
from learned.heads.detection_loss import DetectionLossConfig, detection_loss, detection_targets
from tests.learned.head_batch import make_batch

K, NQ = 10, 5
CAR_AHEAD = {"center": [0.5, 12.0, -0.8], "size": [1.9, 4.6, 1.7], "yaw": 1.5, "label": 0,
             "velocity": [0.1, 6.0]}  # fmt: skip
PED_LEFT_NO_VELOCITY = {"center": [-6.0, 3.0, -0.9], "size": [0.7, 0.6, 1.8], "yaw": 0.0,
                        "label": 5}  # fmt: skip


def _perfect_output(batch, query_of_gt: dict[int, int], layers: int = 2) -> DetectionOutput:
    """Sample 0: query q = query_of_gt[g] predicts GT g's box code exactly with logit +30 at
    its class and -30 elsewhere; other queries: far-away boxes, all logits -30."""
    t = detection_targets(batch)
    boxes = torch.zeros(layers, batch.batch_size, NQ, BOX_CODE_SIZE)
    boxes[..., BoxIndex.CX : BoxIndex.CY + 1] = 100.0
    logits = torch.full((layers, batch.batch_size, NQ, K), -30.0)
    for g, q in query_of_gt.items():
        boxes[:, 0, q] = t.boxes[0][g]
        logits[:, 0, q, t.labels[0][g]] = 30.0
    boxes[:, 0, query_of_gt[1], BoxIndex.VX : BoxIndex.VY + 1] = 42.0  # unknown velocity
    return DetectionOutput(torch.zeros(batch.batch_size, NQ, 8), logits, boxes)


def test_perfect_predictions_of_a_car_and_a_pedestrian_give_zero_loss():
    batch = make_batch([[CAR_AHEAD, PED_LEFT_NO_VELOCITY]])
    terms, match = detection_loss(_perfect_output(batch, {0: 3, 1: 1}), batch)
    assert set(match.pred_idx[0].tolist()) == {1, 3}
    assert dict(zip(match.pred_idx[0].tolist(), match.gt_idx[0].tolist(), strict=True)) == {
        3: 0,
        1: 1,
    }
    for name in ("det_bbox", "det_bbox_d0"):
        assert float(terms[name]) == 0.0
    assert float(terms["det_cls"]) < 1e-9 and float(terms["det_cls_d0"]) < 1e-9


def test_swapping_two_predictions_changes_the_matching_not_the_loss():
    batch = make_batch([[CAR_AHEAD, PED_LEFT_NO_VELOCITY]])
    terms, _ = detection_loss(_perfect_output(batch, {0: 3, 1: 1}), batch)
    swapped_terms, swapped = detection_loss(_perfect_output(batch, {0: 1, 1: 3}), batch)
    pairs = dict(zip(swapped.pred_idx[0].tolist(), swapped.gt_idx[0].tolist(), strict=True))
    assert pairs == {1: 0, 3: 1}
    for name, value in terms.items():
        assert float(swapped_terms[name]) == pytest.approx(float(value), abs=1e-9)


def test_a_box_error_costs_its_code_weighted_l1():
    batch = make_batch([[CAR_AHEAD, PED_LEFT_NO_VELOCITY]])
    out = _perfect_output(batch, {0: 3, 1: 1}, layers=1)
    boxes = out.boxes.clone()
    boxes[0, 0, 3, BoxIndex.CX] += 0.4  # 0.4 m lateral error on the car
    boxes[0, 0, 3, BoxIndex.VY] += 1.0  # 1 m/s, code weight 0.2
    cfg = DetectionLossConfig()
    terms, _ = detection_loss(DetectionOutput(out.queries, out.logits, boxes), batch, cfg)
    assert set(terms) == {"det_cls", "det_bbox"}
    assert float(terms["det_bbox"]) == pytest.approx(cfg.bbox_weight * (0.4 + 0.2) / 2)


def test_padding_is_never_a_target():
    batch = make_batch([[CAR_AHEAD, PED_LEFT_NO_VELOCITY]], max_agents=4)
    # slot 2: a box with a real class but agent_valid False; slot 3: valid but label -1
    batch.agent_label[0, 2] = 0
    batch.agent_center[0, 2] = torch.tensor([3.0, 3.0, 0.0])
    batch.agent_size_wlh[0, 2] = 1.0
    batch.agent_valid[0, 3] = True
    t = detection_targets(batch)
    assert t.agent_index[0].tolist() == [0, 1] and t.num_targets == 2
    _, match = detection_loss(_perfect_output(batch, {0: 3, 1: 1}), batch)
    assert sorted(match.gt_idx[0].tolist()) == [0, 1]


def test_samples_without_gt_give_finite_losses_and_gradients():
    batch = make_batch([[], [CAR_AHEAD]])
    logits = torch.randn(2, 2, NQ, K, requires_grad=True)
    boxes = torch.randn(2, 2, NQ, BOX_CODE_SIZE, requires_grad=True)
    terms, match = detection_loss(DetectionOutput(torch.zeros(2, NQ, 8), logits, boxes), batch)
    assert match.pred_idx[0].numel() == 0 and match.pred_idx[1].numel() == 1
    total = torch.stack(list(terms.values())).sum()
    total.backward()
    assert logits.grad is not None and torch.isfinite(logits.grad).all()
    assert torch.isfinite(total)
    empty = make_batch([[]])
    terms, match = detection_loss(
        DetectionOutput(torch.zeros(1, NQ, 8), logits[:, :1], boxes[:, :1]), empty
    )
    assert match.num_matched == 0 and terms["det_bbox"].item() == 0.0
    assert terms["det_cls"].item() > 0 and torch.isfinite(terms["det_cls"])


@pytest.mark.parametrize(
    ("field", "value"),
    [("cls_weight", -1.0), ("alpha", 1.5), ("code_weights", (1.0,) * 9), ("gamma", -0.5)],
)
def test_invalid_loss_configs_name_the_field(field: str, value: Any):
    with pytest.raises(ValueError, match=field):
        DetectionLossConfig(**{field: value})
