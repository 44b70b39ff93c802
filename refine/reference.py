"""The tracking reference (the learned plan densified) and linearisation headings.

Planning frame (x right, y forward) [m]; headings [rad] CCW from +x; K knots at 0.1 s.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ppad_opt.kinematics import MIN_SPEED_FOR_HEADING_MPS, DenseTrajectory, densify
from refine.config import RefineConfig
from refine.exceptions import RefineInputError
from refine.inputs import RefineInput
from refine.kinematic_rows import lateral_accel_bound

__all__ = [
    "check_plan_length",
    "frames",
    "held_heading",
    "initial_accel",
    "reachable_heading",
    "tracking_reference",
]

_RELEASE_JERK_SHARE = 0.8  # [-] of the jerk limit assumed for releasing a0 (margin: knots)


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
    """(2,) [m/s^2] the acceleration knot 0 is pinned to: the measured one (0 if unknown)
    clipped to what the car can do, so that the first jerk row can hold (it is hard):

    - along the velocity (+y at rest): within the (tightened) longitudinal limits; no more
      braking than a jerk-limited release can end at standstill, a^2 / (2 j) <= v_0 (a car at
      rest with a braking reading, e.g. at a red light, does not reverse), and no more
      acceleration than one can end at the speed limit;
    - across it: within the lateral bound at v_0 (`lateral_accel_bound`, and the yaw rate
      times v_0), so a noisy lateral reading is no impossible turn.
    """
    ax, ay = (0.0, 0.0) if inp.ego_accel_mps2 is None else inp.ego_accel_mps2.tolist()
    vx, vy = inp.ego_velocity_mps.tolist()  # scalars: one vector, no array overhead
    speed = math.hypot(vx, vy)
    heading = math.atan2(vy, vx) if speed >= MIN_SPEED_FOR_HEADING_MPS else math.pi / 2
    tx, ty = math.cos(heading), math.sin(heading)  # tangent; left normal (-ty, tx)
    lon, lat = ax * tx + ay * ty, ay * tx - ax * ty
    scale = 1.0 - cfg.row_margin
    lim = cfg.limits
    jerk = _RELEASE_JERK_SHARE * scale * lim.max_jerk_mps3 * math.cos(math.pi / 8)
    room = max(scale * lim.max_speed_mps - speed, 0.0)
    lo = max(-scale * lim.max_decel_mps2, -math.sqrt(2.0 * jerk * speed))
    hi = min(scale * lim.max_accel_mps2, math.sqrt(2.0 * jerk * room))
    lon = min(max(lon, lo), hi)
    b_lat = min(float(lateral_accel_bound(np.array(speed), cfg)),
                scale * lim.max_yaw_rate_rps * speed)  # fmt: skip
    lat = min(max(lat, -b_lat), b_lat)
    return np.array([lon * tx - lat * ty, lon * ty + lat * tx])


def reachable_heading(
    heading: np.ndarray, speed: np.ndarray, cfg: RefineConfig, margin: float | None = None
) -> np.ndarray:
    """(K,) [rad] `heading` (K,) rate-limited from heading[0] on: from knot to knot it turns
    by at most (1 - margin) min(max_yaw_rate, max_curvature * v_k, max_lat_accel / v_k) * dt
    (margin: the rows', default cfg.row_margin), speed v (K,) [m/s] the linearisation's: the
    velocity direction a car at that speed can reach within the rows. A noisy slow plan
    whose first waypoint lies behind the ego would otherwise point the no-reversing row
    backwards, and a slow one that turns sharply would ask a velocity with no lateral
    acceleration to follow a rotating cone (both infeasible). Within the rate everywhere the
    heading comes back unwrapped (heading[0] plus the wrapped turns)."""
    lim = cfg.limits
    share = 1.0 - (cfg.row_margin if margin is None else margin)
    rates = (lim.max_yaw_rate_rps, lim.max_curvature_per_m, lim.max_lat_accel_mps2)
    return _rate_limited(np.ascontiguousarray(heading, dtype=np.float64),
                         np.ascontiguousarray(speed, dtype=np.float64),
                         rates, share, cfg.knot_dt_s)  # fmt: skip


@numba.njit(cache=True)
def _rate_limited(
    heading: np.ndarray,
    speed: np.ndarray,
    rates: tuple[float, float, float],
    share: float,
    dt: float,
) -> np.ndarray:
    """`reachable_heading` of heading (K,) [rad] at speed (K,) [m/s]; rates: max yaw rate
    [rad/s], curvature [1/m] and lateral acceleration [m/s^2]; share: 1 - margin; dt [s]."""
    yaw_rate, curvature, lat_accel = rates
    k = heading.shape[0]
    step = np.empty(k)  # [rad] the largest turn into each knot
    turn = np.empty(k)  # [rad] the wrapped turn into each knot
    within = True
    for i in range(1, k):
        rate = min(min(yaw_rate, curvature * speed[i]), lat_accel / max(speed[i], 1e-6))
        step[i] = share * rate * dt
        turn[i] = (heading[i] - heading[i - 1] + math.pi) % (2 * math.pi) - math.pi
        within = within and abs(turn[i]) <= step[i]
    out = np.empty(k)
    if k == 0:
        return out
    out[0] = heading[0]
    if within:
        total = 0.0
        for i in range(1, k):
            total += turn[i]
            out[i] = total + heading[0]
        return out
    prev = heading[0]
    for i in range(1, k):
        dev = (heading[i] - prev + math.pi) % (2 * math.pi) - math.pi
        prev += min(max(dev, -step[i]), step[i])
        out[i] = prev
    return out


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
