"""Kinematic peaks of the executed track against `KinematicLimits`."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics.kinematic import kinematic_peaks
from ppad_opt.kinematics import KINEMATIC_QUANTITIES, KinematicLimits
from tests.closedloop.metrics.scenes import DT, ego_track, straight_line

N = 40


def test_constant_speed_straight_track_has_no_violation():
    peaks = kinematic_peaks(ego_track(straight_line(0.0, 0.0, 10.0, N)), KinematicLimits())
    assert list(peaks) == list(KINEMATIC_QUANTITIES)
    assert all(p.violating_steps == 0 for p in peaks.values())
    assert abs(peaks["speed"].peak - 10.0) < 1e-9 and peaks["speed"].limit == 16.7


def test_speeding_and_hard_braking_are_counted_per_step():
    peaks = kinematic_peaks(ego_track(straight_line(0.0, 0.0, 20.0, N)), KinematicLimits())
    assert peaks["speed"].violating_steps == N
    speed = 15.0 - 5.0 * DT * np.arange(25)  # 5 m/s2 > the 4.05 decel limit, down to 3 m/s
    xy = np.stack([np.cumsum(speed) * DT, np.zeros(25)], axis=-1)
    braking = kinematic_peaks(ego_track(xy, speed=speed, accel=-5.0), KinematicLimits())
    assert braking["decel"].violating_steps == 25 and abs(braking["decel"].peak - 5.0) < 1e-9


def test_constant_turn_gives_its_yaw_rate_and_curvature():
    omega, v = 0.5, 8.0
    yaw = omega * DT * np.arange(N)
    xy = np.stack([16.0 * np.sin(yaw), 16.0 * (1 - np.cos(yaw))], axis=-1)
    peaks = kinematic_peaks(ego_track(xy, yaw=yaw, speed=v), KinematicLimits())
    assert abs(peaks["yaw_rate"].peak - omega) < 1e-9
    assert abs(peaks["curvature"].peak - omega / v) < 1e-9
    assert abs(peaks["lat_accel"].peak - v * omega) < 1e-9
