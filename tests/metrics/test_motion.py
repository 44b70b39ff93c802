"""minADE / minFDE / miss rate on hand-made forecasts."""

import numpy as np
import pytest

from ppad_opt.metrics import MotionAccumulator, min_ade_fde_mr


def test_min_ade_fde_and_miss_by_hand():
    gt = np.zeros((3, 4, 2))
    valid = np.array([[1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 0, 0]], bool)
    pred = np.zeros((3, 2, 4, 2))
    pred[0, 0, :, 0] = [1, 1, 1, 1]  # ADE 1, FDE 1
    pred[0, 1, :, 0] = [0, 0, 0, 3]  # ADE 0.75, FDE 3 -> min ADE 0.75, min FDE 1 (mode 0)
    pred[1, 0, :, 1] = [2, 4, 9, 9]  # valid steps 1-2: ADE 3, FDE 4 (last valid = step 2)
    pred[1, 1, :, 1] = [5, 5, 0, 0]  # ADE 5, FDE 5
    m = min_ade_fde_mr(pred, gt, valid)
    assert m.counted.tolist() == [True, True, False]
    assert m.min_ade_m[:2] == pytest.approx([0.75, 3.0])
    assert m.min_fde_m[:2] == pytest.approx([1.0, 4.0])
    assert m.best_mode_fde.tolist() == [0, 0, -1]
    assert m.miss.tolist() == [False, True, False]  # 4 m > 2 m
    assert np.isnan(m.min_ade_m[2])
    acc, half = MotionAccumulator(), MotionAccumulator()
    acc.add(m)
    half.merge(acc)
    assert half.result() == pytest.approx(
        {"agents": 2, "min_ade_m": 1.875, "min_fde_m": 2.5, "miss_rate": 0.5}
    )


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="do not match"):
        min_ade_fde_mr(np.zeros((2, 1, 4, 2)), np.zeros((2, 3, 2)), np.ones((2, 3), bool))
