"""Kinematic rows of the QP, linearised along a heading per knot (knots 1..K-1).

With t_k / n_k the unit tangent / left normal of the linearisation heading (planning frame):

- speed: 0 <= t_k . v_k <= max_speed (no reversing);
- longitudinal acceleration: -max_decel <= t_k . a_k <= max_accel;
- yaw rate: |n_k . a_k| <= max_yaw_rate (t_k . v_k), two rows: exact and convex (the lateral
  acceleration is the yaw rate times the speed, and t_k . v_k <= |v_k|), at any speed the
  answer reaches, so no re-linearisation is needed for it;
- lateral acceleration and curvature: |n_k . a_k| <= b_k, b_k = max(min(max_lat_accel,
  max_curvature * v_k^2), lat_accel_floor) at the speed guess v_k = max(linearisation speed,
  the least speed the car can have at t_k, v_0 - max_decel t_k): kappa v^2 is the lateral
  acceleration of the curvature limit; the set |a_lat| <= kappa v^2 is not convex (a
  stopped car cannot turn at all), so it is bounded at the guess and re-checked, and the next
  pass bounds it at the answer's own speed (`tightened_scales`);
- heading cone (SCP passes >= 2, around the previous answer, which satisfies it):
  |n_k . v_k| <= tan(cone_k) t_k . v_k (two one-sided rows; a zero cone, the stopping tail, is
  the one equality row n_k . v_k = 0): the velocity within cone_k of the linearisation heading;
- jerk: the jerk vector on 4 world directions d_i (`JERK_DIRECTIONS`): |d_i . j_k| <=
  max_jerk cos(pi/8) (rows in acceleration units: d_i . (a_{k+1} - a_k) <= that times dt), an
  octagon inscribed in the circle |j| <= max_jerk (exact for any
  heading), on every interval: the pinned a_0 (`reference.initial_accel`) is within the
  limits, so the first jerk is never forced past them.

Every bound is the limit times (1 - cfg.row_margin), in the first pass (1 -
cfg.first_pass_row_margin): the rows hold along the linearisation heading, the re-check along
the result's own, and the first pass's heading (the smoothed plan's) is the least sure. Rows
are hard. Curvature and yaw rate are re-checked on the result (`refine/checks.py`).
"""

from __future__ import annotations

import math

import numpy as np

from ppad_opt.kinematics import DenseTrajectory, unit_tangents
from refine.config import RefineConfig
from refine.layout import JERK_DIRECTIONS, ProblemLayout

__all__ = [
    "constant_kinematic_entries",
    "fill_kinematic_rows",
    "lateral_accel_bound",
    "limit_ratios",
    "tightened_scales",
]


def lateral_accel_bound(
    speed_guess: np.ndarray, cfg: RefineConfig, margin: float | None = None
) -> np.ndarray:
    """(K,) [m/s^2] the lateral-acceleration row bound b_k at guessed speeds (K,) [m/s], the
    limits times 1 - margin (default cfg.row_margin)."""
    lim = cfg.limits
    scale = 1.0 - (cfg.row_margin if margin is None else margin)
    b = scale * np.minimum(lim.max_lat_accel_mps2, lim.max_curvature_per_m * speed_guess**2)
    return np.maximum(b, cfg.lat_accel_floor_mps2)


def tightened_scales(
    dense: DenseTrajectory,
    lat_scale: np.ndarray | None,
    lon_scale: np.ndarray | None,
    cfg: RefineConfig,
    fine: DenseTrajectory | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The (K,) lateral / longitudinal bound factors for the next pass after an answer
    `dense` that failed the re-check: where a knot's curvature, yaw rate or lateral
    acceleration is r > 1 times its limit, the lateral factor is divided by r and tightened by
    cfg.row_margin (likewise for the longitudinal acceleration against max_accel /
    max_decel); elsewhere the factors stay. The linearised rows bound a_lat at the
    linearisation speed, so an answer that brakes harder than its linearisation can turn too
    tightly at the lower speed it reaches: this shrinks the bound where it did. fine: the
    same answer sampled between the knots (`between_knots.sample_between_knots`, the knots
    among its samples): an interval's worst sample counts for both of its knots."""
    k = dense.xy.shape[0]
    lat = np.ones(k) if lat_scale is None else lat_scale.copy()
    lon = np.ones(k) if lon_scale is None else lon_scale.copy()
    r_lat, r_lon = limit_ratios(dense, cfg)
    if fine is not None:
        per = (fine.xy.shape[0] - 1) // (k - 1)
        f_lat, f_lon = (r[:-1].reshape(k - 1, per).max(axis=1) for r in limit_ratios(fine, cfg))
        for r, f in ((r_lat, f_lat), (r_lon, f_lon)):
            r[:-1] = np.maximum(r[:-1], f)
            r[1:] = np.maximum(r[1:], f)
    keep = 1.0 - cfg.row_margin
    lat = np.where(r_lat > 1.0, lat * keep / np.maximum(r_lat, 1.0), lat)
    lon = np.where(r_lon > 1.0, lon * keep / np.maximum(r_lon, 1.0), lon)
    return lat, lon


def limit_ratios(dense: DenseTrajectory, cfg: RefineConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per sample of `dense`: the lateral ratio (the largest of curvature, yaw rate and
    lateral acceleration over their limits) and the longitudinal one (acceleration or
    deceleration over its limit); > 1 past a limit."""
    lim = cfg.limits
    r_lat = np.maximum.reduce([
        np.abs(dense.curvature) / lim.max_curvature_per_m,
        np.abs(dense.yaw_rate) / lim.max_yaw_rate_rps,
        np.abs(dense.lat_accel) / lim.max_lat_accel_mps2,
    ])  # fmt: skip
    r_lon = np.where(
        dense.lon_accel > 0,
        dense.lon_accel / lim.max_accel_mps2,
        -dense.lon_accel / lim.max_decel_mps2,
    )
    return r_lat, r_lon


def constant_kinematic_entries(coo: np.ndarray, layout: ProblemLayout, dt: float) -> None:
    """Write the sample-independent jerk-row coefficients into `coo` (A data, COO order): the
    rows read d_i . (a_{k+1} - a_k), in acceleration units (the jerk times dt, so a row's
    violation is measured on the scale of the other acceleration rows). dt [s] is unused."""
    del dt
    d = JERK_DIRECTIONS  # (4, 2)
    # columns: a_x,k+1, a_x,k, a_y,k+1, a_y,k
    coef = np.stack([d[:, 0], -d[:, 0], d[:, 1], -d[:, 1]], axis=1)
    layout.A_block(coo, "jerk")[:] = np.tile(coef, (layout.num_knots - 1, 1))


def fill_kinematic_rows(
    coo: np.ndarray,
    l: np.ndarray,  # noqa: E741
    u: np.ndarray,
    layout: ProblemLayout,
    heading: np.ndarray,
    speed_guess: np.ndarray,
    cfg: RefineConfig,
    cone: np.ndarray | None = None,
    lat_scale: np.ndarray | None = None,
    lon_scale: np.ndarray | None = None,
    margin: float | None = None,
    tangent: np.ndarray | None = None,
) -> None:
    """Fill the speed / accel / yaw-rate / heading / jerk rows' coefficients (A data `coo`)
    and bounds (l, u), every limit times 1 - margin (default cfg.row_margin).

    heading: (K,) [rad] linearisation heading; speed_guess: (K,) [m/s] the speed the lateral
    rows are bounded at; cone: (K,) [rad] the heading-cone half angle per knot (0: the
    velocity keeps the linearisation heading exactly), or None: no cone rows (the first pass:
    the learned plan's own heading may be impossible to follow, e.g. a sideways jump);
    lat_scale / lon_scale: optional (K,) factors on the lateral / longitudinal acceleration
    bounds; tangent: optional (K, 2) (cos, sin) of heading (computed once per pass).
    """
    lim = cfg.limits
    t = (unit_tangents(heading) if tangent is None else tangent)[1:]  # (K-1, 2)
    n = np.empty_like(t)
    n[:, 0], n[:, 1] = -t[:, 1], t[:, 0]
    margin = cfg.row_margin if margin is None else margin
    scale = 1.0 - margin
    layout.A_block(coo, "speed")[:] = t
    layout.A_block(coo, "lon_accel")[:] = t
    layout.A_block(coo, "lat_accel")[:] = n
    w = scale * lim.max_yaw_rate_rps * t
    layout.A_block(coo, "yaw_rate")[:] = np.concatenate(
        [np.concatenate([n, -w], axis=1), np.concatenate([-n, -w], axis=1)]
    )
    c = np.tan(cfg.max_heading_deviation_rad if cone is None else cone[1:])[..., None]
    layout.A_block(coo, "heading")[:] = np.concatenate([n - c * t, -n - c * t])
    rows = layout.rows
    l[rows["speed"]], u[rows["speed"]] = 0.0, scale * lim.max_speed_mps
    lon = 1.0 if lon_scale is None else lon_scale[1:]
    l[rows["lon_accel"]] = -scale * lim.max_decel_mps2 * lon
    u[rows["lon_accel"]] = scale * lim.max_accel_mps2 * lon
    b = lateral_accel_bound(speed_guess[1:], cfg, margin)
    if lat_scale is not None:
        b = b * lat_scale[1:]
    l[rows["lat_accel"]], u[rows["lat_accel"]] = -b, b
    l[rows["yaw_rate"]], u[rows["yaw_rate"]] = -np.inf, 0.0
    hr = rows["heading"]
    if cone is None:
        l[hr], u[hr] = -np.inf, np.inf
    else:  # a zero cone is one equality row (the opposite one-sided row is left inactive)
        k1 = layout.num_knots - 1
        zero = cone[1:] == 0.0
        l[hr] = -np.inf
        u[hr] = 0.0
        l[hr.start : hr.start + k1][zero] = 0.0
        u[hr.start + k1 : hr.stop][zero] = np.inf
    j = scale * lim.max_jerk_mps3 * math.cos(math.pi / 8) * cfg.knot_dt_s
    l[rows["jerk"]], u[rows["jerk"]] = -j, j
