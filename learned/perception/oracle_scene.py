"""Oracle perception: agent, map and BEV tokens encoded from the ground truth (no cameras).

`perception: oracle` isolates the planner: the prediction-planning module gets what a perfect
perception stack would give it, so its own contribution (iterative vs one-shot, key-object
attention, the losses) can be measured on a CPU in minutes. Inputs are the `Batch` GT fields;
the output is the planner's `SceneTokens`:

- agent tokens: an MLP on each GT box (centre / grid extent, log size, sin/cos yaw, velocity,
  class one-hot); agent positions are the GT centres;
- map tokens: an MLP on each GT polyline (its N points normalised by the grid, class one-hot);
- BEV: a raster of the GT scene on the BEV grid (channel per map class: 1 - d / cell at
  distance d from the polyline, 0 beyond a cell; one channel of agent-box occupancy; the
  normalised cell coordinates, CoordConv style), then two 3x3 convs to C channels.

Rasters are computed without gradients (they are inputs, not predictions).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from learned.perception.bev_grid import BEVGridConfig, bev_cell_centres, bev_normalised_centres
from learned.planning.scene_tokens import SceneTokens
from ppad_opt.data.batch import Batch
from ppad_opt.types import DetectionClass, MapClass

__all__ = ["OracleScene", "OracleSceneConfig", "rasterise_scene"]

_SPEED_SCALE_MPS = 10.0  # velocities are divided by this before the MLP


@dataclass(frozen=True)
class OracleSceneConfig:
    """embed_dims: C of the tokens and the BEV; hidden_dims: MLP / conv width."""

    embed_dims: int = 256
    hidden_dims: int = 256

    def __post_init__(self) -> None:
        if self.embed_dims < 1 or self.hidden_dims < 1:
            raise ValueError("OracleSceneConfig.embed_dims and hidden_dims must be >= 1")


def _segment_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Distance [m] of points p (Q, 1, 2) to segments a -> b (1, S, 2): (Q, S)."""
    ab = b - a
    t = ((p - a) * ab).sum(-1) / ab.square().sum(-1).clamp(min=1e-9)
    closest = a + t.clamp(0.0, 1.0)[..., None] * ab
    return (p - closest).norm(dim=-1)


def rasterise_scene(batch: Batch, grid: BEVGridConfig) -> torch.Tensor:
    """(B, len(MapClass) + 1, H, W) GT raster (module docstring), float in [0, 1]."""
    with torch.no_grad():
        dtype = batch.map_points.dtype if batch.map_points.is_floating_point() else torch.float32
        cells = bev_cell_centres(grid, batch.map_points.device, dtype)  # (HW, 2)
        cell_m = min(grid.cell_size_m)
        b = batch.batch_size
        out = cells.new_zeros(b, len(MapClass) + 1, grid.num_cells)
        for i in range(b):
            pts, lab, ok = batch.map_points[i].to(dtype), batch.map_label[i], batch.map_valid[i]
            for cls in MapClass:
                sel = ok & (lab == int(cls))
                if sel.any():
                    lines = pts[sel]  # (m, N, 2)
                    a = lines[:, :-1].reshape(1, -1, 2)
                    bb = lines[:, 1:].reshape(1, -1, 2)
                    d = _segment_distance(cells[:, None, :], a, bb).min(-1).values
                    out[i, int(cls)] = (1.0 - d / cell_m).clamp(min=0.0)
            valid = batch.agent_valid[i]
            if valid.any():
                centre = batch.agent_center[i, valid, :2].to(dtype)  # (a, 2)
                yaw = batch.agent_yaw[i, valid].to(dtype)
                wl = batch.agent_size_wlh[i, valid, :2].to(dtype)
                rel = cells[:, None, :] - centre[None]  # (HW, a, 2)
                c, s = yaw.cos(), yaw.sin()
                along = rel[..., 0] * c + rel[..., 1] * s  # length axis
                across = -rel[..., 0] * s + rel[..., 1] * c
                inside = (along.abs() <= wl[:, 1] / 2) & (across.abs() <= wl[:, 0] / 2)
                out[i, -1] = inside.any(-1).to(dtype)
        return out.view(b, -1, grid.bev_h, grid.bev_w)


class OracleScene(nn.Module):
    """GT agents, map and raster -> tokens (module docstring). bev False: no raster encoder
    (for planners that read no BEV); the tokens' BEV is then zeros."""

    def __init__(
        self, cfg: OracleSceneConfig, grid: BEVGridConfig, num_map_points: int, bev: bool = True
    ) -> None:
        super().__init__()
        self.cfg, self.grid = cfg, grid
        c, h = cfg.embed_dims, cfg.hidden_dims
        agent_in = 2 + 1 + 3 + 2 + 2 + len(DetectionClass)
        self.agent_mlp = nn.Sequential(
            nn.Linear(agent_in, h), nn.ReLU(inplace=True), nn.Linear(h, c), nn.LayerNorm(c)
        )
        map_in = 2 * num_map_points + len(MapClass)
        self.map_mlp = nn.Sequential(
            nn.Linear(map_in, h), nn.ReLU(inplace=True), nn.Linear(h, c), nn.LayerNorm(c)
        )
        raster_in = len(MapClass) + 1 + 2
        self.bev_conv: nn.Module | None = None
        if bev:
            self.bev_conv = nn.Sequential(
                nn.Conv2d(raster_in, h, 3, padding=1),
                nn.ReLU(inplace=True),
                nn.Conv2d(h, c, 3, padding=1),
            )
        self.num_map_points = num_map_points

    def _extent(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        g = self.grid
        lo = like.new_tensor([g.x_range_m[0], g.y_range_m[0]])
        hi = like.new_tensor([g.x_range_m[1], g.y_range_m[1]])
        return lo, hi - lo

    def forward(self, batch: Batch, ego_status: torch.Tensor | None = None) -> SceneTokens:
        """The planner's inputs from the GT of `batch`; ego_status (B, 9) is passed through."""
        dtype = batch.agent_center.dtype
        lo, span = self._extent(batch.agent_center)
        xy = batch.agent_center[..., :2]
        label = batch.agent_label.clamp(min=0)
        agent_feat = torch.cat(
            [
                (xy - lo) / span * 2.0 - 1.0,
                batch.agent_center[..., 2:3] / 2.0,
                batch.agent_size_wlh.clamp(min=1e-2).log(),
                torch.stack([batch.agent_yaw.sin(), batch.agent_yaw.cos()], dim=-1),
                batch.agent_velocity / _SPEED_SCALE_MPS,
                nn.functional.one_hot(label, len(DetectionClass)).to(dtype),
            ],
            dim=-1,
        )
        agent_feat = agent_feat * batch.agent_valid[..., None].to(dtype)
        pts = batch.map_points
        if pts.shape[2] != self.num_map_points:
            raise ValueError(
                f"batch.map_points: expected {self.num_map_points} points per element, got "
                f"{pts.shape[2]}"
            )
        map_label = batch.map_label.clamp(min=0)
        map_feat = torch.cat(
            [
                ((pts - lo) / span * 2.0 - 1.0).flatten(2),
                nn.functional.one_hot(map_label, len(MapClass)).to(pts.dtype),
            ],
            dim=-1,
        )
        map_feat = map_feat * batch.map_valid[..., None].to(pts.dtype)
        g = self.grid
        if self.bev_conv is None:  # the planner reads no BEV: zeros keep SceneTokens complete
            bev = xy.new_zeros(xy.shape[0], g.num_cells, self.cfg.embed_dims)
        else:
            raster = rasterise_scene(batch, g).to(dtype)
            coords = bev_normalised_centres(g, raster.device, dtype).T.reshape(2, g.bev_h, g.bev_w)
            raster = torch.cat([raster, coords[None].expand(raster.shape[0], -1, -1, -1)], dim=1)
            bev = self.bev_conv(raster).flatten(2).transpose(1, 2)
        return SceneTokens(
            agent_queries=self.agent_mlp(agent_feat),
            agent_xy=xy,
            agent_valid=batch.agent_valid,
            map_queries=self.map_mlp(map_feat),
            map_points=pts,
            map_valid=batch.map_valid,
            bev=bev,
            grid=self.grid,
            ego_status=ego_status,
        )
