"""Hungarian matching: hand-made optima, brute force on random costs, rectangular and empty
costs, non-finite entries, and the `Match` gather helpers."""

from __future__ import annotations

import itertools

import pytest
import torch

from learned.heads.matching import Match, hungarian_match, match_batch


def _pairs(pred: torch.Tensor, gt: torch.Tensor) -> set[tuple[int, int]]:
    return set(zip(pred.tolist(), gt.tolist(), strict=True))


def test_a_3x3_cost_with_a_known_optimum():
    # the row-wise greedy choice (0 -> 0) is wrong: the optimum 0->1, 1->0, 2->2 costs 3
    cost = torch.tensor([[1.0, 2.0, 9.0], [0.5, 9.0, 9.0], [9.0, 9.0, 0.5]])
    pred, gt = hungarian_match(cost)
    assert pred.dtype == gt.dtype == torch.int64
    assert _pairs(pred, gt) == {(0, 1), (1, 0), (2, 2)}
    assert float(cost[pred, gt].sum()) == pytest.approx(3.0)


def test_more_predictions_than_targets_leaves_the_worst_prediction_out():
    cost = torch.tensor([[5.0, 5.0], [0.0, 3.0], [3.0, 0.0], [1.0, 1.0]])
    pred, gt = hungarian_match(cost)
    assert _pairs(pred, gt) == {(1, 0), (2, 1)}
    assert pred.tolist() == sorted(pred.tolist())


def test_random_5x5_costs_match_the_brute_force_optimum():
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        cost = torch.rand(5, 5, generator=gen, dtype=torch.float64)
        pred, gt = hungarian_match(cost)
        best = min(
            sum(float(cost[i, p]) for i, p in enumerate(perm))
            for perm in itertools.permutations(range(5))
        )
        assert float(cost[pred, gt].sum()) == pytest.approx(best, abs=1e-12)
        assert sorted(gt.tolist()) == list(range(5))


def test_no_targets_gives_empty_indices():
    pred, gt = hungarian_match(torch.zeros(7, 0))
    assert pred.shape == gt.shape == (0,) and pred.dtype == torch.int64


def test_non_finite_costs_do_not_crash_and_are_avoided():
    cost = torch.tensor([[float("nan"), 1.0], [2.0, float("inf")], [3.0, 3.0]])
    pred, gt = hungarian_match(cost.requires_grad_())
    assert _pairs(pred, gt) == {(0, 1), (1, 0)}


def test_a_cost_that_is_not_a_matrix_is_refused():
    with pytest.raises(ValueError, match="cost"):
        hungarian_match(torch.zeros(3))


def test_match_gathers_predictions_and_targets_sample_by_sample():
    costs = [torch.tensor([[9.0, 0.0], [0.0, 9.0], [5.0, 5.0]]), torch.zeros(3, 0)]
    match = match_batch(costs)
    assert match.batch_size == 2 and match.num_matched == 2
    preds = torch.arange(2 * 3 * 4, dtype=torch.float32).view(2, 3, 4)
    targets = [torch.tensor([[10.0], [20.0]]), torch.zeros(0, 1)]
    assert match.batch_index().tolist() == [0, 0]
    torch.testing.assert_close(match.gather_pred(preds), preds[0, [0, 1]])
    torch.testing.assert_close(match.gather_gt(targets), torch.tensor([[20.0], [10.0]]))


def test_match_rejects_inconsistent_index_lists():
    with pytest.raises(ValueError, match="gt_idx"):
        Match((torch.tensor([0, 1]),), (torch.tensor([0]),))
