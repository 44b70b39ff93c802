"""A refined trajectory between its knots: sampled finely, checked against the limits.

The QP's trajectory is piecewise constant-jerk: on the interval [t_k, t_k + dt] the jerk per
axis is j_k = (a_{k+1} - a_k) / dt, so position, velocity and acceleration are the cubic,
quadratic and linear polynomials through the knot states. The checks at the knots
(`refine/checks.py`) cannot see what happens in between (speed and curvature are not linear in
time); `between_knot_excess` samples every `step_s` (10 ms) and reports how far past its limit
the worst quantity goes (`ppad bench refine`).
"""

from __future__ import annotations

import numpy as np

from ppad_opt.kinematics import (
    DenseTrajectory,
    KinematicLimits,
    check_kinematics,
    dense_from_states,
)

__all__ = ["between_knot_excess", "sample_between_knots"]


def sample_between_knots(
    xy: np.ndarray, velocity: np.ndarray, accel: np.ndarray, knot_dt_s: float, step_s: float = 0.01
) -> DenseTrajectory:
    """The trajectory of knot states (K, 2) each [m, m/s, m/s^2] every `step_s` [s] (a
    multiple fitting the knot spacing), as a `DenseTrajectory`; the knots are among the
    samples."""
    per = max(1, round(knot_dt_s / step_s))
    tau = knot_dt_s * np.arange(per) / per  # (S,) offsets within an interval
    jerk = np.diff(accel, axis=0) / knot_dt_s  # (K-1, 2)
    t = tau[None, :, None]
    p = (xy[:-1, None] + velocity[:-1, None] * t + accel[:-1, None] * t**2 / 2
         + jerk[:, None] * t**3 / 6)  # fmt: skip
    v = velocity[:-1, None] + accel[:-1, None] * t + jerk[:, None] * t**2 / 2
    a = accel[:-1, None] + jerk[:, None] * t
    fine = [np.concatenate([q.reshape(-1, 2), last[None]]) for q, last in
            ((p, xy[-1]), (v, velocity[-1]), (a, accel[-1]))]  # fmt: skip
    return dense_from_states(fine[0], fine[1], fine[2], knot_dt_s / per)


def between_knot_excess(
    xy: np.ndarray,
    velocity: np.ndarray,
    accel: np.ndarray,
    knot_dt_s: float,
    limits: KinematicLimits,
    step_s: float = 0.01,
) -> float:
    """max over the checked quantities of (peak every `step_s`) / limit - 1, floored at 0: 0.01
    means the worst quantity goes 1% past its limit somewhere between the knots."""
    report = check_kinematics(sample_between_knots(xy, velocity, accel, knot_dt_s, step_s), limits)
    return max(max(report.max_value[q] / report.limit[q] - 1.0, 0.0) for q in report.limit)
