"""A plan in the planning frame -> the trajectory the tracker follows (rear axle, map frame).

Plans are LiDAR-origin waypoints in the LiDAR frame of the planning step (x right, y forward
[m]), waypoint k at (k + 1) dt_s. They are moved into the map frame with the record's
global_from_lidar, given the heading of their path, and shifted back to the rear axle along
that heading (the LiDAR sits `lidar_ahead_m` ahead of it). The heading of a point is the
direction from the last point where the heading changed (the current LiDAR position at first)
once the path has moved `HEADING_STEP_M` from it, and it is kept otherwise, and kept too when
that direction points backwards (more than 90 degrees off: the ego does not reverse). So a
creeping or standing plan, whose steps are centimetres of noise, keeps the ego's heading. The
reference starts at the current pose at t0.
"""

from __future__ import annotations

import math

import numpy as np

from ppad_opt.closedloop.lqr import Reference
from ppad_opt.geometry import transform_points

__all__ = ["HEADING_STEP_M", "plan_reference"]

HEADING_STEP_M = 0.2  # [m] movement that sets a new heading (the refine layer's threshold)


def _path_heading(world: np.ndarray, origin: np.ndarray, yaw: float) -> np.ndarray:
    """(T,) headings [rad] of the points (T, 2) of a path from `origin` (module docstring),
    continuous with `yaw` (no 2 pi jumps)."""
    out = np.empty(len(world))
    anchor, h = np.asarray(origin, dtype=np.float64), float(yaw)
    for k, p in enumerate(world):
        d = p - anchor
        if math.hypot(d[0], d[1]) >= HEADING_STEP_M:
            new = math.atan2(d[1], d[0])
            turn = math.remainder(new - h, 2 * math.pi)
            if abs(turn) < math.pi / 2:
                h, anchor = h + turn, p
        out[k] = h
    return out


def plan_reference(
    plan_xy: np.ndarray,
    dt_s: float,
    global_from_lidar: np.ndarray,
    t0_s: float,
    rear_xy: np.ndarray,
    yaw: float,
    lidar_ahead_m: float,
    speed_mps: np.ndarray | None = None,
    accel_mps2: np.ndarray | None = None,
) -> Reference:
    """The tracker's Reference of a plan (T, 2) [m] whose step k is at t0 + (k + 1) dt_s.

    global_from_lidar: (4, 4) of the planning step; rear_xy (2,) / yaw: the current rear-axle
    pose (the reference's first point) [m, rad]; lidar_ahead_m: LiDAR origin ahead of the rear
    axle [m]; speed_mps / accel_mps2: optional (T + 1,) longitudinal speed and acceleration at
    t0, t0 + dt_s, ... (a dynamically feasible plan's, tracked as given: `lqr.Reference`).
    """
    plan = np.asarray(plan_xy, dtype=np.float64)
    pts = np.concatenate([plan, np.zeros((len(plan), 1))], axis=1)
    world = transform_points(global_from_lidar, pts)[:, :2]
    heading = _path_heading(world, global_from_lidar[:2, 3], yaw)
    rear = world - lidar_ahead_m * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    t = t0_s + dt_s * np.arange(len(plan) + 1)
    return Reference(
        t_s=t,
        xy=np.concatenate([np.asarray(rear_xy, dtype=np.float64)[None], rear]),
        yaw=np.concatenate([[yaw], heading]),
        speed_mps=None if speed_mps is None else np.asarray(speed_mps, dtype=np.float64),
        accel_mps2=None if accel_mps2 is None else np.asarray(accel_mps2, dtype=np.float64),
    )
