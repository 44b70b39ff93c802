"""The LQR tracker on named scenes with answers worked out by hand, and its bounds as properties.

Measured on these scenes (defaults, steering-delay compensation on unless said): a straight line
is held exactly; a 1 m lateral step overshoots by 0.000 m at 5 m/s and 0.046 m at 10 m/s; a
25 m circle at 6 m/s settles at 0.003 m lateral error; braking from 8 m/s to a stop ends 1.52 m
past it when the braking starts at once and 0.51 m past it after 2 s of cruising (the 1 s
look-ahead sees it coming), replanned every 0.5 s; a 3.5 m lane change at
8 m/s from 31 knots replanned every 0.5 s stays within 0.16 m (0.32 m with nuPlan's
uncompensated steering); a 90 deg turn of radius 10 m at 5 m/s within 0.31 m (0.56 m).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppad_opt.closedloop.bicycle import BicycleConfig, BicycleState, propagate
from ppad_opt.closedloop.lqr import LqrTracker, Reference, TrackerConfig, track

BIKE = BicycleConfig()
DT = 0.1


def line_reference(speed: float, duration_s: float, y_m: float = 0.0) -> Reference:
    t = np.arange(0.0, duration_s + 1e-9, DT)
    return Reference(t, np.stack([speed * t, np.full_like(t, y_m)], -1), np.zeros_like(t))


def drive(ref: Reference, start: BicycleState, steps: int) -> list[BicycleState]:
    return track(LqrTracker(TrackerConfig(), BIKE), start, ref, 0.0, steps, DT, BIKE)


def replanned(plan, start: BicycleState, plans: int, compensate: bool = True) -> list[BicycleState]:
    """Drive as the closed loop does: a new `plan(t0, state)` every 0.5 s, 5 steps each."""
    tracker = LqrTracker(TrackerConfig(steer_delay_compensation=compensate), BIKE)
    states = [start]
    for p in range(plans):
        ref = plan(0.5 * p, states[-1])
        for k in range(5):
            accel, rate = tracker.command(states[-1], 0.5 * p + k * DT, ref)
            states.append(propagate(states[-1], accel, rate, DT, BIKE))
    return states


def lane_change(t: np.ndarray, speed: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """3.5 m to the left over 4 s from t = 1 s (quintic smoothstep), x = speed t: xy, yaw."""
    tau = np.clip((t - 1.0) / 4.0, 0.0, 1.0)
    y = 3.5 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    dy = 3.5 * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / 4.0
    return np.stack([speed * t, y], -1), np.arctan2(dy, speed)


def turn_left(s: np.ndarray, radius: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """10 m along +x, a 90 deg arc of `radius` to the left, then along +y; s: arc length."""
    arc = 0.5 * math.pi * radius
    u = np.clip(s - 10.0, 0.0, arc)
    x = np.where(s < 10.0, s, 10.0 + radius * np.sin(u / radius))
    y = radius * (1 - np.cos(u / radius)) + np.maximum(s - 10.0 - arc, 0.0)
    return np.stack([x, y], -1), u / radius


def distance_to_turn(p: BicycleState, radius: float = 10.0) -> float:
    if p.x_m <= 10.0:
        return abs(p.y_m)
    if p.y_m >= radius:
        return abs(p.x_m - 10.0 - radius)
    return abs(math.hypot(p.x_m - 10.0, p.y_m - radius) - radius)


def test_straight_line_at_constant_speed_is_held_exactly():
    path = drive(line_reference(5.0, 20.0), BicycleState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0), 150)
    assert all(s.y_m == 0.0 and s.steer_rad == 0.0 for s in path)
    assert path[-1].speed_mps == pytest.approx(5.0, abs=1e-6)
    assert path[-1].x_m == pytest.approx(75.0, abs=1e-6)


@pytest.mark.parametrize(("speed", "overshoot_m"), [(5.0, 0.01), (10.0, 0.1)])
def test_one_metre_lateral_step_converges_without_overshooting(speed, overshoot_m):
    ref = line_reference(speed, 40.0, y_m=1.0)
    y = np.array([s.y_m for s in drive(ref, BicycleState(0.0, 0.0, 0.0, speed, 0.0, 0.0), 200)])
    assert y.min() >= 0.0  # never swings the wrong way first
    assert y.max() <= 1.0 + overshoot_m  # measured 1.000 at 5 m/s, 1.046 at 10 m/s
    assert abs(y[-1] - 1.0) < 0.01  # after 20 s


def test_circle_of_radius_25m_at_6mps_settles_within_0_2m():
    radius, speed = 25.0, 6.0
    t = np.arange(0.0, 40.0, DT)
    theta = speed * t / radius
    ref = Reference(t, np.stack([radius * np.sin(theta), radius * (1 - np.cos(theta))], -1), theta)
    start = BicycleState(0.0, 0.0, 0.0, speed, 0.0, math.atan(BIKE.wheelbase_m / radius))
    path = drive(ref, start, 300)
    lateral = [radius - math.hypot(s.x_m, s.y_m - radius) for s in path[-100:]]
    assert max(map(abs, lateral)) < 0.2  # measured 0.003 m over the last 10 s
    assert path[-1].steer_rad == pytest.approx(math.atan(BIKE.wheelbase_m / radius), abs=1e-3)
    assert path[-1].speed_mps == pytest.approx(speed, abs=0.01)


def stop_reference(t: np.ndarray, cruise_s: float) -> np.ndarray:
    """x [m]: 8 m/s for `cruise_s`, then braking at 2 m/s^2 to stand 16 m further from 4 s on."""
    u = np.clip(t - cruise_s, 0.0, 4.0)
    return 8.0 * np.minimum(t, cruise_s) + 8.0 * u - u * u


def test_sudden_braking_reference_stops_within_1_6m_and_never_reverses():
    t = np.arange(0.0, 10.0 + 1e-9, DT)
    s = stop_reference(t, 0.0)  # braking from the first instant: no look-ahead to use
    ref = Reference(t, np.stack([s, np.zeros_like(s)], -1), np.zeros_like(s))
    path = drive(ref, BicycleState(0.0, 0.0, 0.0, 8.0, 0.0, 0.0), 100)
    x = np.array([p.x_m for p in path])
    assert np.all(np.diff(x) >= 0.0) and min(p.speed_mps for p in path) >= 0.0
    assert 16.0 < x[-1] < 16.0 + 1.6  # measured 1.52 m past the stop
    assert path[-1].speed_mps < 0.01


def test_braking_replanned_every_half_second_stops_within_0_6m():
    def plan(t0: float, now: BicycleState) -> Reference:
        t = t0 + 0.5 * np.arange(7)  # the current pose, then 6 waypoints at 0.5 s
        s = stop_reference(t, 2.0)
        s[0] = now.x_m
        return Reference(t, np.stack([s, np.zeros_like(s)], -1), np.zeros_like(s))

    path = replanned(plan, BicycleState(0.0, 0.0, 0.0, 8.0, 0.0, 0.0), 24)
    x = np.array([p.x_m for p in path])
    assert np.all(np.diff(x) >= 0.0) and min(p.speed_mps for p in path) >= 0.0
    assert 32.0 < x[-1] < 32.6  # measured 0.51 m past the stop
    assert path[-1].speed_mps < 0.01


def test_reference_end_holds_its_last_pose():
    ref = line_reference(5.0, 3.0)  # ends at 15 m; held there afterwards
    path = drive(ref, BicycleState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0), 100)
    x = np.array([p.x_m for p in path])
    assert np.all(np.diff(x) >= 0.0)
    assert 15.0 < x[-1] < 15.0 + 0.5  # measured 0.39 m past the last pose
    assert path[-1].speed_mps < 0.01


def lane_change_knots(t0: float, now: BicycleState) -> Reference:
    t = t0 + DT * np.arange(31)
    xy, yaw = lane_change(t)
    return Reference(t, xy, yaw)


def lateral_errors(path: list[BicycleState]) -> np.ndarray:
    xy, yaw = lane_change(DT * np.arange(len(path)))
    dx = np.array([p.x_m for p in path]) - xy[:, 0]
    dy = np.array([p.y_m for p in path]) - xy[:, 1]
    return np.abs(-dx * np.sin(yaw) + dy * np.cos(yaw))


def test_refined_knots_of_a_lane_change_are_tracked_within_0_2m():
    start = BicycleState(0.0, 0.0, 0.0, 8.0, 0.0, 0.0)
    err = lateral_errors(replanned(lane_change_knots, start, 16))
    nuplan = lateral_errors(replanned(lane_change_knots, start, 16, compensate=False))
    assert err.max() < 0.2  # measured 0.16 m
    assert nuplan.max() > err.max() + 0.1  # measured 0.32 m


def test_knots_through_a_10m_turn_stay_within_0_35m_of_the_path():
    def plan(t0: float, now: BicycleState) -> Reference:
        t = t0 + DT * np.arange(31)
        xy, yaw = turn_left(5.0 * t)
        return Reference(t, xy, yaw)

    start = BicycleState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0)
    far = max(map(distance_to_turn, replanned(plan, start, 20)))
    nuplan = max(map(distance_to_turn, replanned(plan, start, 20, compensate=False)))
    assert far < 0.35 and nuplan > 0.5  # measured 0.31 m and 0.56 m


def test_heading_across_plus_minus_pi_is_tracked():
    t = np.arange(0.0, 10.0, DT)  # westbound: yaw flips between pi and -pi
    yaw = np.where(np.arange(t.size) % 2 == 0, math.pi, -math.pi)
    ref = Reference(t, np.stack([-5.0 * t, np.zeros_like(t)], -1), yaw)
    path = drive(ref, BicycleState(0.0, 0.3, -math.pi, 5.0, 0.0, 0.0), 80)
    assert abs(path[-1].y_m) < 0.05 and path[-1].x_m == pytest.approx(-40.0, abs=0.5)


def test_fitted_profiles_of_a_circle_are_its_speed_and_curvature_and_are_cached():
    radius, speed = 20.0, 5.0
    t = np.arange(0.0, 6.0, DT)
    theta = speed * t / radius
    ref = Reference(t, np.stack([radius * np.sin(theta), radius * (1 - np.cos(theta))], -1), theta)
    tracker = LqrTracker(TrackerConfig(), BIKE)
    prof = tracker.profiles(ref)
    assert tracker.profiles(ref) is prof
    # each step turns phi = v dt / R and moves R sin(phi) along the start heading
    phi = speed * DT / radius
    inner = slice(0, t.size - 15)  # the stop at the end rings through the last 1.5 s
    assert np.allclose(prof.speed_mps[inner], radius * math.sin(phi) / DT, atol=1e-4)
    assert np.allclose(prof.curvature_per_m[inner], phi / (radius * math.sin(phi)), atol=1e-4)
    assert np.allclose(prof.speed_mps[t.size + 5 :], 0.0, atol=0.01)  # the held last pose
    other = Reference(ref.t_s, ref.xy, ref.yaw)
    assert tracker.profiles(other) is not prof


@settings(max_examples=60, deadline=None)
@given(
    dx=st.floats(-20.0, 20.0),
    dy=st.floats(-20.0, 20.0),
    dyaw=st.floats(-math.pi, math.pi),
    speed=st.floats(0.0, 25.0),
    steer=st.floats(-BIKE.max_steer_rad, BIKE.max_steer_rad),
    ref_speed=st.floats(0.0, 25.0),
    t=st.floats(0.0, 8.0),
)
def test_commands_stay_within_the_limits(dx, dy, dyaw, speed, steer, ref_speed, t):
    tracker = LqrTracker(TrackerConfig(), BIKE)
    state = BicycleState(dx, dy, dyaw, speed, 0.0, steer)
    accel, rate = tracker.command(state, t, line_reference(ref_speed, 5.0))
    assert -BIKE.max_decel_mps2 <= accel <= BIKE.max_accel_mps2
    assert abs(BIKE.steer_gain(DT) * rate) <= BIKE.max_steer_rate_rps + 1e-12


def test_track_returns_the_start_and_one_state_per_step():
    start = BicycleState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0)
    path = drive(line_reference(5.0, 3.0), start, 7)
    assert len(path) == 8 and path[0] is start


@pytest.mark.parametrize(
    ("t", "xy", "yaw", "match"),
    [
        (np.array([0.0]), np.zeros((1, 2)), np.zeros(1), "K >= 2"),
        (np.array([0.0, 0.5]), np.zeros((3, 2)), np.zeros(2), "xy"),
        (np.array([0.0, 0.5, 0.5]), np.zeros((3, 2)), np.zeros(3), r"t_s\[1\] = 0.5"),
        (np.array([0.0, 0.5]), np.array([[0.0, 0.0], [np.nan, 0.0]]), np.zeros(2), "non-finite"),
    ],
)
def test_bad_reference_raises(t, xy, yaw, match):
    with pytest.raises(ValueError, match=match):
        Reference(t, xy, yaw)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tracking_horizon": 1}, "tracking_horizon"),
        ({"r_lateral": 0.0}, "r weights"),
        ({"q_lateral": (1.0, -1.0, 0.0)}, "q weights"),
        ({"jerk_penalty": 0.0}, "jerk_penalty"),
    ],
)
def test_bad_tracker_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackerConfig(**kwargs)
