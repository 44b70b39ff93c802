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

import numpy as np

from refine.config import RefineConfig
from refine.layout import ProblemLayout

__all__ = ["build_cost"]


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
    dt = cfg.knot_dt_s
    t = np.stack([np.cos(ref_heading[1:]), np.sin(ref_heading[1:])], axis=1)  # (K-1, 2)
    nn = np.stack([-t[:, 1], t[:, 0]], axis=1)
    w = (
        cfg.w_track_lon * t[:, :, None] * t[:, None, :]
        + cfg.w_track_lat * nn[:, :, None] * nn[:, None, :]
    )
    diag = np.zeros(n)
    p0, p1 = layout.p[0, 1:], layout.p[1, 1:]
    diag[p0], diag[p1] = 2.0 * w[:, 0, 0], 2.0 * w[:, 1, 1]
    wj = cfg.w_jerk / dt**2
    touches = np.full(k, 2.0)
    touches[[0, -1]] = 1.0
    for c in range(2):
        diag[layout.a[c]] = 2.0 * wj * touches
        diag[layout.a[c, 1:]] += 2.0 * cfg.w_accel
    diag[layout.s_coll] = 2.0 * cfg.w_slack
    diag[layout.s_bnd] = 2.0 * cfg.w_slack
    off_track = 2.0 * w[:, 0, 1]
    off_jerk = np.full(k - 1, -2.0 * wj)
    coo = np.concatenate([diag, off_track, off_jerk, off_jerk])
    q = np.zeros(n)
    ref = ref_xy[1:]
    wr = np.einsum("kij,kj->ki", w, ref)  # (K-1, 2)
    q[p0], q[p1] = -2.0 * wr[:, 0], -2.0 * wr[:, 1]
    q[layout.s_coll] = cfg.w_slack_linear
    q[layout.s_bnd] = cfg.w_slack_linear
    const = float((wr * ref).sum())
    if ref_accel is not None:  # w_accel |a_k - a_ref,k|^2: a plan's own braking costs nothing
        for c in range(2):
            q[layout.a[c, 1:]] = -2.0 * cfg.w_accel * ref_accel[1:, c]
        const += cfg.w_accel * float((ref_accel[1:] ** 2).sum())
    return coo[layout.P_perm], q, const
