"""`stable_atan2.atan2`: libm's atan2 elementwise, whatever the layout of its arguments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppad_opt.data.stable_atan2 import atan2


def test_exact_values_and_signed_zeros() -> None:
    y = np.array([[0.0, 1.0, -1.0], [-0.0, -0.0, 0.0]])
    x = np.array([[-1.0, 0.0, 0.0], [-1.0, 1.0, 1.0]])
    got = atan2(y, x)
    np.testing.assert_array_equal(got, [[np.pi, np.pi / 2, -np.pi / 2], [-np.pi, 0.0, 0.0]])
    assert np.signbit(got[1, 1]) and not np.signbit(got[1, 2])


def test_strided_inputs_give_libm_values_in_their_shape() -> None:
    xyz = np.random.default_rng(0).normal(size=(4, 5, 3))
    got = atan2(xyz[..., 1], xyz[..., 0])
    assert got.shape == (4, 5) and got.dtype == np.float64
    for i, j in np.ndindex(4, 5):
        assert got[i, j] == math.atan2(xyz[i, j, 1], xyz[i, j, 0])


def test_shape_mismatch_is_refused() -> None:
    with pytest.raises(ValueError, match=r"y has shape \(2, 3\), x has shape \(3,\)"):
        atan2(np.zeros((2, 3)), np.ones(3))
