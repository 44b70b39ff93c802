"""Sigmoid focal loss and its matching cost against values worked out by hand."""

from __future__ import annotations

import math

import pytest
import torch

from learned.heads.focal_loss import focal_cost, sigmoid_focal_loss


def _sig(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def test_two_classes_target_the_second() -> None:
    logits = torch.tensor([[0.0, 2.0]], dtype=torch.float64)
    p0, p1 = _sig(0.0), _sig(2.0)
    expected = 0.75 * p0**2 * -math.log(1 - p0) + 0.25 * (1 - p1) ** 2 * -math.log(p1)
    assert sigmoid_focal_loss(logits, torch.tensor([1])).item() == pytest.approx(expected)


def test_background_makes_every_class_a_negative() -> None:
    logits = torch.tensor([[1.0, -1.0, 0.5]], dtype=torch.float64)
    expected = sum(0.75 * _sig(x) ** 2 * -math.log(1 - _sig(x)) for x in (1.0, -1.0, 0.5))
    assert sigmoid_focal_loss(logits, torch.tensor([3])).item() == pytest.approx(expected)


def test_gamma_zero_alpha_half_is_half_the_binary_cross_entropy() -> None:
    torch.manual_seed(0)
    logits = torch.randn(4, 5, dtype=torch.float64)
    targets = torch.tensor([0, 4, 5, 2])
    onehot = torch.nn.functional.one_hot(targets, 6)[:, :5].to(logits.dtype)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, onehot, reduction="none")
    got = sigmoid_focal_loss(logits, targets, alpha=0.5, gamma=0.0)
    assert torch.allclose(got, 0.5 * bce.sum(-1))


def test_cost_is_lower_for_the_confident_class() -> None:
    logits = torch.tensor([[3.0, -3.0]])
    cost = focal_cost(logits, torch.tensor([0, 1]))
    assert cost.shape == (1, 2) and cost[0, 0] < 0 < cost[0, 1]
    p = _sig(3.0)
    pos = 0.25 * (1 - p) ** 2 * -math.log(p)
    neg = 0.75 * p**2 * -math.log(1 - p)
    assert cost[0, 0].item() == pytest.approx(pos - neg, rel=1e-5)


def test_targets_of_the_wrong_shape_are_refused() -> None:
    with pytest.raises(ValueError, match="targets"):
        sigmoid_focal_loss(torch.zeros(2, 3), torch.zeros(3, dtype=torch.int64))
