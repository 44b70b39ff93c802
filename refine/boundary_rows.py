"""Soft road-boundary half-planes from the nearest boundary segments (left / right side).

For knot k (1..K-1) with the linearised footprint centre c_k = p_lin,k + ahead t_k, every
boundary segment [q0, q1] (of polylines with finite points) gives a half-plane g . p_k + s >= b:

- if the linearised path from c_0 to c_k crossed that polyline an even number of times (c_k is
  on the side the ego is on now), g is the unit vector from the segment's closest point q to
  c_k: the whole segment lies in g . x <= g . q (projection onto a convex set), so the row
  keeps the footprint on its side of the segment;
- if odd (the plan drives across the boundary), g is the segment's unit normal pointing away
  from c_k: the row pulls the footprint back across the segment's line.

b = g . q + r(g) + margin - ahead (g . t_k), r(g) = hl |g . t_k| + hw |g . n_k| the footprint's
projection on g; its separation at the linearisation point is sep = g . (c_k - q) - r(g) -
margin. Per side of the heading (the closest point left / right of c_k) the
`boundary_rows_per_side` segments with the least separation get the knot's rows (two: a
corner, where two segments meet, is held on both); a row is active when sep <
`boundary_activation_m`. One slack per side and knot, shared by that knot's rows.
"""

from __future__ import annotations

import numba
import numpy as np

from ppad_opt.kinematics import unit_tangents
from refine.config import RefineConfig
from refine.layout import SOFT_ROW_SCALE, ProblemLayout

__all__ = [
    "Segments",
    "boundary_segments",
    "fill_boundary_rows",
    "near_segments",
]

Segments = tuple[np.ndarray, np.ndarray, np.ndarray]  # start (G, 2), end (G, 2), polyline (G,)


def boundary_segments(boundaries: np.ndarray) -> Segments:
    """Finite, non-degenerate segments of polylines (B, P, 2) [m]: start (G, 2), end (G, 2),
    polyline index (G,)."""
    b, p = boundaries.shape[:2]
    if b == 0 or p < 2:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    q0 = boundaries[:, :-1].reshape(-1, 2)
    q1 = boundaries[:, 1:].reshape(-1, 2)
    poly = np.repeat(np.arange(b), p - 1)
    ok = np.isfinite(q0).all(-1) & np.isfinite(q1).all(-1)
    ok[ok] = ((q1[ok] - q0[ok]) ** 2).sum(-1) > 1e-12
    return q0[ok], q1[ok], poly[ok]


def near_segments(
    q0: np.ndarray, q1: np.ndarray, poly: np.ndarray, path: np.ndarray, reach_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The segments whose bounding box meets the bounding box of `path` (K, 2) [m] grown by
    reach_m [m]: only those can be within reach_m of a path point or cross the path."""
    lo, hi = path.min(axis=0) - reach_m, path.max(axis=0) + reach_m
    keep = ((np.maximum(q0, q1) >= lo) & (np.minimum(q0, q1) <= hi)).all(axis=-1)
    return q0[keep], q1[keep], poly[keep]


def fill_boundary_rows(
    coo: np.ndarray,
    l: np.ndarray,  # noqa: E741
    u: np.ndarray,
    layout: ProblemLayout,
    segments: Segments,
    xy_lin: np.ndarray,
    heading: np.ndarray,
    cfg: RefineConfig,
    tangent: np.ndarray | None = None,
) -> np.ndarray:
    """Fill the boundary rows (module docstring); returns (2, K) bool active (left, right).

    segments: the finite boundary segments (`boundary_segments`, `RefineInput.boundary_segments`);
    xy_lin: (K, 2) [m]; heading: (K,) [rad] (linearisation); tangent: optional (K, 2)
    (cos, sin) of heading (computed once per pass).
    """
    k, r_rows = layout.num_knots, layout.boundary_rows
    rows = layout.rows["boundary"]
    block = layout.A_block(coo, "boundary").reshape(2, r_rows, k - 1, 3)
    if tangent is None:
        tangent = unit_tangents(heading)
    q0, q1, poly = segments
    active = np.zeros((2, k), dtype=bool)
    _boundary_rows(
        np.ascontiguousarray(xy_lin + cfg.ego_center_ahead_m * tangent),
        np.ascontiguousarray(tangent),
        q0,
        q1,
        poly,
        int(poly.max()) + 1 if poly.size else 0,
        0.5 * cfg.ego_length_m,
        0.5 * cfg.ego_width_m,
        cfg.boundary_margin_m,
        cfg.ego_center_ahead_m,
        cfg.boundary_activation_m,
        cfg.boundary_activation_m + cfg.boundary_margin_m + cfg.ego_half_diagonal_m,
        SOFT_ROW_SCALE,
        block,
        l[rows].reshape(2, r_rows, k - 1),  # a view: rows is a slice
        active,
    )
    u[rows] = np.inf
    return active


@numba.njit(cache=True)
def _boundary_rows(
    c, tangent, q0, q1, poly, num_poly, hl, hw, margin, ahead, activation, reach, sc,
    block, low, active,
):  # fmt: skip
    """The boundary rows (module docstring) in one loop over knots and segments.

    c: (K, 2) [m] linearised footprint centres; tangent: (K, 2); q0, q1: (G, 2) [m]
    segments of polylines poly (G,) < num_poly; hl, hw: footprint half length / width [m];
    reach: [m] a segment farther from every centre (bounding boxes) gets no row; sc: the
    soft rows' scale. Writes block (2, R, K-1, 3) (the rows' A entries: g_x, g_y, slack),
    low (2, R, K-1) (their lower bounds) and active (2, K); per side the R least separated
    segments in index order among ties (a stable sort), a row on when sep < activation.
    """
    k, g, r_rows = c.shape[0], q0.shape[0], block.shape[1]
    block[..., 0], block[..., 1], block[..., 2] = sc, 0.0, sc
    low[:] = -np.inf
    lo_x, hi_x = c[:, 0].min() - reach, c[:, 0].max() + reach
    lo_y, hi_y = c[:, 1].min() - reach, c[:, 1].max() + reach
    near = np.empty(g, dtype=np.int64)
    n = 0
    for j in range(g):  # the segments whose bounding box meets the path's, grown by reach
        x_in = max(q0[j, 0], q1[j, 0]) >= lo_x and min(q0[j, 0], q1[j, 0]) <= hi_x
        if x_in and max(q0[j, 1], q1[j, 1]) >= lo_y and min(q0[j, 1], q1[j, 1]) <= hi_y:
            near[n] = j
            n += 1
    odd = np.zeros(max(num_poly, 1), dtype=np.bool_)  # c_k is across the polyline from c_0
    best = np.empty((2, r_rows, 4))  # per side: sep, g_x, g_y, bound of the least separated
    for kk in range(1, k):
        ax, ay = c[kk - 1, 0], c[kk - 1, 1]
        dax, day = c[kk, 0] - ax, c[kk, 1] - ay
        for i in range(n):  # crossings of the path step c_kk-1 -> c_kk (`segment_crossings`)
            j = near[i]
            dbx, dby = q1[j, 0] - q0[j, 0], q1[j, 1] - q0[j, 1]
            o1 = dax * (q0[j, 1] - ay) - day * (q0[j, 0] - ax)
            o2 = dax * (q1[j, 1] - ay) - day * (q1[j, 0] - ax)
            o3 = dbx * (ay - q0[j, 1]) - dby * (ax - q0[j, 0])
            o4 = dbx * (c[kk, 1] - q0[j, 1]) - dby * (c[kk, 0] - q0[j, 0])
            if o1 * o2 < 0 and (o3 > 0) != (o4 > 0):
                odd[poly[j]] = not odd[poly[j]]
        best[..., 0] = np.inf
        cx, cy, tx, ty = c[kk, 0], c[kk, 1], tangent[kk, 0], tangent[kk, 1]
        for i in range(n):
            j = near[i]
            dx, dy = q1[j, 0] - q0[j, 0], q1[j, 1] - q0[j, 1]
            dd = dx * dx + dy * dy
            tau = min(max(((cx - q0[j, 0]) * dx + (cy - q0[j, 1]) * dy) / dd, 0.0), 1.0)
            qx, qy = q0[j, 0] + tau * dx, q0[j, 1] + tau * dy  # the closest point
            ex, ey = cx - qx, cy - qy
            dist = np.sqrt(ex * ex + ey * ey)
            if dist < 1e-6 or odd[poly[j]]:  # the unit normal pointing from c_k to the line
                inv = 1.0 / np.sqrt(dd)
                away = -1.0 if -dy * inv * ex + dx * inv * ey > 0 else 1.0
                gx, gy = -away * dy * inv, away * dx * inv
            else:
                gx, gy = ex / max(dist, 1e-9), ey / max(dist, 1e-9)
            gt = gx * tx + gy * ty
            r = hl * abs(gt) + hw * abs(-gx * ty + gy * tx)
            gq = gx * qx + gy * qy
            sep = gx * cx + gy * cy - gq - r - margin
            side = 0 if (qx - cx) * -ty + (qy - cy) * tx > 0 else 1  # 0: left of the heading
            pos = r_rows
            for ri in range(r_rows - 1, -1, -1):
                if sep < best[side, ri, 0]:
                    pos = ri
            if pos < r_rows:
                best[side, pos + 1 :] = best[side, pos:-1].copy()
                best[side, pos, 0], best[side, pos, 1], best[side, pos, 2] = sep, gx, gy
                best[side, pos, 3] = gq + r + margin - ahead * gt
        for side in range(2):
            for ri in range(r_rows):
                if best[side, ri, 0] < activation:
                    active[side, kk] = True
                    block[side, ri, kk - 1, 0] = sc * best[side, ri, 1]
                    block[side, ri, kk - 1, 1] = sc * best[side, ri, 2]
                    low[side, ri, kk - 1] = sc * best[side, ri, 3]
