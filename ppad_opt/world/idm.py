"""Intelligent Driver Model (Treiber, Hennecke, Helbing 2000) and the lane-change profile."""

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class IdmParams:
    """One driver's IDM parameters: v0 [m/s], T [s], s0 [m], a [m/s^2], b [m/s^2]."""

    desired_speed_mps: float
    headway_s: float
    min_gap_m: float
    max_accel_mps2: float
    comfort_decel_mps2: float
    delta: float = 4.0


def idm_free(v: float, v0: float, p: IdmParams) -> float:
    """Free-road acceleration [m/s^2] towards desired speed v0 (may be below v)."""
    v0 = max(v0, 0.1)
    return p.max_accel_mps2 * (1.0 - (v / v0) ** p.delta)


def idm_follow(
    v: float, v0: float, gap_m: float, dv: float, p: IdmParams, s0: float | None = None
) -> float:
    """Acceleration behind an obstacle gap_m ahead (bumper to bumper) closing at v - v_lead."""
    s0 = p.min_gap_m if s0 is None else s0
    s_star = s0 + max(
        0.0, v * p.headway_s + v * dv / (2.0 * math.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2))
    )
    gap = max(gap_m, 0.05)
    return idm_free(v, v0, p) - p.max_accel_mps2 * (s_star / gap) ** 2


def stopping_distance(v: float, decel: float) -> float:
    """Distance [m] needed to stop from v [m/s] at constant deceleration [m/s^2]."""
    return v * v / (2.0 * max(decel, 1e-3))


def lane_change_offset(progress: float) -> float:
    """Share (0..1) of the lateral shift done at progress (0..1): a quintic with zero
    lateral velocity and acceleration at both ends (minimum-jerk)."""
    p = min(max(progress, 0.0), 1.0)
    return p**3 * (10.0 - 15.0 * p + 6.0 * p * p)


def lane_change_rate(progress: float) -> float:
    """d(lane_change_offset)/d(progress)."""
    p = min(max(progress, 0.0), 1.0)
    return 30.0 * p * p * (1.0 - p) ** 2
