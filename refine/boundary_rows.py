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

import numpy as np

from ppad_opt.kinematics import unit_tangents
from refine.config import RefineConfig
from refine.layout import SOFT_ROW_SCALE, ProblemLayout

__all__ = [
    "Segments",
    "boundary_segments",
    "fill_boundary_rows",
    "near_segments",
    "segment_crossings",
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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def segment_crossings(path: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """(K-1, G) bool: path segment path[j] -> path[j+1] (path (K, 2)) crosses segment
    [q0, q1] (G, 2): q0 and q1 strictly on opposite sides of the path segment's line, and the
    path's ends on opposite sides of the boundary's line, half-open (an end exactly on it
    counts with the side it leaves to, so a path through a point on the line crosses once)."""
    a0, a1 = path[:-1, None], path[1:, None]
    da, db = a1 - a0, (q1 - q0)[None]
    o1 = _cross(da, q0[None] - a0)
    o2 = _cross(da, q1[None] - a0)
    o3 = _cross(db, a0 - q0[None])
    o4 = _cross(db, a1 - q0[None])
    return (o1 * o2 < 0) & ((o3 > 0) != (o4 > 0))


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
    k = layout.num_knots
    rows = layout.rows["boundary"]
    block = layout.A_block(coo, "boundary").reshape(2, layout.boundary_rows, k - 1, 3)
    sc = SOFT_ROW_SCALE
    block[..., 0], block[..., 1], block[..., 2] = sc, 0.0, sc
    l[rows], u[rows] = -np.inf, np.inf
    active = np.zeros((2, k), dtype=bool)
    if tangent is None:
        tangent = unit_tangents(heading)
    tx, ty = tangent[:, 0], tangent[:, 1]  # (K,) tangent; left normal (-ty, tx)
    c = xy_lin + cfg.ego_center_ahead_m * tangent
    reach = cfg.boundary_activation_m + cfg.boundary_margin_m + cfg.ego_half_diagonal_m
    q0, q1, poly = near_segments(*segments, c, reach)
    if q0.shape[0] == 0:
        return active
    dx, dy = q1[:, 0] - q0[:, 0], q1[:, 1] - q0[:, 1]  # (G,)
    dd = dx * dx + dy * dy
    rx, ry = c[:, 0:1] - q0[None, :, 0], c[:, 1:2] - q0[None, :, 1]  # (K, G) c_k - q0
    tau = np.clip((rx * dx + ry * dy) / dd, 0.0, 1.0)
    qx, qy = q0[:, 0] + tau * dx, q0[:, 1] + tau * dy  # (K, G) closest points
    ex, ey = c[:, 0:1] - qx, c[:, 1:2] - qy  # (K, G) closest point -> c_k
    dist = np.sqrt(ex * ex + ey * ey)
    inv = 1.0 / np.sqrt(dd)
    ndx, ndy = -dy * inv, dx * inv  # (G,) unit segment normal
    away = -np.sign(ndx * ex + ndy * ey)  # normal pointing from c_k to the line
    away = np.where(away == 0, 1.0, away)
    flip = dist < 1e-6
    # a path step c_j -> c_j+1 crossing a segment passes within its length of c_j: only
    # then can a polyline have been crossed an odd number of times
    step = np.hypot(c[1:, 0] - c[:-1, 0], c[1:, 1] - c[:-1, 1])  # (K-1,)
    if (dist[:-1] <= step[:, None] + 1e-9).any():
        cross = segment_crossings(c, q0, q1)  # (K-1, G)
        onehot = (poly[:, None] == np.arange(int(poly.max()) + 1)[None]).astype(np.int64)
        per_poly = np.cumsum(cross.astype(np.int64) @ onehot, axis=0) % 2 == 1  # (K-1, B)
        flip[1:] |= per_poly[:, poly]  # (K, G): c_k is across the polyline from c_0
    safe = np.maximum(dist, 1e-9)
    gx = np.where(flip, away * ndx, ex / safe)
    gy = np.where(flip, away * ndy, ey / safe)
    gt = gx * tx[:, None] + gy * ty[:, None]
    gn = -gx * ty[:, None] + gy * tx[:, None]
    r = 0.5 * cfg.ego_length_m * np.abs(gt) + 0.5 * cfg.ego_width_m * np.abs(gn)
    gq = gx * qx + gy * qy
    sep = gx * c[:, 0:1] + gy * c[:, 1:2] - gq - r - cfg.boundary_margin_m
    bound = gq + r + cfg.boundary_margin_m - cfg.ego_center_ahead_m * gt
    left = (qx - c[:, 0:1]) * -ty[:, None] + (qy - c[:, 1:2]) * tx[:, None] > 0  # (K, G)
    r_rows = layout.boundary_rows
    per_side = np.stack([np.where(left, sep, np.inf), np.where(left, np.inf, sep)])  # (2, K, G)
    if per_side.shape[2] < r_rows:  # fewer segments than rows: pad with inactive ones
        pad = np.full((2, k, r_rows - per_side.shape[2]), np.inf)
        per_side = np.concatenate([per_side, pad], axis=2)
        gx, gy, bound = (np.pad(x, ((0, 0), (0, pad.shape[2]))) for x in (gx, gy, bound))
    j = np.argsort(per_side, axis=2, kind="stable")[:, :, :r_rows]  # (2, K, R) least separated
    side, knot = np.arange(2)[:, None, None], np.arange(k)[None, :, None]
    on = per_side[side, knot, j] < cfg.boundary_activation_m
    on[:, 0] = False  # knot 0 is pinned
    active[:] = on.any(axis=2)
    on_t = on[:, 1:].transpose(0, 2, 1)  # (2, R, K-1): the rows' (side, row, knot) order
    pick = lambda x: x[knot, j][:, 1:].transpose(0, 2, 1)  # noqa: E731 (2, R, K-1)
    block[..., 0] = np.where(on_t, sc * pick(gx), sc)
    block[..., 1] = np.where(on_t, sc * pick(gy), 0.0)
    l[rows] = np.where(on_t, sc * pick(bound), -np.inf).reshape(-1)
    return active
