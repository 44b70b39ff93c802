"""Kinematic checks of a plan, on the plan densified to 0.1 s (METRICS.md, REFINE.md).

numpy/scipy/numba only: the refine layer imports this module (never import torch here). The
per-knot loops (held heading, along-heading accelerations, curvature, yaw rate; the checked
magnitudes, their peaks and violation counts) run in numba kernels, bitwise equal to the numpy
expressions they replace; `np.arctan2` and the curvature's cube stay in numpy (its SIMD loops
round differently from the libm calls numba makes), and so does a NaN peak.

Densification (REFINE.md "Densify"): the 6 waypoints at 0.5 s plus the current ego position
(0, 0) at t = 0 are interpolated per axis by a cubic spline in time with a clamped start
(x'(0) = the current ego velocity v0) and a not-a-knot far end, then sampled every
``knot_dt_s`` (31 knots over 3 s). From the spline:

- velocity v = x', acceleration a = x'', jerk j = x''' (piecewise constant per 0.5 s interval);
- speed |v|; heading = atan2(v_y, v_x) where |v| >= ``MIN_SPEED_FOR_HEADING_MPS``, otherwise the
  previous knot's heading (+y = pi/2, straight ahead in the planning frame, before the first
  moving knot);
- longitudinal acceleration a . t_hat and lateral acceleration a . n_hat, with t_hat the heading
  unit vector and n_hat its left normal (lateral > 0 = accelerating to the left);
- curvature kappa = (v_x a_y - v_y a_x) / |v|^3 where |v| >= 0.5 m/s, else 0 (left turns > 0);
- yaw rate = kappa * speed [rad/s].

All positions are in the planning frame (LiDAR_TOP at t0: x right, y forward) [m], times [s].
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numba
import numpy as np
from scipy.interpolate import CubicSpline

__all__ = [
    "KINEMATIC_QUANTITIES",
    "MIN_SPEED_FOR_HEADING_MPS",
    "DenseTrajectory",
    "KinematicLimits",
    "KinematicReport",
    "check_kinematics",
    "dense_from_states",
    "densify",
    "kinematic_values",
    "unit_tangents",
]

MIN_SPEED_FOR_HEADING_MPS = 0.5  # [m/s] below it heading is held and curvature is 0 (brief)

# Checked quantities, in report order; each maps to one `KinematicLimits` field.
KINEMATIC_QUANTITIES: tuple[str, ...] = (
    "speed",
    "accel",
    "decel",
    "lat_accel",
    "jerk",
    "curvature",
    "yaw_rate",
)


@dataclass(frozen=True)
class KinematicLimits:
    """Limits a plan is checked against; all magnitudes (>= 0).

    Defaults are urban-driving comfort / vehicle limits. The nuPlan ones come from
    nuplan-devkit `ego_is_comfortable` (`planning/metrics/evaluation_metrics/common/`).
    """

    max_speed_mps: float = 16.7  # [m/s] 60 km/h: a 50 km/h urban limit plus margin (ours)
    max_accel_mps2: float = 2.40  # [m/s^2] nuPlan max_lon_accel
    max_decel_mps2: float = 4.05  # [m/s^2] nuPlan min_lon_accel = -4.05
    max_lat_accel_mps2: float = 4.89  # [m/s^2] nuPlan max_abs_lat_accel
    max_jerk_mps3: float = 8.37  # [m/s^3] |jerk vector|, nuPlan max_abs_mag_jerk
    max_curvature_per_m: float = 0.2  # [1/m] 5 m turning radius ~ tan(30 deg) / 2.588 m (Zoe)
    max_yaw_rate_rps: float = 0.95  # [rad/s] nuPlan max_abs_yaw_rate

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not value > 0:
                raise ValueError(f"KinematicLimits.{f.name}: expected > 0, got {value}")

    def as_dict(self) -> dict[str, float]:
        """Quantity name (`KINEMATIC_QUANTITIES`) -> limit."""
        return {
            "speed": self.max_speed_mps,
            "accel": self.max_accel_mps2,
            "decel": self.max_decel_mps2,
            "lat_accel": self.max_lat_accel_mps2,
            "jerk": self.max_jerk_mps3,
            "curvature": self.max_curvature_per_m,
            "yaw_rate": self.max_yaw_rate_rps,
        }


@dataclass(frozen=True)
class DenseTrajectory:
    """A plan densified to K knots (K = 31 for 3 s at 0.1 s), planning frame.

    t: (K,) [s] from 0; xy: (K, 2) [m] (xy[0] = (0, 0)); velocity: (K, 2) [m/s];
    accel: (K, 2) [m/s^2]; jerk: (K, 2) [m/s^3]; heading: (K,) [rad] CCW from +x;
    speed: (K,) [m/s]; lon_accel, lat_accel: (K,) [m/s^2]; curvature: (K,) [1/m];
    yaw_rate: (K,) [rad/s].
    """

    t: np.ndarray
    xy: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    jerk: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    lon_accel: np.ndarray
    lat_accel: np.ndarray
    curvature: np.ndarray
    yaw_rate: np.ndarray

    def __post_init__(self) -> None:
        k = self.t.shape[0]
        for name in ("xy", "velocity", "accel", "jerk"):
            if getattr(self, name).shape != (k, 2):
                raise ValueError(f"DenseTrajectory.{name}: expected ({k}, 2)")
        for name in ("heading", "speed", "lon_accel", "lat_accel", "curvature", "yaw_rate"):
            if getattr(self, name).shape != (k,):
                raise ValueError(f"DenseTrajectory.{name}: expected ({k},)")


def unit_tangents(heading: np.ndarray) -> np.ndarray:
    """(K, 2) unit tangents (cos, sin) of headings (K,) [rad], written in place of a stack."""
    t = np.empty((heading.shape[0], 2))
    np.cos(heading, out=t[:, 0])
    np.sin(heading, out=t[:, 1])
    return t


@numba.njit(cache=True)
def _along_heading_kernel(
    velocity: np.ndarray, accel: np.ndarray, speed: np.ndarray, raw: np.ndarray, cube: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(heading [rad], lon_accel, lat_accel [m/s^2], curvature [1/m], yaw_rate [rad/s]), each
    (K,), from velocity [m/s], accel [m/s^2] (K, 2), speed |v| (K,), raw = atan2(v_y, v_x)
    (K,) and cube = max(speed, MIN_SPEED_FOR_HEADING_MPS)^3 (K,)."""
    k = speed.shape[0]
    heading, lon, lat = np.empty(k), np.empty(k), np.empty(k)
    curvature, yaw_rate = np.empty(k), np.empty(k)
    held = math.pi / 2  # +y until the first knot fast enough for a heading
    for i in range(k):
        if speed[i] >= MIN_SPEED_FOR_HEADING_MPS:  # False for NaN: the heading is held
            held = raw[i]
        heading[i] = held
        c, s = math.cos(held), math.sin(held)
        ax, ay = accel[i, 0], accel[i, 1]
        lon[i] = ax * c + ay * s
        lat[i] = ay * c - ax * s
        kappa = 0.0
        if not speed[i] < MIN_SPEED_FOR_HEADING_MPS:  # NaN speed: NaN curvature
            kappa = (velocity[i, 0] * ay - velocity[i, 1] * ax) / cube[i]
        curvature[i] = kappa
        yaw_rate[i] = kappa * speed[i]
    return heading, lon, lat, curvature, yaw_rate


def _along_heading(
    velocity: np.ndarray, accel: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(speed, heading, lon_accel, lat_accel, curvature, yaw_rate), each (K,), of velocities and
    accelerations (K, 2) (module docstring for the definitions).

    Raises ValueError unless both are (K, 2)."""
    if velocity.ndim != 2 or velocity.shape[1] != 2 or accel.shape != velocity.shape:
        raise ValueError(
            f"velocity, accel: expected (K, 2) each, got {velocity.shape}, {accel.shape}"
        )
    vx, vy = velocity[:, 0], velocity[:, 1]
    speed = np.hypot(vx, vy)
    cube = np.maximum(speed, MIN_SPEED_FOR_HEADING_MPS) ** 3
    return speed, *_along_heading_kernel(velocity, accel, speed, np.arctan2(vy, vx), cube)


@functools.lru_cache(maxsize=16)
def _spline_operator(n: int, dt_s: float, knot_dt_s: float) -> tuple[np.ndarray, ...]:
    """Four (K, T + 1) maps from (v0, p_1..p_T) to position, velocity, acceleration and jerk
    at the knots: the clamped / not-a-knot spline of `densify` applied once to unit data (it
    is linear in its data), so densifying is four small matrix products."""
    t_way = dt_s * np.arange(n + 1)
    k = round(n * dt_s / knot_dt_s) + 1
    t = np.linspace(0.0, n * dt_s, k)
    eye = np.eye(n + 1)
    pts = np.vstack([np.zeros((1, n + 1)), eye[1:]])  # column j >= 1: p_j = 1, the rest 0
    end_bc = "not-a-knot" if n >= 3 else (2, np.zeros(n + 1))  # not-a-knot needs 4 points
    spline = CubicSpline(t_way, pts, axis=0, bc_type=((1, eye[0]), end_bc))
    # the third derivative is piecewise constant; at a breakpoint take the interval that
    # starts there, and the last interval's value at the end point.
    ops = (spline(t), spline(t, 1), spline(t, 2), spline(np.minimum(t + 1e-9, t[-1] - 1e-9), 3))
    for o in ops:
        o.setflags(write=False)
    return ops


def densify(
    plan_xy: np.ndarray, v0_xy: np.ndarray, dt_s: float = 0.5, knot_dt_s: float = 0.1
) -> DenseTrajectory:
    """Densify a plan to knots every `knot_dt_s` (module docstring for the construction).

    plan_xy: (T, 2) absolute waypoints [m] at t = dt_s, 2 dt_s, ..., T dt_s (planning frame);
    v0_xy: (2,) current ego velocity [m/s] (planning frame), the spline's start slope.
    Returns K = round(T dt_s / knot_dt_s) + 1 knots from t = 0 to T dt_s inclusive.
    Raises ValueError on bad shapes, non-finite values or non-positive time steps.
    """
    plan = np.asarray(plan_xy, dtype=np.float64)
    v0 = np.asarray(v0_xy, dtype=np.float64)
    if plan.ndim != 2 or plan.shape[1] != 2 or plan.shape[0] < 1:
        raise ValueError(f"densify: plan_xy must be (T >= 1, 2), got {plan.shape}")
    if v0.shape != (2,):
        raise ValueError(f"densify: v0_xy must be (2,), got {v0.shape}")
    if not (np.isfinite(plan).all() and np.isfinite(v0).all()):
        raise ValueError("densify: plan_xy and v0_xy must be finite")
    if not (dt_s > 0 and knot_dt_s > 0):
        raise ValueError(f"densify: dt_s and knot_dt_s must be > 0, got {dt_s}, {knot_dt_s}")
    n = plan.shape[0]
    k = round(n * dt_s / knot_dt_s) + 1
    t = np.linspace(0.0, n * dt_s, k)
    data = np.vstack([v0[None], plan])  # (T + 1, 2): the spline is linear in (v0, plan)
    xy, vel, acc, jerk = (op @ data for op in _spline_operator(n, float(dt_s), float(knot_dt_s)))
    speed, heading, lon, lat, curvature, yaw_rate = _along_heading(vel, acc)
    return DenseTrajectory(
        t=t,
        xy=xy,
        velocity=vel,
        accel=acc,
        jerk=jerk,
        heading=heading,
        speed=speed,
        lon_accel=lon,
        lat_accel=lat,
        curvature=curvature,
        yaw_rate=yaw_rate,
    )


def dense_from_states(
    xy: np.ndarray, velocity: np.ndarray, accel: np.ndarray, dt_s: float
) -> DenseTrajectory:
    """`DenseTrajectory` of piecewise-jerk states (K, 2) each (the QP's): jerk_k =
    (a_{k+1} - a_k) / dt (the last knot repeats the last interval's), the other quantities
    as `densify` defines them (the refiner's
    trajectory: `refine.RefineResult` xy / velocity_mps / accel_mps2)."""
    k = xy.shape[0]
    jerk = np.empty_like(accel)
    if k > 1:
        np.subtract(accel[1:], accel[:-1], out=jerk[:-1])
        jerk[:-1] /= dt_s
        jerk[-1] = jerk[-2]
    else:
        jerk[:] = 0.0
    speed, heading, lon, lat, curvature, yaw_rate = _along_heading(velocity, accel)
    return DenseTrajectory(
        t=dt_s * np.arange(k),
        xy=xy,
        velocity=velocity,
        accel=accel,
        jerk=jerk,
        heading=heading,
        speed=speed,
        lon_accel=lon,
        lat_accel=lat,
        curvature=curvature,
        yaw_rate=yaw_rate,
    )


@dataclass(frozen=True)
class KinematicReport:
    """Per-quantity checks of one dense trajectory (keys: `KINEMATIC_QUANTITIES`).

    max_value: the largest magnitude over the knots (speed |v|, accel max(a_lon, 0), decel
    max(-a_lon, 0), lat_accel |a_lat|, jerk |j|, curvature |kappa|, yaw_rate |omega|), in the
    quantity's unit; limit: the limit checked; excess: max(max_value - limit, 0), how far past
    the limit; violating_knots: number of knots past the limit.
    """

    max_value: dict[str, float]
    limit: dict[str, float]
    excess: dict[str, float]
    violating_knots: dict[str, int]

    @property
    def violated(self) -> dict[str, bool]:
        """Quantity -> whether any knot is past its limit."""
        return {q: n > 0 for q, n in self.violating_knots.items()}

    @property
    def any_violation(self) -> bool:
        return any(n > 0 for n in self.violating_knots.values())


@numba.njit(cache=True)
def _magnitudes(
    speed: np.ndarray,
    lon: np.ndarray,
    lat: np.ndarray,
    jerk: np.ndarray,
    curvature: np.ndarray,
    yaw_rate: np.ndarray,
) -> np.ndarray:
    """(7, K) magnitudes in `KINEMATIC_QUANTITIES` order of a trajectory's speed, lon / lat
    accel, curvature, yaw rate (K,) and jerk (K, 2), in their units; NaN stays NaN."""
    values = np.empty((7, speed.shape[0]))
    for i in range(speed.shape[0]):
        a = lon[i]
        values[0, i] = speed[i]
        values[1, i] = a if a > 0.0 or a != a else 0.0  # np.maximum(a, 0.0)
        values[2, i] = -a if -a > 0.0 or a != a else 0.0
        values[3, i] = abs(lat[i])
        values[4, i] = math.hypot(jerk[i, 0], jerk[i, 1])
        values[5, i] = abs(curvature[i])
        values[6, i] = abs(yaw_rate[i])
    return values


@numba.njit(cache=True)
def _peaks(values: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(peak, over), each (Q,), of magnitudes (Q, K): the largest (0 for K = 0; a NaN when any
    is NaN) and how many are strictly above bound (Q,)."""
    q, k = values.shape
    peak, over = np.zeros(q), np.zeros(q, dtype=np.int64)
    for j in range(q):
        for i in range(k):
            v = values[j, i]
            over[j] += v > bound[j]
            if not (peak[j] > v or peak[j] != peak[j]):  # NaN sticks
                peak[j] = v
    return peak, over


def _value_rows(dense: DenseTrajectory) -> np.ndarray:
    """(7, K) the magnitudes `check_kinematics` compares, in `KINEMATIC_QUANTITIES` order."""
    return _magnitudes(
        dense.speed, dense.lon_accel, dense.lat_accel, dense.jerk, dense.curvature, dense.yaw_rate
    )


def kinematic_values(dense: DenseTrajectory) -> dict[str, np.ndarray]:
    """Quantity -> (K,) non-negative magnitudes that `check_kinematics` compares to limits."""
    return dict(zip(KINEMATIC_QUANTITIES, _value_rows(dense), strict=True))


def check_kinematics(dense: DenseTrajectory, limits: KinematicLimits) -> KinematicReport:
    """Compare every quantity of `dense` with `limits` (strictly greater = violation)."""
    lim = limits.as_dict()
    bound = np.array([lim[q] for q in KINEMATIC_QUANTITIES])
    values = _value_rows(dense)  # (7, K)
    peak, over = _peaks(values, bound)
    peaks = peak.tolist()
    if any(map(math.isnan, peaks)):  # numpy's SIMD max picks the NaN's sign: keep its NaNs
        peaks = values.max(axis=1, initial=0.0).tolist()
    max_value = dict(zip(KINEMATIC_QUANTITIES, peaks, strict=True))
    return KinematicReport(
        max_value=max_value,
        limit=lim,
        excess={q: max(max_value[q] - lim[q], 0.0) for q in KINEMATIC_QUANTITIES},
        violating_knots=dict(zip(KINEMATIC_QUANTITIES, over.tolist(), strict=True)),
    )
