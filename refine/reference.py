"""The tracking reference (the learned plan densified) and linearisation headings.

Planning frame (x right, y forward) [m]; headings [rad] CCW from +x; K knots at 0.1 s.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.kinematics import MIN_SPEED_FOR_HEADING_MPS, DenseTrajectory, densify
from refine.config import RefineConfig
from refine.exceptions import RefineInputError
from refine.inputs import RefineInput

__all__ = ["check_plan_length", "frames", "held_heading", "initial_accel", "tracking_reference"]


def check_plan_length(inp: RefineInput, cfg: RefineConfig) -> None:
    """Raise RefineInputError unless inp.plan_xy has cfg.num_waypoints waypoints."""
    if inp.plan_xy.shape[0] != cfg.num_waypoints:
        raise RefineInputError(
            f"RefineInput.plan_xy: the config expects {cfg.num_waypoints} waypoints "
            f"({cfg.horizon_s} s at {cfg.plan_dt_s} s), got {inp.plan_xy.shape[0]}"
        )


def tracking_reference(inp: RefineInput, cfg: RefineConfig) -> DenseTrajectory:
    """The learned plan densified to cfg.num_knots knots (`ppad_opt.kinematics.densify`).

    Raises RefineInputError when the plan length does not match the config; the plan and the
    ego velocity must be finite (`RefineInput.is_finite`).
    """
    check_plan_length(inp, cfg)
    return densify(inp.plan_xy, inp.ego_velocity_mps, cfg.plan_dt_s, cfg.knot_dt_s)


def initial_accel(inp: RefineInput, cfg: RefineConfig) -> np.ndarray:
    """(2,) [m/s^2] the acceleration knot 0 is pinned to: the measured one (0 if unknown) with
    its component along the velocity clipped to what the car can do: within the (tightened)
    longitudinal limits, and never braking below standstill within one knot (a car at rest
    with a braking reading, e.g. at a red light, does not reverse: that a0 would force an
    impossible first jerk)."""
    a0 = np.zeros(2) if inp.ego_accel_mps2 is None else np.array(inp.ego_accel_mps2)
    v0 = inp.ego_velocity_mps
    speed = float(np.hypot(v0[0], v0[1]))
    heading = float(held_heading(v0[None], np.array([np.pi / 2]))[0])
    t = np.array([np.cos(heading), np.sin(heading)])
    lon = float(a0 @ t)
    scale = 1.0 - cfg.row_margin
    lim = cfg.limits
    lo = max(-scale * lim.max_decel_mps2, -speed / cfg.knot_dt_s)
    clipped = min(max(lon, lo), scale * lim.max_accel_mps2)
    return a0 + (clipped - lon) * t


def held_heading(velocity: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """(K,) heading [rad] of velocity (K, 2) [m/s], held below `MIN_SPEED_FOR_HEADING_MPS`.

    Knots before the first fast-enough one take `fallback` (K,) [rad] (the reference heading).
    """
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    raw = np.arctan2(velocity[:, 1], velocity[:, 0])
    idx = np.where(speed >= MIN_SPEED_FOR_HEADING_MPS, np.arange(speed.shape[0]), -1)
    last = np.maximum.accumulate(idx)
    return np.where(last >= 0, raw[np.maximum(last, 0)], fallback)


def frames(heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangent and left normal (..., 2) of headings (...) [rad]."""
    t = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    n = np.stack([-t[..., 1], t[..., 0]], axis=-1)
    return t, n
