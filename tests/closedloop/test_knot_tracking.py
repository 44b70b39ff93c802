"""Knot references (the refined plan's poses, speeds and accelerations): the tracker feeds the
acceleration forward through the bicycle's lag, so the executed acceleration is the plan's."""

from __future__ import annotations

import numpy as np
import pytest

from ppad_opt.closedloop.bicycle import BicycleConfig, BicycleState
from ppad_opt.closedloop.lqr import LqrTracker, Reference, TrackerConfig, track

BIKE = BicycleConfig()


def _braking_knots(v0: float, jerk: float) -> Reference:
    """Straight east from the origin: accel ramps from 0 down at `jerk` [m/s^3] (< 0) for 1 s,
    then holds, at 0.1 s knots over 2 s (speeds stay > 0 for v0 = 10)."""
    t = 0.1 * np.arange(21)
    a = np.maximum(jerk * t, jerk * 1.0)
    v = v0 + np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * 0.1)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    return Reference(t, np.stack([x, np.zeros(21)], 1), np.zeros(21), speed_mps=v, accel_mps2=a)


def test_the_executed_acceleration_follows_the_knots() -> None:
    """A 1 s ramp to -4 m/s^2 at 10 m/s: each step runs at the plan's mean acceleration over it
    (within 0.05 m/s^2), so the executed jerk is the plan's 4 m/s^3, not a lag transient; the
    speed stays within 0.05 m/s of the plan."""
    ref = _braking_knots(10.0, -4.0)
    tracker = LqrTracker(TrackerConfig(), BIKE)
    states = track(tracker, BicycleState(0, 0, 0, 10.0, 0.0, 0.0), ref, 0.0, 20, 0.1, BIKE)
    accel = np.array([s.accel_mps2 for s in states])
    speed = np.array([s.speed_mps for s in states])
    mid = np.interp(0.1 * np.arange(20) + 0.05, ref.t_s, ref.accel_mps2)
    assert np.abs(accel[1:] - mid).max() < 0.05
    assert np.abs(np.diff(accel) / 0.1).max() < 4.0 + 0.5
    assert np.abs(speed - np.asarray(ref.speed_mps)).max() < 0.05


def test_the_same_poses_without_knot_speeds_lag_behind() -> None:
    """The control: the poses alone (speed fitted by the LQR's regulator) execute the brake
    with a lag transient of larger acceleration error."""
    knots = _braking_knots(10.0, -4.0)
    poses = Reference(knots.t_s, knots.xy, knots.yaw)
    tracker = LqrTracker(TrackerConfig(), BIKE)
    states = track(tracker, BicycleState(0, 0, 0, 10.0, 0.0, 0.0), poses, 0.0, 20, 0.1, BIKE)
    accel = np.array([s.accel_mps2 for s in states])
    mid = np.interp(0.1 * np.arange(20) + 0.05, knots.t_s, knots.accel_mps2)
    assert np.abs(accel[1:] - mid).max() > 0.3


def test_a_reference_with_speeds_needs_accelerations_too() -> None:
    with pytest.raises(ValueError, match="both speed_mps and accel_mps2"):
        Reference(np.array([0.0, 1.0]), np.zeros((2, 2)), np.zeros(2), speed_mps=np.ones(2))
