"""The BEV encoder (BEVFormer, Li et al. 2022; PPAD §3.1 "BEV Features Module").

Learnable BEV queries B (H x W x C) with a learned positional encoding go through
`num_layers` post-norm layers, each: temporal self-attention with the previous frame's BEV
(`temporal_self_attention.py`), norm, spatial cross-attention into the multi-camera features
(`spatial_cross_attention.py`), norm, feed-forward, norm (BEVFormer's operation order).
Camera features get a learned per-camera and per-level embedding before attention.

Ego status into the BEV (BEVFormer's `can_bus_mlp`, added to every query) is off by default
(`ego_status_in_bev`): with it on, the planner can read the ego speed from the BEV, which
confounds open-loop planning metrics (AD-MLP, Zhai et al. 2023); every result records it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from torch import nn

from learned.perception.bev_grid import BEVGridConfig, bev_normalised_centres, bev_pillar_points
from learned.perception.deformable_attention import MSDeformAttnConfig
from learned.perception.spatial_cross_attention import SpatialCrossAttention, project_pillars
from learned.perception.temporal_self_attention import TemporalSelfAttention

__all__ = ["BEVEncoder", "BEVEncoderConfig", "BEVEncoderLayer"]

CAN_BUS_DIMS = 18  # `ppad_opt.data.ego.can_bus_vector` (BEVFormer's can_bus layout)


@dataclass(frozen=True)
class BEVEncoderConfig:
    """grid: BEV extent, cells and pillar heights; embed_dims: C; num_layers: encoder layers (VAD-
    base 6, VAD-tiny 3); num_heads: attention heads; tsa_points: sampling points per head in
    temporal self-attention (BEVFormer 4); sca_points: per head and level in spatial cross-
    attention, split among the pillar heights (BEVFormer 8 for 4 heights); ffn_dims: feed-
    forward width (BEVFormer 2 C); num_cams: cameras (nuScenes 6); num_levels: camera feature
    levels (VAD-base 4, VAD-tiny 1); ego_status_in_bev: add the CAN-bus vector to the queries
    (module docstring; off)."""

    grid: BEVGridConfig = field(default_factory=BEVGridConfig)
    embed_dims: int = 256
    num_layers: int = 6
    num_heads: int = 8
    tsa_points: int = 4
    sca_points: int = 8
    ffn_dims: int = 512
    dropout: float = 0.1
    num_cams: int = 6
    num_levels: int = 4
    ego_status_in_bev: bool = False

    def __post_init__(self) -> None:
        if self.embed_dims < 2 or self.embed_dims % 2:
            raise ValueError(f"BEVEncoderConfig.embed_dims must be even, got {self.embed_dims}")
        if self.embed_dims % self.num_heads:
            raise ValueError(
                f"BEVEncoderConfig.embed_dims ({self.embed_dims}) must be divisible by "
                f"num_heads ({self.num_heads})"
            )
        for name in ("num_layers", "num_heads", "tsa_points", "ffn_dims", "num_cams"):
            if getattr(self, name) < 1:
                raise ValueError(f"BEVEncoderConfig.{name} must be >= 1")
        if self.num_levels < 1:
            raise ValueError(f"BEVEncoderConfig.num_levels must be >= 1, got {self.num_levels}")
        z = len(self.grid.pillar_z_m)
        if self.sca_points < 1 or self.sca_points % z:
            raise ValueError(
                f"BEVEncoderConfig.sca_points ({self.sca_points}) must be a positive multiple of "
                f"the {z} pillar heights (grid.pillar_z_m)"
            )

    def attention(self, kind: str) -> MSDeformAttnConfig:
        """The deformable-attention sizes of the `tsa` or `sca` sublayer."""
        if kind == "tsa":
            return MSDeformAttnConfig(self.embed_dims, self.num_heads, 1, self.tsa_points, 0.1)
        return MSDeformAttnConfig(
            self.embed_dims, self.num_heads, self.num_levels, self.sca_points, self.dropout
        )


class BEVEncoderLayer(nn.Module):
    """TSA -> norm -> SCA -> norm -> FFN -> norm (post-norm, BEVFormer's order)."""

    def __init__(self, cfg: BEVEncoderConfig) -> None:
        super().__init__()
        c = cfg.embed_dims
        self.temporal = TemporalSelfAttention(cfg.attention("tsa"))
        self.spatial = SpatialCrossAttention(cfg.attention("sca"))
        self.ffn = nn.Sequential(
            nn.Linear(c, cfg.ffn_dims),
            nn.ReLU(inplace=True),
            nn.Dropout(cfg.dropout),
            nn.Linear(cfg.ffn_dims, c),
            nn.Dropout(cfg.dropout),
        )
        self.norms = nn.ModuleList([nn.LayerNorm(c) for _ in range(3)])

    def forward(
        self,
        query: torch.Tensor,
        query_pos: torch.Tensor,
        prev_bev: torch.Tensor | None,
        prev_valid: torch.Tensor | None,
        bev_ref: torch.Tensor,
        bev_hw: tuple[int, int],
        value: torch.Tensor,
        spatial_shapes: list[tuple[int, int]],
        uv: torch.Tensor,
        hit: torch.Tensor,
    ) -> torch.Tensor:
        """(B, Q, C) -> (B, Q, C); arguments as `TemporalSelfAttention` and
        `SpatialCrossAttention` take them."""
        x = self.temporal(query, prev_bev, bev_ref, bev_hw, query_pos, prev_valid)
        x = self.norms[0](x)
        x = self.norms[1](self.spatial(x, value, spatial_shapes, uv, hit, query_pos))
        return self.norms[2](x + self.ffn(x))


class BEVEncoder(nn.Module):
    """Multi-camera features -> BEV features of one frame (module docstring)."""

    def __init__(self, cfg: BEVEncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c, g = cfg.embed_dims, cfg.grid
        self.bev_queries = nn.Parameter(torch.empty(g.num_cells, c))
        self.row_embed = nn.Parameter(torch.empty(g.bev_h, c // 2))  # learned pos, along y
        self.col_embed = nn.Parameter(torch.empty(g.bev_w, c // 2))  # along x
        self.cams_embeds = nn.Parameter(torch.empty(cfg.num_cams, c))
        self.level_embeds = nn.Parameter(torch.empty(cfg.num_levels, c))
        self.can_bus_mlp: nn.Module | None = None
        if cfg.ego_status_in_bev:
            self.can_bus_mlp = nn.Sequential(
                nn.Linear(CAN_BUS_DIMS, c // 2),
                nn.ReLU(inplace=True),
                nn.Linear(c // 2, c),
                nn.ReLU(inplace=True),
                nn.LayerNorm(c),
            )
        self.layers = nn.ModuleList([BEVEncoderLayer(cfg) for _ in range(cfg.num_layers)])
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """BEVFormer's init: queries, positions and embeddings ~ N(0, 1) / uniform."""
        nn.init.normal_(self.bev_queries)
        nn.init.uniform_(self.row_embed)
        nn.init.uniform_(self.col_embed)
        nn.init.normal_(self.cams_embeds)
        nn.init.normal_(self.level_embeds)

    def positional_encoding(self) -> torch.Tensor:
        """(H W, C) learned positional encoding, row-major: [column (x) half, row (y) half]."""
        g = self.cfg.grid
        col = self.col_embed[None, :, :].expand(g.bev_h, -1, -1)
        row = self.row_embed[:, None, :].expand(-1, g.bev_w, -1)
        return torch.cat([col, row], dim=-1).reshape(g.num_cells, -1)

    def forward(
        self,
        feats: Sequence[torch.Tensor],
        lidar2img: torch.Tensor,
        image_hw: tuple[int, int],
        canvas_hw: tuple[int, int] | None = None,
        prev_bev: torch.Tensor | None = None,
        prev_valid: torch.Tensor | None = None,
        can_bus: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The BEV of one frame.

        feats: num_levels camera feature maps (B, N, C, H_l, W_l), computed on the images
        padded at the bottom/right to canvas_hw (H', W') [px] (default image_hw), a multiple
        of every level's stride so that each map covers the canvas exactly; lidar2img:
        (B, N, 4, 4) this frame's planning frame -> pixels; image_hw: (H, W) [px] of the
        unpadded images (pillar points outside them are not seen); prev_bev:
        (B, H W, C) the previous frame's BEV aligned to this frame (`bev_grid.
        align_previous_bev`) or None; prev_valid: (B,) bool where prev_bev exists;
        can_bus: (B, 18), used only with ego_status_in_bev. Returns (B, H W, C), row-major.
        """
        cfg, g = self.cfg, self.cfg.grid
        if len(feats) != cfg.num_levels:
            raise ValueError(f"feats: expected {cfg.num_levels} levels, got {len(feats)}")
        b, n = feats[0].shape[:2]
        if n != cfg.num_cams or feats[0].shape[2] != cfg.embed_dims:
            raise ValueError(
                f"feats[0]: expected (B, N={cfg.num_cams}, C={cfg.embed_dims}, H, W), got "
                f"{tuple(feats[0].shape)}"
            )
        ref = feats[0]
        query = self.bev_queries.to(ref.dtype)[None].expand(b, -1, -1)
        if self.can_bus_mlp is not None:
            if can_bus is None:
                raise ValueError("can_bus is required with ego_status_in_bev")
            query = query + self.can_bus_mlp(can_bus.to(ref.dtype))[:, None, :]
        pos = self.positional_encoding().to(ref.dtype)[None].expand(b, -1, -1)
        values, shapes = [], []
        for level, feat in enumerate(feats):
            h, w = feat.shape[-2:]
            flat = feat.flatten(3).transpose(2, 3)  # (B, N, H W, C)
            flat = flat + self.cams_embeds.to(ref.dtype)[None, :, None, :]
            values.append(flat + self.level_embeds[level].to(ref.dtype))
            shapes.append((int(h), int(w)))
        value = torch.cat(values, dim=2)  # (B, N, S, C)
        pillars = bev_pillar_points(g, ref.device, ref.dtype)
        uv, hit = project_pillars(pillars, lidar2img, image_hw, canvas_hw)
        bev_ref = bev_normalised_centres(g, ref.device, ref.dtype)
        x = query
        for layer in self.layers:
            x = layer(
                x, pos, prev_bev, prev_valid, bev_ref, (g.bev_h, g.bev_w), value, shapes, uv, hit
            )
        return x
