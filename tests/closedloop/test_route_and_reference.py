"""The route command and a plan's tracker reference, on hand-made geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppad_opt.closedloop.plan_reference import plan_reference
from ppad_opt.closedloop.route import Route
from ppad_opt.types import Command

# LiDAR frame of an ego at the origin heading +x (map east): LiDAR x = right = map -y,
# LiDAR y = forward = map +x (the nuScenes rig's 90 degree yaw), 0.94 m ahead of the rear axle
G_L = np.array([[0.0, 1.0, 0.0, 0.94], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.84],
                [0.0, 0.0, 0.0, 1.0]])  # fmt: skip


def _route_turning(right: bool) -> Route:
    """20 m east, then a quarter circle of radius 10 m to the right (south) or left."""
    straight = np.stack([np.linspace(0, 20, 41), np.zeros(41)], axis=1)
    a = np.linspace(0, math.pi / 2, 40)[1:]
    sign = -1.0 if right else 1.0
    arc = np.stack([20 + 10 * np.sin(a), sign * 10 * (1 - np.cos(a))], axis=1)
    return Route(np.concatenate([straight, arc]))


@pytest.mark.parametrize(("right", "expected"), [(True, Command.RIGHT), (False, Command.LEFT)])
def test_the_command_turns_with_the_route_ahead(right: bool, expected: Command) -> None:
    """From x = 10 m at 8 m/s the 3 s look-ahead is 24 m along the route: 14 m into the arc
    (of 15.7 m), about 7 m to the side (threshold 2 m). At 1 m/s from x = 0 it is 3 m ahead,
    still on the straight."""
    route = _route_turning(right)
    at_10 = G_L.copy()
    at_10[0, 3] = 10.94
    assert route.command(at_10, 8.0, 3.0, 2.0) is expected
    assert route.command(G_L, 1.0, 3.0, 2.0) is Command.STRAIGHT  # 3 m ahead: still straight


def test_a_stopped_ego_looks_at_least_a_metre_ahead() -> None:
    route = Route(np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]))
    assert route.command(G_L, 0.0, 3.0, 2.0) is Command.STRAIGHT
    assert route.length_m == pytest.approx(1.0)


def test_plan_reference_of_a_straight_plan_is_the_rear_axle_path() -> None:
    """A plan 5 m per 0.5 s straight ahead (LiDAR y): rear-axle points 0.94 m behind the
    LiDAR points on the map's x axis, heading 0, times t0 + 0.5 k."""
    plan = np.stack([np.zeros(6), 5.0 * np.arange(1, 7)], axis=1)
    ref = plan_reference(plan, 0.5, G_L, 2.0, np.zeros(2), 0.0, 0.94)
    np.testing.assert_allclose(ref.t_s, 2.0 + 0.5 * np.arange(7))
    np.testing.assert_allclose(ref.xy[:, 0], 5.0 * np.arange(7), atol=1e-12)
    np.testing.assert_allclose(ref.xy[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.yaw, 0.0, atol=1e-12)


def test_plan_reference_of_a_standing_plan_keeps_the_heading() -> None:
    ref = plan_reference(np.zeros((6, 2)), 0.5, G_L, 0.0, np.zeros(2), 0.3, 0.94)
    np.testing.assert_allclose(ref.yaw, 0.3)
    # the LiDAR stays where it is: the rear axle 0.94 m behind it along the kept heading
    lidar = np.array([0.94, 0.0])
    back = lidar - 0.94 * np.array([math.cos(0.3), math.sin(0.3)])
    np.testing.assert_allclose(ref.xy[1:], np.broadcast_to(back, (6, 2)))


def test_a_creeping_plan_with_sideways_noise_keeps_the_heading() -> None:
    """A plan that creeps 4 cm forward with 6 cm of sideways noise: every step is far below
    the heading step (0.2 m), so every point keeps the ego's heading and its rear axle stays
    within centimetres of the current one (a heading from the noise would swing the rear axle
    by up to 2 x 0.94 m)."""
    plan = np.array([[0.06, 0.02], [-0.05, 0.03], [0.06, 0.04], [0.0, 0.04], [0.05, 0.04],
                     [-0.06, 0.04]])  # fmt: skip
    ref = plan_reference(plan, 0.5, G_L, 0.0, np.zeros(2), 0.0, 0.94)
    np.testing.assert_allclose(ref.yaw, 0.0)
    assert np.hypot(*ref.xy.T).max() < 0.1


def test_a_plan_point_behind_the_ego_does_not_turn_it_around() -> None:
    plan = np.stack([np.zeros(6), np.array([-0.5, -1.0, 2.0, 4.0, 6.0, 8.0])], axis=1)
    ref = plan_reference(plan, 0.5, G_L, 0.0, np.zeros(2), 0.0, 0.94)
    np.testing.assert_allclose(ref.yaw, 0.0, atol=1e-12)
