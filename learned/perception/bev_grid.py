"""The BEV grid: cell geometry, pillar points and ego-motion alignment of a previous BEV.

The grid covers the perception range of the planning frame (LiDAR_TOP: x right, y forward;
VAD: x in [-15, 15] m, y in [-30, 30] m). A BEV map is (B, C, H, W) with row i along y and
column j along x, row 0 at y_min and column 0 at x_min, so the normalised coordinate of a
point is (u, v) = ((x - x_min) / (x_max - x_min), (y - y_min) / (y_max - y_min)) and
`grid_sample` (align_corners=False) reads it at the same place: cell (i, j) has its centre at
((j + 0.5) / W, (i + 0.5) / H). Flattened BEV queries (B, H * W, C) are in row-major order.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

__all__ = [
    "BEVGridConfig",
    "align_previous_bev",
    "bev_cell_centres",
    "bev_normalised_centres",
    "bev_pillar_points",
    "xy_to_normalised",
]


@dataclass(frozen=True)
class BEVGridConfig:
    """x_range_m / y_range_m: (min, max) [m] of the grid in the planning frame (VAD pc_range);
    bev_h / bev_w: cells along y / x (VAD-base 200 x 200, VAD-tiny 100 x 100); pillar_z_m:
    heights [m] of the points each BEV cell projects into the cameras (BEVFormer's pillar
    anchors; the LiDAR is ~1.84 m above the ground, so z = -1.84 m is the road surface)."""

    x_range_m: tuple[float, float] = (-15.0, 15.0)
    y_range_m: tuple[float, float] = (-30.0, 30.0)
    bev_h: int = 200
    bev_w: int = 200
    pillar_z_m: tuple[float, ...] = (-1.8, -0.6, 0.6, 1.8)

    def __post_init__(self) -> None:
        for name in ("x_range_m", "y_range_m"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"BEVGridConfig.{name} must be (min, max) with min < max")
        if self.bev_h < 1 or self.bev_w < 1:
            raise ValueError(f"BEVGridConfig.bev_h / bev_w must be >= 1, got {self.bev_h}")
        if not self.pillar_z_m:
            raise ValueError("BEVGridConfig.pillar_z_m must name at least one height")

    @property
    def num_cells(self) -> int:
        return self.bev_h * self.bev_w

    @property
    def cell_size_m(self) -> tuple[float, float]:
        """(along x, along y) [m]."""
        return (
            (self.x_range_m[1] - self.x_range_m[0]) / self.bev_w,
            (self.y_range_m[1] - self.y_range_m[0]) / self.bev_h,
        )


def bev_normalised_centres(
    cfg: BEVGridConfig, device: torch.device | None = None, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """(H * W, 2) normalised (u, v) in (0, 1) of the cell centres, row-major."""
    v = (torch.arange(cfg.bev_h, device=device, dtype=dtype) + 0.5) / cfg.bev_h
    u = (torch.arange(cfg.bev_w, device=device, dtype=dtype) + 0.5) / cfg.bev_w
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    return torch.stack([uu, vv], dim=-1).reshape(-1, 2)


def bev_cell_centres(
    cfg: BEVGridConfig, device: torch.device | None = None, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """(H * W, 2) [m] planning-frame (x, y) of the cell centres, row-major."""
    uv = bev_normalised_centres(cfg, device, dtype)
    (x0, x1), (y0, y1) = cfg.x_range_m, cfg.y_range_m
    return torch.stack([x0 + uv[:, 0] * (x1 - x0), y0 + uv[:, 1] * (y1 - y0)], dim=-1)


def xy_to_normalised(xy: torch.Tensor, cfg: BEVGridConfig) -> torch.Tensor:
    """(..., 2) [m] planning-frame (x, y) -> (..., 2) normalised (u, v) (outside the grid:
    outside [0, 1])."""
    (x0, x1), (y0, y1) = cfg.x_range_m, cfg.y_range_m
    return torch.stack([(xy[..., 0] - x0) / (x1 - x0), (xy[..., 1] - y0) / (y1 - y0)], dim=-1)


def bev_pillar_points(
    cfg: BEVGridConfig, device: torch.device | None = None, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """(H * W, Z, 3) [m] planning-frame points of every cell's pillar (Z = len(pillar_z_m))."""
    xy = bev_cell_centres(cfg, device, dtype)
    z = torch.tensor(cfg.pillar_z_m, device=device, dtype=xy.dtype)
    xy = xy[:, None, :].expand(-1, z.shape[0], -1)
    return torch.cat([xy, z[None, :, None].expand(xy.shape[0], -1, 1)], dim=-1)


def align_previous_bev(
    prev_bev: torch.Tensor, current_from_prev: torch.Tensor, cfg: BEVGridConfig
) -> torch.Tensor:
    """The previous frame's BEV resampled on the current frame's grid (ego-motion alignment).

    prev_bev: (B, C, H, W) in the previous planning frame; current_from_prev: (B, 4, 4) maps
    previous-frame points to current-frame points. Each current cell centre p is read at
    current_from_prev^-1 p in the previous map (bilinear, zeros where that lies outside).
    Returns (B, C, H, W); the identity transform returns prev_bev exactly.
    """
    if prev_bev.ndim != 4 or prev_bev.shape[-2:] != (cfg.bev_h, cfg.bev_w):
        raise ValueError(
            f"prev_bev: expected (B, C, {cfg.bev_h}, {cfg.bev_w}), got {tuple(prev_bev.shape)}"
        )
    if current_from_prev.shape != (prev_bev.shape[0], 4, 4):
        raise ValueError(
            f"current_from_prev: expected ({prev_bev.shape[0]}, 4, 4), "
            f"got {tuple(current_from_prev.shape)}"
        )
    t = current_from_prev.to(prev_bev.dtype)
    rot, trans = t[:, :2, :2], t[:, :2, 3]
    centres = bev_cell_centres(cfg, prev_bev.device, prev_bev.dtype)  # (HW, 2)
    # planar inverse: p_prev = R^T (p_cur - t) (ego motion is a yaw and a translation)
    prev_xy = torch.einsum("bji,bqj->bqi", rot, centres[None] - trans[:, None, :])
    grid = 2.0 * xy_to_normalised(prev_xy, cfg) - 1.0
    grid = grid.reshape(-1, cfg.bev_h, cfg.bev_w, 2)
    return F.grid_sample(prev_bev, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
