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

`fill_kinematic_rows` writes every sample-dependent entry and bound of these rows in one numba
kernel (`_kinematic_rows`), with the arithmetic of the numpy expressions it replaced, so the
rows are bitwise those of `lateral_accel_bound` and the formulas above.
"""

from __future__ import annotations

import functools
import math

import numba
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

_COS_PI_8 = math.cos(math.pi / 8)  # the jerk octagon's inradius over its circumradius


def lateral_accel_bound(
    speed_guess: np.ndarray, cfg: RefineConfig, margin: float | None = None
) -> np.ndarray:
    """(K,) [m/s^2] the lateral-acceleration row bound b_k at guessed speeds (K,) [m/s], the
    limits times 1 - margin (default cfg.row_margin); `_kinematic_rows` computes the same
    per knot."""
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
    and bounds (l, u), every limit times 1 - margin (default cfg.row_margin), in one numba
    kernel (`_kinematic_rows`).

    heading: (K,) [rad] linearisation heading; speed_guess: (K,) [m/s] the speed the lateral
    rows are bounded at; cone: (K,) [rad] the heading-cone half angle per knot (0: the
    velocity keeps the linearisation heading exactly), or None: no cone rows (the first pass:
    the learned plan's own heading may be impossible to follow, e.g. a sideways jump);
    lat_scale / lon_scale: optional (K,) factors on the lateral / longitudinal acceleration
    bounds; tangent: optional (K, 2) (cos, sin) of heading (computed once per pass).
    """
    lim = cfg.limits
    if tangent is None:
        tangent = unit_tangents(heading)
    if cone is None:  # the inactive rows keep the cfg's cone in their entries
        tan_cone = np.full(tangent.shape[0] - 1, np.tan(cfg.max_heading_deviation_rad))
    else:
        tan_cone = np.tan(cone[1:])
    entry_at, row_at = _family_offsets(layout)
    _kinematic_rows(
        coo, l, u, entry_at, row_at, tangent, speed_guess, cone, tan_cone, lat_scale, lon_scale,
        (lim.max_speed_mps, lim.max_accel_mps2, lim.max_decel_mps2, lim.max_lat_accel_mps2,
         lim.max_curvature_per_m, lim.max_yaw_rate_rps, lim.max_jerk_mps3),
        cfg.lat_accel_floor_mps2,
        1.0 - (cfg.row_margin if margin is None else margin),
        cfg.knot_dt_s,
    )  # fmt: skip


@functools.lru_cache(maxsize=8)
def _family_offsets(layout: ProblemLayout) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The first A data entry (COO order) of the speed, lon_accel, lat_accel, yaw_rate and
    heading rows, and the first row of those and of the jerk rows."""
    fams = ("speed", "lon_accel", "lat_accel", "yaw_rate", "heading")
    entry_at = tuple(layout.A_coo_offsets[f][0] for f in fams)
    return entry_at, tuple(layout.rows[f].start for f in (*fams, "jerk"))


@numba.njit(cache=True)
def _kinematic_rows(
    coo: np.ndarray,
    l: np.ndarray,  # noqa: E741
    u: np.ndarray,
    entry_at: tuple[int, ...],
    row_at: tuple[int, ...],
    tangent: np.ndarray,
    speed_guess: np.ndarray,
    cone: np.ndarray | None,
    tan_cone: np.ndarray,
    lat_scale: np.ndarray | None,
    lon_scale: np.ndarray | None,
    limits: tuple[float, float, float, float, float, float, float],
    lat_floor: float,
    scale: float,
    dt: float,
) -> None:
    """`fill_kinematic_rows`' rows of knots 1..K-1 (module docstring), in `ProblemLayout`'s
    COO and row order: speed, lon_accel, lat_accel (K-1 rows each, 2 entries), yaw_rate and
    heading (2 (K-1) rows, 4 / 2 entries; the + side, then the - side), jerk (4 (K-1) rows,
    bounds only).

    coo: (nnz_A,) A data, l / u: (m,) bounds, written from entry_at / row_at (the families'
    first entry / row); tangent: (K, 2); speed_guess: (K,) [m/s]; cone: (K,) [rad] or None
    (no cone rows); tan_cone: (K-1,) the tangent of cone[1:] (of the cfg's heading
    deviation where cone is None); lat_scale / lon_scale: (K,) or None; limits: max speed
    [m/s], accel, decel, lateral accel [m/s^2], curvature [1/m], yaw rate [rad/s], jerk
    [m/s^3]; lat_floor [m/s^2]; scale: 1 - margin; dt [s] the knot spacing.
    """
    max_speed, max_accel, max_decel, max_lat, max_curv, max_yaw_rate, max_jerk = limits
    e_speed, e_lon, e_lat, e_yaw, e_head = entry_at
    r_speed, r_lon, r_lat, r_yaw, r_head, r_jerk = row_at
    nk = tangent.shape[0] - 1
    rate = scale * max_yaw_rate
    jerk = scale * max_jerk * _COS_PI_8 * dt
    for i in range(nk):
        tx, ty = tangent[i + 1, 0], tangent[i + 1, 1]
        nx, ny = -ty, tx
        coo[e_speed + 2 * i], coo[e_speed + 2 * i + 1] = tx, ty
        coo[e_lon + 2 * i], coo[e_lon + 2 * i + 1] = tx, ty
        coo[e_lat + 2 * i], coo[e_lat + 2 * i + 1] = nx, ny
        wx, wy = rate * tx, rate * ty
        j = e_yaw + 4 * i
        coo[j], coo[j + 1], coo[j + 2], coo[j + 3] = nx, ny, -wx, -wy
        j = e_yaw + 4 * (nk + i)
        coo[j], coo[j + 1], coo[j + 2], coo[j + 3] = -nx, -ny, -wx, -wy
        c = tan_cone[i]
        coo[e_head + 2 * i], coo[e_head + 2 * i + 1] = nx - c * tx, ny - c * ty
        j = e_head + 2 * (nk + i)
        coo[j], coo[j + 1] = -nx - c * tx, -ny - c * ty
        l[r_speed + i], u[r_speed + i] = 0.0, scale * max_speed
        lo, hi = -scale * max_decel, scale * max_accel
        if lon_scale is not None:
            lo, hi = lo * lon_scale[i + 1], hi * lon_scale[i + 1]
        l[r_lon + i], u[r_lon + i] = lo, hi
        v = speed_guess[i + 1]  # `lateral_accel_bound`
        b = np.maximum(scale * np.minimum(max_lat, max_curv * (v * v)), lat_floor)
        if lat_scale is not None:
            b = b * lat_scale[i + 1]
        l[r_lat + i], u[r_lat + i] = -b, b
        l[r_yaw + i], u[r_yaw + i] = -np.inf, 0.0
        l[r_yaw + nk + i], u[r_yaw + nk + i] = -np.inf, 0.0
        if cone is None:
            l[r_head + i], u[r_head + i] = -np.inf, np.inf
            l[r_head + nk + i], u[r_head + nk + i] = -np.inf, np.inf
        else:  # a zero cone is one equality row (the opposite one-sided row is left inactive)
            zero = cone[i + 1] == 0.0
            l[r_head + i], u[r_head + i] = 0.0 if zero else -np.inf, 0.0
            l[r_head + nk + i], u[r_head + nk + i] = -np.inf, np.inf if zero else 0.0
        for j in range(r_jerk + 4 * i, r_jerk + 4 * i + 4):
            l[j], u[j] = -jerk, jerk
