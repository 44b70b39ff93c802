"""The QP cost 0.5 z'Pz + q'z + const (REFINE.md "Cost", research §1).

Summed over knots k = 1..K-1 (knot 0 is pinned) and intervals k = 0..K-2, dt = knot_dt_s:

- tracking: e_k' W_k e_k, e_k = p_k - p_ref,k, W_k = w_lon t_k t_k' + w_lat n_k n_k' with t_k, n_k
  the learned plan's own tangent / left normal (`ppad_opt.kinematics.densify` heading), so
  lateral drift costs w_lat / w_lon times more than sliding along the plan;
- acceleration: w_accel |a_k - a_ref,k|^2 (the learned plan's own acceleration is what it
  intends: a feasible plan that brakes or turns comes back unchanged); jerk (smoothing):
  w_jerk |(a_{k+1} - a_k) / dt|^2;
- slacks (per collision slot / boundary side and knot): w_slack s^2 + w_slack_linear s.

P is the upper triangle in the fixed pattern of `ProblemLayout` (diagonal, the (x_k, y_k)
tracking pair, the (a_k, a_{k+1}) jerk pairs).
"""

from __future__ import annotations

import functools

import numpy as np

from refine.config import RefineConfig
from refine.layout import ProblemLayout

__all__ = ["build_cost"]


@functools.lru_cache(maxsize=8)
def _constant_cost(
    layout: ProblemLayout, dt: float, w_jerk: float, w_accel: float, w_slack: float,
    w_slack_linear: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """P data (COO order: diagonal, tracking pairs, jerk pairs) and q with every
    reference-independent entry filled (read-only): jerk, acceleration and slack weights."""
    k, n = layout.num_knots, layout.n
    wj = w_jerk / dt**2
    touches = np.full(k, 2.0)
    touches[[0, -1]] = 1.0
    diag = np.zeros(n)
    for c in range(2):
        diag[layout.a[c]] = 2.0 * wj * touches
        diag[layout.a[c, 1:]] += 2.0 * w_accel
    diag[layout.s_coll] = 2.0 * w_slack
    diag[layout.s_bnd] = 2.0 * w_slack
    off_jerk = np.full(k - 1, -2.0 * wj)
    coo = np.concatenate([diag, np.zeros(k - 1), off_jerk, off_jerk])
    q = np.zeros(n)
    q[layout.s_coll] = w_slack_linear
    q[layout.s_bnd] = w_slack_linear
    for arr in (coo, q):
        arr.setflags(write=False)
    return coo, q


def build_cost(
    layout: ProblemLayout,
    ref_xy: np.ndarray,
    ref_heading: np.ndarray,
    cfg: RefineConfig,
    ref_accel: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(P data in the fixed CSC pattern, q (n,), constant) for the tracking reference.

    ref_xy: (K, 2) [m] tracking targets; ref_heading: (K,) [rad] their heading; ref_accel:
    (K, 2) [m/s^2] the reference's acceleration (None: 0, an absolute acceleration penalty).
    """
    k, n = layout.num_knots, layout.n
    coo0, q0 = _constant_cost(
        layout, cfg.knot_dt_s, cfg.w_jerk, cfg.w_accel, cfg.w_slack, cfg.w_slack_linear
    )
    coo, q = coo0.copy(), q0.copy()
    c, s = np.cos(ref_heading[1:]), np.sin(ref_heading[1:])  # (K-1,) tangent (c, s)
    w_lon, w_lat = cfg.w_track_lon, cfg.w_track_lat
    w_xx = w_lon * c * c + w_lat * s * s  # W = w_lon t t' + w_lat n n', n = (-s, c)
    w_yy = w_lon * s * s + w_lat * c * c
    w_xy = (w_lon - w_lat) * c * s
    p0, p1 = layout.p[0, 1:], layout.p[1, 1:]
    coo[p0], coo[p1] = 2.0 * w_xx, 2.0 * w_yy
    coo[n : n + k - 1] = 2.0 * w_xy
    rx, ry = ref_xy[1:, 0], ref_xy[1:, 1]
    wr_x, wr_y = w_xx * rx + w_xy * ry, w_xy * rx + w_yy * ry  # W r
    q[p0], q[p1] = -2.0 * wr_x, -2.0 * wr_y
    const = float(wr_x @ rx + wr_y @ ry)
    if ref_accel is not None:  # w_accel |a_k - a_ref,k|^2: a plan's own braking costs nothing
        for axis in range(2):
            q[layout.a[axis, 1:]] = -2.0 * cfg.w_accel * ref_accel[1:, axis]
        const += cfg.w_accel * float((ref_accel[1:] ** 2).sum())
    return coo[layout.P_perm], q, const
