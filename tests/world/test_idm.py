"""The Intelligent Driver Model and the lane-change profile, on values derived by hand.

IDM: a_free = a (1 - (v / v0)^4); behind an obstacle a_free - a (s* / s)^2 with
s* = s0 + max(0, v T + v dv / (2 sqrt(a b))).
"""

import math

import numpy as np
import pytest

from ppad_opt.world.idm import (
    IdmParams,
    idm_follow,
    idm_free,
    lane_change_offset,
    lane_change_rate,
    stopping_distance,
)

# a = 1.5, b = 2.0 (the DriverConfig defaults), T = 1.5 s, s0 = 2 m
P = IdmParams(
    desired_speed_mps=0.0,
    headway_s=1.5,
    min_gap_m=2.0,
    max_accel_mps2=1.5,
    comfort_decel_mps2=2.0,
)


def test_free_road_at_desired_speed_is_zero() -> None:
    assert idm_free(12.0, 12.0, P) == pytest.approx(0.0)


def test_free_road_from_standstill_is_max_accel() -> None:
    assert idm_free(0.0, 12.0, P) == pytest.approx(1.5)


def test_free_road_at_half_desired_speed() -> None:
    assert idm_free(6.0, 12.0, P) == pytest.approx(1.5 * (1 - 0.5**4))  # 1.40625


def test_free_road_above_desired_speed_brakes() -> None:
    assert idm_free(24.0, 12.0, P) == pytest.approx(1.5 * (1 - 2.0**4))  # -22.5


def test_standing_still_with_a_huge_gap_is_max_accel() -> None:
    assert idm_follow(0.0, 12.0, 1e6, 0.0, P) == pytest.approx(1.5, abs=1e-9)


def test_standing_at_the_min_gap_behind_a_stopped_car_cancels_the_free_term() -> None:
    """v = 0, gap = s0: s* = s0, so a (1 - 0) - a (s0 / s0)^2 = 0."""
    assert idm_follow(0.0, 12.0, 2.0, 0.0, P) == pytest.approx(0.0)


def test_steady_following_at_the_equilibrium_gap_is_zero() -> None:
    """dv = 0: a (1 - (v/v0)^4) = a (s*/s)^2 at s_eq = (s0 + v T) / sqrt(1 - (v/v0)^4)."""
    v, v0 = 8.0, 12.0
    s_eq = (2.0 + v * 1.5) / math.sqrt(1 - (v / v0) ** 4)
    assert idm_follow(v, v0, s_eq, 0.0, P) == pytest.approx(0.0, abs=1e-12)
    assert idm_follow(v, v0, 0.9 * s_eq, 0.0, P) < 0.0 < idm_follow(v, v0, 1.1 * s_eq, 0.0, P)


def test_closing_on_a_stopped_car_at_the_kinematic_gap_brakes_at_b() -> None:
    """s0 = T = 0, v = v0, lead stopped (dv = v), gap s = v^2 / (2 b): s* = v^2 / (2 sqrt(ab)),
    so (s*/s)^2 = b / a and the acceleration is 0 - a (b / a) = -b exactly."""
    p = IdmParams(0.0, headway_s=0.0, min_gap_m=0.0, max_accel_mps2=1.5, comfort_decel_mps2=2.0)
    v = 10.0
    gap = v * v / (2 * 2.0)  # 25 m
    assert idm_follow(v, v, gap, v, p) == pytest.approx(-2.0)
    # half the gap needs twice the kinematic deceleration: IDM answers -(2 b)^2 / b = -4 b
    assert idm_follow(v, v, gap / 2, v, p) == pytest.approx(-8.0)


def test_closing_on_a_stopped_car_with_the_default_parameters() -> None:
    """v = 10, v0 = 15, dv = 10, s = 40: s* = 2 + 15 + 100 / (2 sqrt 3) = 45.868 m."""
    s_star = 2.0 + 10.0 * 1.5 + 100.0 / (2 * math.sqrt(1.5 * 2.0))
    expected = 1.5 * (1 - (10 / 15) ** 4) - 1.5 * (s_star / 40.0) ** 2
    assert idm_follow(10.0, 15.0, 40.0, 10.0, P) == pytest.approx(expected)
    assert expected == pytest.approx(1.2037 - 1.9724, abs=1e-4)  # free term - interaction


def test_a_faster_leader_only_lowers_s_star_to_s0() -> None:
    """dv < 0 shrinks s* but never below s0 (the max(0, ...) term)."""
    opening = idm_follow(2.0, 12.0, 10.0, -50.0, P)
    assert opening == pytest.approx(idm_free(2.0, 12.0, P) - 1.5 * (2.0 / 10.0) ** 2)


def test_custom_min_gap_overrides_the_drivers() -> None:
    assert idm_follow(0.0, 12.0, 0.3, 0.0, P, s0=0.3) == pytest.approx(0.0)


def test_a_touching_gap_is_clamped_instead_of_dividing_by_zero() -> None:
    assert idm_follow(0.0, 12.0, 0.0, 0.0, P) == pytest.approx(1.5 - 1.5 * (2.0 / 0.05) ** 2)
    assert idm_follow(0.0, 12.0, -3.0, 0.0, P) == idm_follow(0.0, 12.0, 0.0, 0.0, P)


def test_lane_change_offset_endpoints_midpoint_and_clamping() -> None:
    assert lane_change_offset(0.0) == 0.0
    assert lane_change_offset(1.0) == pytest.approx(1.0)
    assert lane_change_offset(0.5) == pytest.approx(0.5)
    assert lane_change_offset(-0.3) == 0.0
    assert lane_change_offset(1.7) == pytest.approx(1.0)


def test_lane_change_offset_is_monotonic_and_point_symmetric() -> None:
    p = np.linspace(0.0, 1.0, 201)
    f = np.array([lane_change_offset(x) for x in p])
    assert np.all(np.diff(f) > 0.0)
    np.testing.assert_allclose(f + f[::-1], 1.0, atol=1e-12)  # f(p) + f(1 - p) = 1


def test_lane_change_rate_is_the_derivative_with_flat_ends() -> None:
    h = 1e-6
    for p in np.linspace(0.05, 0.95, 19):
        numeric = (lane_change_offset(p + h) - lane_change_offset(p - h)) / (2 * h)
        assert lane_change_rate(p) == pytest.approx(numeric, rel=1e-6)
    assert lane_change_rate(0.0) == lane_change_rate(1.0) == 0.0
    assert lane_change_rate(0.5) == pytest.approx(30 / 16)  # the peak, 1.875


def test_stopping_distance() -> None:
    assert stopping_distance(10.0, 2.0) == pytest.approx(25.0)
    assert stopping_distance(0.0, 2.0) == 0.0
    # no deceleration: clamped to 1e-3 m/s^2 instead of dividing by zero
    assert stopping_distance(1.0, 0.0) == pytest.approx(500.0)
