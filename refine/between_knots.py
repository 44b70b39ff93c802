"""A refined trajectory between its knots: sampled finely, checked against the limits.

The QP's trajectory is piecewise constant-jerk: on the interval [t_k, t_k + dt] the jerk per
axis is j_k = (a_{k+1} - a_k) / dt, so position, velocity and acceleration are the cubic,
quadratic and linear polynomials through the knot states. The checks at the knots
(`refine/checks.py`) cannot see what happens in between (speed and curvature are not linear in
time); `between_knot_excess` samples every `step_s` (10 ms) and reports how far past its limit
the worst quantity goes (`ppad bench refine`).
"""

from __future__ import annotations

import functools

import numpy as np

from ppad_opt.kinematics import (
    DenseTrajectory,
    KinematicLimits,
    check_kinematics,
    dense_from_states,
)

__all__ = ["between_knot_excess", "sample_between_knots"]


@functools.lru_cache(maxsize=8)
def _interval_basis(per: int, knot_dt_s: float) -> np.ndarray:
    """(4, 3 per) the polynomial basis at the offsets tau = knot_dt_s i / per, i < per: the
    coefficients (p_k, v_k, a_k, a_{k+1} - a_k) of an interval times it give its positions,
    velocities and accelerations, in that order (read-only)."""
    tau = knot_dt_s * np.arange(per) / per
    one, zero = np.ones(per), np.zeros(per)
    basis = np.block([
        [one, zero, zero],
        [tau, one, zero],
        [tau**2 / 2, tau, one],
        [tau**3 / (6 * knot_dt_s), tau**2 / (2 * knot_dt_s), tau / knot_dt_s],
    ])  # fmt: skip
    basis.setflags(write=False)
    return basis


def sample_between_knots(
    xy: np.ndarray, velocity: np.ndarray, accel: np.ndarray, knot_dt_s: float, step_s: float = 0.01
) -> DenseTrajectory:
    """The trajectory of knot states (K, 2) each [m, m/s, m/s^2] every `step_s` [s] (a
    multiple fitting the knot spacing), as a `DenseTrajectory`; the knots are among the
    samples."""
    per = max(1, round(knot_dt_s / step_s))
    k = xy.shape[0]
    coef = np.stack([xy[:-1], velocity[:-1], accel[:-1], accel[1:] - accel[:-1]], axis=-1)
    fine = (coef @ _interval_basis(per, knot_dt_s)).reshape(k - 1, 2, 3, per)  # (K-1, 2, 3, S)
    states = np.empty((3, (k - 1) * per + 1, 2))
    states[:, :-1] = fine.transpose(2, 0, 3, 1).reshape(3, -1, 2)
    states[0, -1], states[1, -1], states[2, -1] = xy[-1], velocity[-1], accel[-1]
    return dense_from_states(states[0], states[1], states[2], knot_dt_s / per)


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
