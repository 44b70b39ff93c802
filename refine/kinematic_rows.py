"""Kinematic rows of the QP, linearised along a heading per knot (knots 1..K-1).

With t_k / n_k the unit tangent / left normal of the linearisation heading (planning frame):

- speed: v_min <= t_k . v_k <= max_speed (v_min = 0: no reversing);
- longitudinal acceleration: -max_decel <= t_k . a_k <= max_accel;
- lateral acceleration: |n_k . a_k| <= b_k, b_k = max(min(max_lat_accel,
  max_curvature * v_lin_k^2, max_yaw_rate * v_lin_k), lat_accel_floor) where v_lin_k is the
  linearisation speed: kappa v^2 and omega v are the lateral accelerations of the curvature and
  yaw-rate limits at that speed (research §1 / §5), exact while the speed stays near v_lin;
- heading cone (SCP passes >= 2, around the previous answer, which satisfies it):
  |n_k . v_k| <= tan(max_heading_deviation) t_k . v_k, the velocity within
  max_heading_deviation of the linearisation heading: the rows above are linearised along it,
  and a car cannot slide sideways (at low speed a small lateral velocity is a large turn);
- jerk: the jerk vector on 4 world directions d_i (`JERK_DIRECTIONS`): |d_i . j_k| <=
  max_jerk cos(pi/8), an octagon inscribed in the circle |j| <= max_jerk (exact for any
  heading). The first interval's jerk is softened by the slack e (cost w_initial_jerk_slack):
  the measured a_0 may be noisy or unknown (0).

Every bound is the limit times (1 - cfg.row_margin): the rows hold along the linearisation
heading, the re-check along the result's own. Rows are hard. Curvature and yaw rate are
re-checked on the result (`refine/checks.py`).
"""

from __future__ import annotations

import math

import numpy as np

from ppad_opt.kinematics import DenseTrajectory
from refine.config import RefineConfig
from refine.layout import JERK_DIRECTIONS, ProblemLayout

__all__ = [
    "constant_kinematic_entries",
    "fill_kinematic_rows",
    "lateral_accel_bound",
    "tightened_scales",
]


def lateral_accel_bound(speed_lin: np.ndarray, cfg: RefineConfig) -> np.ndarray:
    """(K,) [m/s^2] the lateral-acceleration row bound b_k at linearisation speeds (K,) [m/s]."""
    lim = cfg.limits
    scale = 1.0 - cfg.row_margin
    b = scale * np.minimum(
        np.minimum(lim.max_lat_accel_mps2, lim.max_curvature_per_m * speed_lin**2),
        lim.max_yaw_rate_rps * speed_lin,
    )
    return np.maximum(b, cfg.lat_accel_floor_mps2)


def tightened_scales(
    dense: DenseTrajectory,
    lat_scale: np.ndarray | None,
    lon_scale: np.ndarray | None,
    cfg: RefineConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The (K,) lateral / longitudinal bound factors for the next pass after an answer
    `dense` that failed the re-check: where a knot's curvature, yaw rate or lateral
    acceleration is r > 1 times its limit, the lateral factor is divided by r and tightened by
    cfg.row_margin (likewise for the longitudinal acceleration against max_accel /
    max_decel); elsewhere the factors stay. The linearised rows bound a_lat at the
    linearisation speed, so an answer that brakes harder than its linearisation can turn too
    tightly at the lower speed it reaches: this shrinks the bound where it did."""
    lim = cfg.limits
    k = dense.xy.shape[0]
    lat = np.ones(k) if lat_scale is None else lat_scale.copy()
    lon = np.ones(k) if lon_scale is None else lon_scale.copy()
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
    keep = 1.0 - cfg.row_margin
    lat = np.where(r_lat > 1.0, lat * keep / np.maximum(r_lat, 1.0), lat)
    lon = np.where(r_lon > 1.0, lon * keep / np.maximum(r_lon, 1.0), lon)
    return lat, lon


def constant_kinematic_entries(coo: np.ndarray, layout: ProblemLayout, dt: float) -> None:
    """Write the sample-independent jerk-row coefficients into `coo` (A data, COO order) for
    knots dt [s] apart."""
    d = JERK_DIRECTIONS  # (4, 2)
    # columns: a_x,k+1, a_x,k, a_y,k+1, a_y,k (, e_x, e_y)
    coef = np.stack([d[:, 0] / dt, -d[:, 0] / dt, d[:, 1] / dt, -d[:, 1] / dt], axis=1)
    layout.A_block(coo, "jerk0")[:] = np.concatenate([coef, -d], axis=1)
    layout.A_block(coo, "jerk")[:] = np.tile(coef, (layout.num_knots - 2, 1))


def fill_kinematic_rows(
    coo: np.ndarray,
    l: np.ndarray,  # noqa: E741
    u: np.ndarray,
    layout: ProblemLayout,
    heading: np.ndarray,
    speed_lin: np.ndarray,
    cfg: RefineConfig,
    cone: np.ndarray | None = None,
    lat_scale: np.ndarray | None = None,
    lon_scale: np.ndarray | None = None,
) -> None:
    """Fill the speed / accel / jerk rows' coefficients (A data `coo`) and bounds (l, u).

    heading: (K,) [rad] linearisation heading; speed_lin: (K,) [m/s] linearisation speed;
    cone: (K,) [rad] the heading-cone half angle per knot (0: the velocity keeps the
    linearisation heading exactly), or None: no cone rows (the first pass: the learned plan's
    own heading may be impossible to follow, e.g. a sideways jump); lat_scale / lon_scale:
    optional (K,) factors on the lateral / longitudinal acceleration bounds.
    """
    lim = cfg.limits
    t = np.stack([np.cos(heading[1:]), np.sin(heading[1:])], axis=1)  # (K-1, 2)
    n = np.stack([-t[:, 1], t[:, 0]], axis=1)
    layout.A_block(coo, "speed")[:] = t
    layout.A_block(coo, "lon_accel")[:] = t
    layout.A_block(coo, "lat_accel")[:] = n
    c = np.tan(cfg.max_heading_deviation_rad if cone is None else cone[1:])[..., None]
    layout.A_block(coo, "heading")[:] = np.concatenate([n - c * t, -n - c * t])
    rows = layout.rows
    scale = 1.0 - cfg.row_margin
    l[rows["speed"]], u[rows["speed"]] = 0.0, scale * lim.max_speed_mps
    lon = 1.0 if lon_scale is None else lon_scale[1:]
    l[rows["lon_accel"]] = -scale * lim.max_decel_mps2 * lon
    u[rows["lon_accel"]] = scale * lim.max_accel_mps2 * lon
    b = lateral_accel_bound(speed_lin[1:], cfg)
    if lat_scale is not None:
        b = b * lat_scale[1:]
    l[rows["lat_accel"]], u[rows["lat_accel"]] = -b, b
    l[rows["heading"]], u[rows["heading"]] = -np.inf, np.inf if cone is None else 0.0
    j = scale * lim.max_jerk_mps3 * math.cos(math.pi / 8)
    for fam in ("jerk0", "jerk"):
        l[rows[fam]], u[rows[fam]] = -j, j
