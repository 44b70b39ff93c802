"""BEV occupancy grids and the axis-aligned ego-footprint test (VAD / ST-P3 / UniAD style).

Grid: S x S cells (S = 2 R / c = 200 for R = 50 m, c = 0.5 m), row 0 at the top (forward), as
VAD's `_get_poly_region_in_image`: a point (x, y) of the planning frame maps to

    col = (x + R) / c,    row = (R - y) / c        (fractional cell coordinates)

and an agent box is rasterised by rounding its corners to the nearest integer (round half up)
and filling the polygon with `cv2.fillPoly`, one box at a time (so overlapping boxes give their
union; one `fillPoly` call with several polygons would apply the even-odd rule). The filled
region includes the polygon's outline: an axis-aligned rectangle with integer corners
(c0, r0), (c1, r1) fills columns c0..c1 and rows r0..r1 inclusive. The ego footprint is
rasterised the same way: an axis-aligned box (yaw ignored, as VAD/ST-P3/UniAD) of
`ego_width_m` along x and `ego_length_m` along y centred `ego_center_ahead_m` ahead (+y) of the
planned point. A step collides iff a cell under the rasterised footprint is occupied at that
step. Cells outside the grid do not exist (VAD instead clips footprint indices onto the border
cells; we copy neither that nor VAD's point-collision indexing).

Two implementations of the same test: `rasterise_boxes` + `grid_hits` build the full (T, S, S)
grid (the reference, for plots and tests); `sparse_grid_hits` rasterises each box that can
touch a footprint into a window around the two (the fast path; a test checks that both agree
exactly).
"""

from __future__ import annotations

import cv2
import numpy as np

from ppad_opt.metrics.metrics_config import MetricsConfig

__all__ = [
    "clipped_footprints",
    "footprint_cells",
    "grid_hits",
    "rasterise_boxes",
    "sparse_grid_hits",
    "to_cells",
]

_COORD_LIMIT = 1 << 20  # [cells] vertices are clipped here: far beyond any grid, no overflow


def to_cells(xy: np.ndarray, cfg: MetricsConfig) -> np.ndarray:
    """(..., 2) int32 (col, row) cell vertices of points xy (..., 2) [m], rounded half up."""
    inv = 1.0 / cfg.grid_cell_m
    r = cfg.grid_range_m * inv
    cells = np.empty(xy.shape, dtype=np.float64)
    cells[..., 0] = xy[..., 0] * inv + (r + 0.5)
    cells[..., 1] = (r + 0.5) - xy[..., 1] * inv
    np.floor(cells, out=cells)
    np.clip(cells, -_COORD_LIMIT, _COORD_LIMIT, out=cells)
    return cells.astype(np.int32)


def rasterise_boxes(
    corners: np.ndarray, step: np.ndarray, num_steps: int, cfg: MetricsConfig
) -> np.ndarray:
    """(T, S, S) uint8 occupancy (1 = occupied) of oriented boxes (reference implementation).

    corners: (N, 4, 2) footprint corners [m, planning frame]; step: (N,) int, 0-based grid
    index each box is drawn into (0..T-1, others ignored); num_steps: T.
    """
    s = cfg.grid_size
    occ = np.zeros((num_steps, s, s), dtype=np.uint8)
    cells = to_cells(corners, cfg)
    for poly, t in zip(cells, step, strict=True):
        if 0 <= t < num_steps:
            cv2.fillPoly(occ[t], [poly], (1,))
    return occ


def footprint_cells(xy: np.ndarray, cfg: MetricsConfig) -> np.ndarray:
    """(..., 4) int (r0, r1, c0, c1) inclusive cell ranges of the axis-aligned ego footprint at
    planned LiDAR positions xy (..., 2) [m], unclipped (see the module docstring)."""
    inv = 1.0 / cfg.grid_cell_m
    r = cfg.grid_range_m * inv + 0.5
    hw, hl = cfg.ego_width_m / 2.0 * inv, cfg.ego_length_m / 2.0 * inv
    cx = xy[..., 0] * inv
    cy = (xy[..., 1] + cfg.ego_center_ahead_m) * inv
    out = np.empty((*xy.shape[:-1], 4), dtype=np.float64)
    out[..., 0] = r - cy - hl  # top row: the front edge y + hl
    out[..., 1] = r - cy + hl
    out[..., 2] = cx - hw + r  # left column
    out[..., 3] = cx + hw + r
    np.floor(out, out=out)
    np.clip(out, -_COORD_LIMIT, _COORD_LIMIT, out=out)
    return out.astype(np.int64)


def clipped_footprints(trajs: np.ndarray, cfg: MetricsConfig) -> tuple[np.ndarray, ...]:
    """(r0, r1, c0, c1, ok) of footprints at trajs (B, T, 2), clipped to the grid; ok = some
    cell of the footprint lies inside the grid."""
    s = cfg.grid_size
    rc = footprint_cells(trajs, cfg)
    r0, c0 = np.maximum(rc[..., 0], 0), np.maximum(rc[..., 2], 0)
    r1, c1 = np.minimum(rc[..., 1], s - 1), np.minimum(rc[..., 3], s - 1)
    return r0, r1, c0, c1, (r1 >= r0) & (c1 >= c0)


def grid_hits(occ: np.ndarray, trajs: np.ndarray, cfg: MetricsConfig) -> np.ndarray:
    """(B, T) bool: the ego footprint at trajs (B, T, 2) [m] covers an occupied cell of
    occ (T, S, S) at the same step (reference implementation)."""
    b, t = trajs.shape[:2]
    r0, r1, c0, c1, ok = clipped_footprints(trajs, cfg)
    out = np.zeros((b, t), dtype=bool)
    for i, k in zip(*np.nonzero(ok), strict=True):
        out[i, k] = bool(occ[k, r0[i, k] : r1[i, k] + 1, c0[i, k] : c1[i, k] + 1].any())
    return out


def sparse_grid_hits(
    cells: np.ndarray,
    step: np.ndarray,
    trajs: np.ndarray,
    cfg: MetricsConfig,
    ranges: tuple[np.ndarray, ...] | None = None,
) -> np.ndarray:
    """(B, T) bool, the same answer as `grid_hits(rasterise_boxes(...))` without the grid.

    cells: (K, 4, 2) int32 rounded box corners (`to_cells`); step: (K,) 0-based step of each
    box; trajs: (B, T, 2) [m]. Boxes whose cell bounding box misses a footprint's cell range
    cannot fill a cell under it (the fill stays inside the corners' bounding box); each other
    box is filled into a small window around that box and footprint. ranges: the footprints'
    clipped cell ranges `clipped_footprints(trajs, cfg)`, if already computed.
    """
    b, t = trajs.shape[:2]
    s = cfg.grid_size
    out = np.zeros((b, t), dtype=bool)
    keep = (step >= 0) & (step < t)
    if not keep.any():
        return out
    cells, step = cells[keep], step[keep]
    r0, r1, c0, c1, ok = clipped_footprints(trajs, cfg) if ranges is None else ranges
    lo, hi = cells.min(1), cells.max(1)  # (K, 2) (col, row)
    cand = ok[:, step]
    cand &= (hi[:, 0] >= c0[:, step]) & (lo[:, 0] <= c1[:, step])
    cand &= (hi[:, 1] >= r0[:, step]) & (lo[:, 1] <= r1[:, step])
    for i, j in zip(*np.nonzero(cand), strict=True):
        k = step[j]
        if out[i, k]:
            continue
        # The window spans the box's bounding box and the footprint, inside the grid: cv2
        # clips a polygon at an image edge differently from filling it whole, so a window
        # edge may only cut the polygon where the grid's own edge does.
        top, left = min(int(lo[j, 1]), int(r0[i, k])), min(int(lo[j, 0]), int(c0[i, k]))
        top, left = max(top, 0), max(left, 0)
        bottom = min(max(int(hi[j, 1]), int(r1[i, k])), s - 1)
        right = min(max(int(hi[j, 0]), int(c1[i, k])), s - 1)
        window = np.zeros((bottom - top + 1, right - left + 1), np.uint8)
        cv2.fillPoly(window, [cells[j]], (1,), offset=(-left, -top))
        fr, fc = int(r0[i, k]) - top, int(c0[i, k]) - left
        out[i, k] = bool(window[fr : int(r1[i, k]) - top + 1, fc : int(c1[i, k]) - left + 1].any())
    return out
