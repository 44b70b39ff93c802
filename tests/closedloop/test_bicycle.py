"""The kinematic bicycle on motions whose answers follow by hand, and its limits as properties."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppad_opt.closedloop.bicycle import BicycleConfig, BicycleState, propagate

CFG = BicycleConfig()
DT = 0.1


def drive(state: BicycleState, accel: float, rate: float, steps: int) -> list[BicycleState]:
    out = [state]
    for _ in range(steps):
        out.append(propagate(out[-1], accel, rate, DT, CFG))
    return out


def test_max_steer_reproduces_the_zoe_turning_circle_between_kerbs():
    # rear-axle radius L / tan(delta); the outer front tyre sits half the 1.511 m track outside
    # it and one wheelbase ahead: the kerb-to-kerb diameter is 10.56 m
    rear = CFG.wheelbase_m / math.tan(CFG.max_steer_rad)
    outer_front = math.hypot(rear + 1.511 / 2, CFG.wheelbase_m)
    assert 2 * outer_front == pytest.approx(10.56, abs=0.05)


def test_straight_constant_acceleration_matches_closed_form_distance():
    a, v0, n = 1.5, 4.0, 40  # the delay is at rest: the realised acceleration already equals a
    path = drive(BicycleState(0.0, 0.0, 0.0, v0, a, 0.0), a, 0.0, n)
    t = n * DT
    assert path[-1].x_m == pytest.approx(v0 * t + 0.5 * a * t * t, abs=1e-9)
    assert path[-1].speed_mps == pytest.approx(v0 + a * t, abs=1e-9)
    assert all(s.y_m == 0.0 and s.yaw_rad == 0.0 for s in path)


def test_braking_stops_at_v_squared_over_2a_and_stays_there():
    v0, d = 10.0, 5.0  # stops after 2 s and 10 m
    path = drive(BicycleState(0.0, 0.0, 0.0, v0, -d, 0.0), -d, 0.0, 40)
    assert path[-1].x_m == pytest.approx(v0 * v0 / (2 * d), abs=1e-9)
    assert all(s.speed_mps >= 0.0 for s in path)
    stopped = [s for s in path if s.speed_mps == 0.0]
    assert len(stopped) == 21  # from t = 2.0 s on
    assert all(s.accel_mps2 == 0.0 and s.x_m == path[-1].x_m for s in stopped)


def test_stop_inside_a_step_uses_the_stopping_distance():
    # 0.3 m/s at -5 m/s^2 stops after 0.06 s, 0.009 m: Euler would move v dt = 0.03 m
    s = propagate(BicycleState(0.0, 0.0, 0.0, 0.3, -5.0, 0.0), -5.0, 0.0, DT, CFG)
    assert s.speed_mps == 0.0 and s.x_m == pytest.approx(0.3**2 / 10.0)


def test_constant_steer_drives_the_circle_of_radius_l_over_tan_delta():
    delta, v = 0.2, 5.0
    radius = CFG.wheelbase_m / math.tan(delta)
    path = drive(BicycleState(0.0, 0.0, 0.0, v, 0.0, delta), 0.0, 0.0, 200)
    for s in path:
        assert math.hypot(s.x_m, s.y_m - radius) == pytest.approx(radius, abs=1e-9)
    arc = v * 200 * DT
    assert path[-1].yaw_rad == pytest.approx(math.remainder(arc / radius, 2 * math.pi))


def test_acceleration_delay_is_nuplans_first_order_lag():
    # a' = a + dt / (dt + 0.2) (a_cmd - a) = a + (a_cmd - a) / 3
    path = drive(BicycleState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0), 3.0, 0.0, 5)
    for n, s in enumerate(path):
        assert s.accel_mps2 == pytest.approx(3.0 * (1 - (2 / 3) ** n))


def test_steering_rate_is_realised_at_two_thirds():
    # nuPlan's delay on the angle relative to the current one: g = 0.1 / (0.1 + 0.05) = 2/3
    assert CFG.steer_gain(DT) == pytest.approx(2 / 3)
    s = propagate(BicycleState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0), 0.0, 0.3, DT, CFG)
    assert s.steer_rad == pytest.approx(0.3 * (2 / 3) * DT)


def test_commands_past_the_limits_are_clipped():
    s0 = BicycleState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0)
    s = propagate(s0, 100.0, 100.0, DT, CFG)
    assert s.accel_mps2 == pytest.approx(CFG.max_accel_mps2 / 3)
    assert s.steer_rad == pytest.approx(CFG.max_steer_rate_rps * DT)
    path = drive(s0, -100.0, -100.0, 50)
    assert min(p.steer_rad for p in path) == pytest.approx(-CFG.max_steer_rad)
    assert min(p.accel_mps2 for p in path) >= -CFG.max_decel_mps2


@pytest.mark.parametrize(
    ("accel", "rate", "dt"),
    [(float("nan"), 0.0, DT), (0.0, float("inf"), DT), (0.0, 0.0, 0.0), (0.0, 0.0, -0.1)],
)
def test_bad_commands_or_step_raise(accel, rate, dt):
    with pytest.raises(ValueError, match="propagate"):
        propagate(BicycleState(0.0, 0.0, 0.0, 1.0, 0.0, 0.0), accel, rate, dt, CFG)


@pytest.mark.parametrize(
    "kwargs", [{"wheelbase_m": 0.0}, {"max_steer_rad": 2.0}, {"steer_time_constant_s": -1.0}]
)
def test_bad_config_raises_naming_the_field(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        BicycleConfig(**kwargs)


finite = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(
    speed=st.floats(0.0, 30.0),
    accel=st.floats(-CFG.max_decel_mps2, CFG.max_accel_mps2),
    steer=st.floats(-CFG.max_steer_rad, CFG.max_steer_rad),
    yaw=st.floats(-math.pi, math.pi),
    commands=st.lists(st.tuples(finite, finite), min_size=1, max_size=20),
    dt=st.sampled_from([0.05, 0.1, 0.2]),
)
def test_random_commands_never_break_a_limit_or_reverse(speed, accel, steer, yaw, commands, dt):
    s = BicycleState(0.0, 0.0, yaw, speed, accel, steer)
    for a_cmd, rate_cmd in commands:
        n = propagate(s, a_cmd, rate_cmd, dt, CFG)
        assert n.speed_mps >= 0.0
        assert -CFG.max_decel_mps2 <= n.accel_mps2 <= CFG.max_accel_mps2
        assert abs(n.steer_rad) <= CFG.max_steer_rad
        assert abs(n.steer_rad - s.steer_rad) <= CFG.max_steer_rate_rps * dt + 1e-12
        assert -math.pi <= n.yaw_rad <= math.pi
        mid = s.yaw_rad + 0.5 * math.remainder(n.yaw_rad - s.yaw_rad, 2 * math.pi)
        forward = (n.x_m - s.x_m) * math.cos(mid) + (n.y_m - s.y_m) * math.sin(mid)
        assert forward >= -1e-12  # along the mid-step heading: it never backs up
        assert math.hypot(n.x_m - s.x_m, n.y_m - s.y_m) <= s.speed_mps * dt + 1e-9 + 0.5 * (
            CFG.max_accel_mps2 * dt * dt
        )
        s = n
