"""Plausibility bounds of a plans record: numbers that are finite but cannot be a driving scene.

A finite 1e30 waypoint passes the shape and NaN checks yet turns every metric into garbage (an
L2 of 4e28 m). So validation also refuses, naming the field and the index:
- a position more than `MAX_POSITION_M` (1 km) from the ego: plans, refined plans and knots,
  forecast centres and modes, map points (the planning frame is centred on the ego, and a 3 s
  plan at the speed bound reaches 300 m);
- an ego plan step implying more than `MAX_SPEED_MPS` (100 m/s, 360 km/h), the first step
  measured from the ego at (0, 0): plans and refined plans at 0.5 s, the refiner's knots at
  their own spacing;
- a forecast box with a negative width, length or height, or a zero width or length (a zero
  height is allowed: a BEV detector may estimate none).
"""

from __future__ import annotations

import numpy as np

from ppad_opt.plans.parts import Problem

__all__ = [
    "MAX_POSITION_M",
    "MAX_SPEED_MPS",
    "box_size_problems",
    "position_problems",
    "step_speed_problems",
]

MAX_POSITION_M = 1000.0  # [m] farthest plausible point from the ego in the planning frame
MAX_SPEED_MPS = 100.0  # [m/s] fastest plausible ego plan step (360 km/h)


def position_problems(token: str, name: str, xy: np.ndarray) -> list[Problem]:
    """A finite (..., 2) [m] array with a point beyond `MAX_POSITION_M` from the ego (0, 0)."""
    xy = np.asarray(xy, dtype=np.float64)
    if xy.size == 0:
        return []
    dist = np.hypot(xy[..., 0], xy[..., 1])
    if not (dist > MAX_POSITION_M).any():
        return []
    i = np.argwhere(dist > MAX_POSITION_M)[0]
    x, y = xy[tuple(i)]
    reason = (
        f"point {i.tolist()} at ({x:.6g}, {y:.6g}) m is {dist[tuple(i)]:.6g} m from the ego, "
        f"beyond the {MAX_POSITION_M:g} m plausibility bound"
    )
    return [Problem(token, name, reason, "bounds")]


def step_speed_problems(
    token: str, name: str, xy: np.ndarray, dt_s: float, from_origin: bool
) -> list[Problem]:
    """A finite (..., K, 2) [m] path sampled every `dt_s` [s] with a step faster than
    `MAX_SPEED_MPS`; `from_origin`: the path starts after the ego at (0, 0) (the 0.5 s plans),
    else at its first point (the knots)."""
    xy = np.asarray(xy, dtype=np.float64)
    if xy.size == 0:
        return []
    if from_origin:
        xy = np.concatenate([np.zeros((*xy.shape[:-2], 1, 2)), xy], axis=-2)
    step_m = np.linalg.norm(np.diff(xy, axis=-2), axis=-1)
    speed = step_m / dt_s
    if not (speed > MAX_SPEED_MPS).any():
        return []
    i = np.argwhere(speed > MAX_SPEED_MPS)[0]
    k = int(i[-1])  # the step from point k - 1 to k of the given points
    start = "the ego (0, 0)" if from_origin and k == 0 else f"point {k - from_origin}"
    where = f"plan {i[:-1].tolist()}: " if len(i) > 1 else ""
    reason = (
        f"{where}step from {start} to point {k + 1 - from_origin} moves "
        f"{step_m[tuple(i)]:.6g} m in {dt_s:g} s ({speed[tuple(i)]:.6g} m/s, beyond the "
        f"{MAX_SPEED_MPS:g} m/s plausibility bound)"
    )
    return [Problem(token, name, reason, "bounds")]


def box_size_problems(token: str, name: str, size_wlh_m: np.ndarray) -> list[Problem]:
    """A finite (A, 3) [m] width, length, height array with a negative entry or a zero width
    or length."""
    size = np.asarray(size_wlh_m, dtype=np.float64)
    if size.size == 0:
        return []
    bad = size < 0
    bad[..., :2] |= size[..., :2] == 0
    if not bad.any():
        return []
    a, j = np.argwhere(bad)[0].tolist()
    what = ("width", "length", "height")[j]
    reason = f"agent {a} has {what} {size[a, j]:.6g} m (expected width and length > 0, height >= 0)"
    return [Problem(token, name, reason, "bounds")]
