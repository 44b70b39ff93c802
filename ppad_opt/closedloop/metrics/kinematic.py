"""Kinematic violations of the executed ego trajectory (ours, the open-loop plan checks).

The checks of `ppad_opt.kinematics` (speed, accel, decel, lateral accel, jerk, curvature, yaw
rate against `KinematicLimits`) applied to the executed rear-axle track on its 0.1 s grid:
velocity = speed along the yaw; acceleration = the longitudinal acceleration along the yaw
plus the centripetal speed * yaw rate across it, the yaw rate being the central difference
of the unwrapped yaw (`np.gradient`); `dense_from_states` derives jerk (difference of the
acceleration vectors), heading, curvature and yaw rate from these.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ppad_opt.closedloop.tracks import EgoTrack
from ppad_opt.kinematics import (
    KINEMATIC_QUANTITIES,
    KinematicLimits,
    check_kinematics,
    dense_from_states,
)

__all__ = ["KinematicPeak", "kinematic_peaks"]


@dataclass(frozen=True)
class KinematicPeak:
    """One quantity over the scenario: peak (largest magnitude, in the quantity's unit), the
    limit checked and the number of steps past it."""

    peak: float
    limit: float
    violating_steps: int


def kinematic_peaks(ego: EgoTrack, limits: KinematicLimits) -> dict[str, KinematicPeak]:
    """Quantity (`KINEMATIC_QUANTITIES` order) -> its peak, limit and violating steps."""
    n = len(ego)
    yaw = np.unwrap(ego.yaw)
    yaw_rate = np.gradient(yaw, ego.dt_s) if n > 1 else np.zeros(n)
    t_hat = np.stack([np.cos(ego.yaw), np.sin(ego.yaw)], axis=-1)
    n_hat = np.stack([-t_hat[:, 1], t_hat[:, 0]], axis=-1)
    accel = ego.accel_mps2[:, None] * t_hat + (ego.speed_mps * yaw_rate)[:, None] * n_hat
    dense = dense_from_states(ego.xy, ego.velocity_mps, accel, ego.dt_s)
    report = check_kinematics(dense, limits)
    return {
        q: KinematicPeak(report.max_value[q], report.limit[q], report.violating_knots[q])
        for q in KINEMATIC_QUANTITIES
    }
