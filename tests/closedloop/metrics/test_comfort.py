"""C: nuPlan's six comfort bounds on Savitzky-Golay derivatives of the rear-axle states."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics import MetricsConfig
from ppad_opt.closedloop.metrics.comfort import comfort_values, ego_is_comfortable
from tests.closedloop.metrics.scenes import DT, ego_track, straight_line

CFG = MetricsConfig()
N = 60


def test_smooth_constant_speed_track_is_comfortable():
    score, within = ego_is_comfortable(ego_track(straight_line(0.0, 0.0, 10.0, N)), CFG)
    assert score == 1.0 and all(within.values())


def test_six_metres_per_second_squared_brake_is_not():
    speed = np.maximum(15.0 - 6.0 * DT * np.arange(N), 0.0)
    accel = np.where(speed > 0, -6.0, 0.0)
    xy = np.stack([np.cumsum(speed) * DT, np.zeros(N)], axis=-1)
    score, within = ego_is_comfortable(ego_track(xy, speed=speed, accel=accel), CFG)
    assert score == 0.0 and not within["lon_accel"]


def test_constant_turn_gives_its_yaw_rate_and_centripetal_acceleration():
    omega, v = 0.5, 8.0  # rad/s, m/s: a 16 m radius, 4 m/s2 centripetal
    yaw = omega * DT * np.arange(N)
    xy = np.stack([16.0 * np.sin(yaw), 16.0 * (1 - np.cos(yaw))], axis=-1)
    values = comfort_values(ego_track(xy, yaw=yaw, speed=v))
    np.testing.assert_allclose(values["yaw_rate"], omega, atol=1e-9)
    np.testing.assert_allclose(values["lat_accel"], v * omega, atol=1e-9)
    np.testing.assert_allclose(values["yaw_accel"], 0.0, atol=1e-9)
    assert ego_is_comfortable(ego_track(xy, yaw=yaw, speed=v), CFG)[0] == 1.0
    fast = 1.2 * DT * np.arange(N)  # 1.2 rad/s > 0.95
    assert not ego_is_comfortable(ego_track(xy, yaw=fast, speed=v), CFG)[1]["yaw_rate"]
