"""VAD's vectorised map head: MapTR hierarchical queries decoded from the BEV into polylines.

As MapTR's `MapTRHead` with `query_embed_type='instance_pts'` (VAD's map decoder): an
instance embedding (num_vectors, 2C) and a point embedding (num_points, 2C) are summed for
every (instance, point) pair, giving num_vectors * num_points point queries, each split into
a positional half (query_pos) and a content half. Each point query has its own reference
point sigmoid(Linear(query_pos)) (normalised BEV). The decoder layers are the detection
head's (`learned.heads.vector_decoder.VectorDecoderLayer`): self-attention over all point queries
of a sample, deformable cross-attention into the BEV at each point's reference, FFN. Per
layer, the class logits come from the mean of each instance's point queries and the points
from a regression branch on every point query, refined iteratively as MapTR does (Deformable
DETR box refinement on 2D points: uv_l = sigmoid(reg_l + inverse_sigmoid(ref_l)), the next
reference uv_l detached; the first reference is not detached). Points are returned in metres
of the planning frame (MapTR's normalised points mapped through the grid ranges, its
`denormalize_2d_pts`). VAD's map queries for motion and planning are the last layer's point
queries averaged per instance.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from learned.heads.vector_decoder import (
    VectorDecoderLayer,
    check_positive_fields,
    classification_branch,
    inverse_sigmoid,
    normalised_to_xy,
    regression_branch,
)
from learned.perception.bev_grid import BEVGridConfig

__all__ = ["MapHead", "MapHeadConfig", "MapOutput"]


@dataclass(frozen=True)
class MapHeadConfig:
    """embed_dims C; num_vectors: map instance queries (VAD 100); num_points: points per
    instance (20, the GT's `map_fixed_ptsnum_per_gt_line`); num_layers (VAD 6, VAD-tiny 3);
    num_heads; num_deform_points: deformable sampling points per head; ffn_dims; dropout;
    num_classes: 3 (`MapClass`)."""

    embed_dims: int = 256
    num_vectors: int = 100
    num_points: int = 20
    num_layers: int = 6
    num_heads: int = 8
    num_deform_points: int = 4
    ffn_dims: int = 512
    dropout: float = 0.1
    num_classes: int = 3

    def __post_init__(self) -> None:
        check_positive_fields(
            self,
            (
                "embed_dims",
                "num_vectors",
                "num_points",
                "num_layers",
                "num_heads",
                "num_deform_points",
                "ffn_dims",
                "num_classes",
            ),
        )
        if self.num_points < 2:
            raise ValueError(f"MapHeadConfig.num_points must be >= 2, got {self.num_points}")


@dataclass(frozen=True)
class MapOutput:
    """The map head's predictions. L layers, B batch, Nv instances, Np points, K classes.

    queries: (B, Nv, C) last-layer point queries averaged per instance (VAD's map queries);
    point_queries: (B, Nv, Np, C) last layer; logits: (L, B, Nv, K) per layer;
    points: (L, B, Nv, Np, 2) [m] planning-frame (x, y) per layer, ordered along the element.
    """

    queries: torch.Tensor
    point_queries: torch.Tensor
    logits: torch.Tensor
    points: torch.Tensor

    def __post_init__(self) -> None:
        if self.logits.ndim != 4 or self.points.ndim != 5 or self.points.shape[-1] != 2:
            raise ValueError(
                f"MapOutput: logits (L, B, Nv, K) and points (L, B, Nv, Np, 2) expected, got "
                f"{tuple(self.logits.shape)} and {tuple(self.points.shape)}"
            )
        if self.points.shape[:3] != self.logits.shape[:3]:
            raise ValueError(
                f"MapOutput.points: leading dims {tuple(self.points.shape[:3])} differ from "
                f"logits' {tuple(self.logits.shape[:3])}"
            )
        if self.queries.ndim != 3 or self.queries.shape[:2] != self.logits.shape[1:3]:
            raise ValueError(
                f"MapOutput.queries: expected (B, Nv, C) with (B, Nv) = "
                f"{tuple(self.logits.shape[1:3])}, got {tuple(self.queries.shape)}"
            )

    @property
    def num_layers(self) -> int:
        return int(self.logits.shape[0])

    @property
    def points_xy(self) -> torch.Tensor:
        """(B, Nv, Np, 2) [m] the last layer's points."""
        return self.points[-1]

    @property
    def scores(self) -> torch.Tensor:
        """(B, Nv) the last layer's highest class probability (sigmoid) per instance."""
        return self.logits[-1].sigmoid().amax(-1)

    @property
    def labels(self) -> torch.Tensor:
        """(B, Nv) int64 `MapClass` of that highest score."""
        return self.logits[-1].argmax(-1)


class MapHead(nn.Module):
    """Hierarchical instance x point queries -> classified polylines per layer (module
    docstring). grid: the BEV grid of the input BEV (normalised points -> metres)."""

    def __init__(self, cfg: MapHeadConfig, grid: BEVGridConfig) -> None:
        super().__init__()
        self.cfg, self.grid = cfg, grid
        c = cfg.embed_dims
        self.instance_embedding = nn.Embedding(cfg.num_vectors, 2 * c)
        self.point_embedding = nn.Embedding(cfg.num_points, 2 * c)
        self.reference_points = nn.Linear(c, 2)
        self.layers = nn.ModuleList(
            VectorDecoderLayer(c, cfg.num_heads, cfg.num_deform_points, cfg.ffn_dims, cfg.dropout)
            for _ in range(cfg.num_layers)
        )
        self.cls_branches = nn.ModuleList(
            classification_branch(c, cfg.num_classes) for _ in range(cfg.num_layers)
        )
        self.reg_branches = nn.ModuleList(regression_branch(c, 2) for _ in range(cfg.num_layers))
        nn.init.xavier_uniform_(self.reference_points.weight)
        nn.init.zeros_(self.reference_points.bias)

    def forward(self, bev: torch.Tensor) -> MapOutput:
        """bev: (B, H * W, C) row-major BEV features on `grid`. Returns `MapOutput`."""
        cfg, grid = self.cfg, self.grid
        c, nv, np_ = cfg.embed_dims, cfg.num_vectors, cfg.num_points
        if bev.ndim != 3 or bev.shape[1:] != (grid.num_cells, c):
            raise ValueError(
                f"bev must have shape (B, H * W = {grid.num_cells}, C = {c}), got "
                f"{tuple(bev.shape)}"
            )
        b = bev.shape[0]
        embed = self.instance_embedding.weight[:, None] + self.point_embedding.weight[None]
        pos, query = embed.flatten(0, 1).split(c, dim=1)  # (Nv * Np, C) each
        pos, query = pos[None].expand(b, -1, -1), query[None].expand(b, -1, -1)
        ref = self.reference_points(pos).sigmoid()  # (B, Nv * Np, 2) normalised (u, v)
        shape = [(grid.bev_h, grid.bev_w)]
        logits, points = [], []
        for layer, cls_branch, reg_branch in zip(
            self.layers, self.cls_branches, self.reg_branches, strict=True
        ):
            query = layer(query, pos, bev, ref, shape)
            uv = (reg_branch(query) + inverse_sigmoid(ref)).sigmoid()
            points.append(normalised_to_xy(uv, grid).view(b, nv, np_, 2))
            logits.append(cls_branch(query.view(b, nv, np_, c).mean(2)))
            ref = uv.detach()
        point_queries = query.view(b, nv, np_, c)
        return MapOutput(
            queries=point_queries.mean(2),
            point_queries=point_queries,
            logits=torch.stack(logits),
            points=torch.stack(points),
        )
