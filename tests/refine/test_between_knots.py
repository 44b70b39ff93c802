"""`refine.between_knots`: the piecewise constant-jerk trajectory between the knots."""

from __future__ import annotations

import numpy as np
import pytest

from ppad_opt.kinematics import KinematicLimits
from refine.between_knots import between_knot_excess, sample_between_knots


def _knots(accel_y: np.ndarray, v0: float = 5.0, dt: float = 0.1) -> tuple[np.ndarray, ...]:
    """Straight along +y: knot states of a piecewise constant-jerk motion with these knot
    accelerations (exact integration)."""
    k = len(accel_y)
    a = np.zeros((k, 2))
    a[:, 1] = accel_y
    v = np.zeros((k, 2))
    p = np.zeros((k, 2))
    v[0, 1] = v0
    for i in range(k - 1):
        j = (a[i + 1, 1] - a[i, 1]) / dt
        v[i + 1, 1] = v[i, 1] + a[i, 1] * dt + j * dt**2 / 2
        p[i + 1, 1] = p[i, 1] + v[i, 1] * dt + a[i, 1] * dt**2 / 2 + j * dt**3 / 6
    return p, v, a


def test_samples_reproduce_the_knots_and_the_constant_jerk_in_between() -> None:
    """Accel 0 -> 2 m/s^2 over one interval: jerk 20 m/s^3 throughout it; the 10 ms samples
    hit the knots exactly and the mid-interval acceleration is 1 m/s^2."""
    p, v, a = _knots(np.array([0.0, 2.0, 2.0]))
    dense = sample_between_knots(p, v, a, 0.1, 0.01)
    assert dense.xy.shape == (21, 2)
    np.testing.assert_allclose(dense.xy[::10], p, atol=1e-12)
    np.testing.assert_allclose(dense.velocity[::10], v, atol=1e-12)
    assert dense.accel[5, 1] == pytest.approx(1.0)
    np.testing.assert_allclose(np.hypot(*dense.jerk[:10].T), 20.0, atol=1e-9)


def test_a_speed_limit_broken_only_between_knots_is_found() -> None:
    """Speed 16.7 m/s at both knots of an interval whose acceleration goes +4 -> -4 m/s^2: the
    speed in the middle is 16.7 + 0.1 m/s, past the limit only between the knots."""
    dt, v0 = 0.1, 16.7
    a = np.array([[0.0, 4.0], [0.0, -4.0]])
    v = np.array([[0.0, v0], [0.0, v0]])  # +4 -> -4 over 0.1 s gains 0 speed in all
    p = np.array([[0.0, 0.0], [0.0, v0 * dt + 4.0 * dt**2 / 2 - 8.0 / dt * dt**3 / 6]])
    limits = KinematicLimits(max_speed_mps=v0 + 1e-9, max_jerk_mps3=1e3, max_accel_mps2=5.0,
                             max_decel_mps2=5.0)  # fmt: skip
    excess = between_knot_excess(p, v, a, dt, limits)
    assert excess == pytest.approx(0.1 / v0, rel=1e-3)  # the mid-interval peak
    at_knots = max(np.hypot(*v.T)) / limits.max_speed_mps - 1.0
    assert at_knots <= 0.0


def test_a_feasible_plan_has_no_excess() -> None:
    p, v, a = _knots(np.array([0.0, 0.5, 1.0, 1.0, 0.5, 0.0]))
    assert between_knot_excess(p, v, a, 0.1, KinematicLimits()) == 0.0
