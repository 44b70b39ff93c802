"""The first pass's linearisation: the learned plan smoothed the way the QP will smooth it.

The QP's rows are linearised along a heading and bounded at a speed. Along the densified
learned plan itself both are noisy (a spline through noisy waypoints wiggles), while the QP's
answer is smooth: the rows then hold along the wrong heading, and the re-check along the
answer's own fails (most second passes came from that). Without its inequality rows the QP is
a linear least-squares problem per axis when the tracking weight is isotropic: minimise
w_track sum_k |p_k - r_k|^2 + w_accel sum_k |a_k - ra_k|^2 + w_jerk sum_k |j_k|^2 subject to
the piecewise-jerk dynamics and the pinned knot-0 state. Its solution is a fixed linear map
of (r, ra, p_0, v_0, a_0), computed once per config (`smoothing_operator`), so the smoothed
trajectory costs two small matrix products per sample. w_track is cfg.w_track_lat (drift is
what the QP penalises most).
"""

from __future__ import annotations

import functools

import numpy as np

from refine.config import RefineConfig

__all__ = ["smooth_states", "smoothing_operator"]


@functools.lru_cache(maxsize=8)
def smoothing_operator(
    num_knots: int, dt: float, w_track: float, w_accel: float, w_jerk: float
) -> np.ndarray:
    """(3K, 2K + 3) map from [r (K), ra (K), p_0, v_0, a_0] of one axis to its smoothed
    positions, velocities and accelerations at the K knots, in that order (module docstring;
    r_0, ra_0 are ignored: knot 0 is pinned)."""
    k = num_knots
    n = 3 * k  # p, v, a
    h = np.zeros((n, n))
    g = np.zeros((n, 2 * k + 3))  # the linear term's dependence on the parameters
    for i in range(1, k):
        h[i, i] += 2 * w_track
        g[i, i] = -2 * w_track
        h[2 * k + i, 2 * k + i] += 2 * w_accel
        g[2 * k + i, k + i] = -2 * w_accel
    wj = w_jerk / dt**2
    for i in range(k - 1):
        a0, a1 = 2 * k + i, 2 * k + i + 1
        h[a0, a0] += 2 * wj
        h[a1, a1] += 2 * wj
        h[a0, a1] -= 2 * wj
        h[a1, a0] -= 2 * wj
    rows = []
    rhs = []
    for var in range(3):  # p_0, v_0, a_0 pinned
        e = np.zeros(n)
        e[var * k] = 1.0
        rows.append(e)
        b = np.zeros(2 * k + 3)
        b[2 * k + var] = 1.0
        rhs.append(b)
    for i in range(k - 1):
        pos = np.zeros(n)  # p_{i+1} - p_i - v_i dt - a_i dt^2/3 - a_{i+1} dt^2/6 = 0
        pos[[i + 1, i, k + i, 2 * k + i, 2 * k + i + 1]] = [1, -1, -dt, -(dt**2) / 3, -(dt**2) / 6]
        vel = np.zeros(n)  # v_{i+1} - v_i - (a_i + a_{i+1}) dt / 2 = 0
        vel[[k + i + 1, k + i, 2 * k + i, 2 * k + i + 1]] = [1, -1, -dt / 2, -dt / 2]
        rows += [pos, vel]
        rhs += [np.zeros(2 * k + 3)] * 2
    a = np.array(rows)
    m = a.shape[0]
    kkt = np.block([[h, a.T], [a, np.zeros((m, m))]])
    sol = np.linalg.solve(kkt, np.vstack([-g, np.array(rhs)]))
    op = sol[:n].copy()  # the states (the multipliers follow)
    op.setflags(write=False)
    return op


def smooth_states(
    ref_xy: np.ndarray, ref_accel: np.ndarray, init: np.ndarray, cfg: RefineConfig
) -> np.ndarray:
    """(2, 3K) the smoothed plan's states per axis (x, y): positions [m], velocities [m/s]
    and accelerations [m/s^2] at the K knots. ref_xy (K, 2) [m], ref_accel (K, 2) [m/s^2],
    init (6,) the pinned knot-0 state in ``initial`` row order (p, v, a of x, then of y)."""
    op = smoothing_operator(cfg.num_knots, cfg.knot_dt_s, cfg.w_track_lat, cfg.w_accel, cfg.w_jerk)
    params = np.concatenate([ref_xy.T, ref_accel.T, init.reshape(2, 3)], axis=1)  # (2, 2K+3)
    return params @ op.T
