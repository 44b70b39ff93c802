"""VAD's vectorised agent detection head: DETR-style object queries decoded from the BEV.

As BEVFormer's `BEVFormerHead` (which VAD extends): a learnable embedding (num_queries, 2C)
is split into a positional half (query_pos) and a content half (the query); the initial
reference point of each query is sigmoid(Linear(query_pos)), a normalised BEV location.
`num_layers` decoder layers (`learned.heads.vector_decoder.VectorDecoderLayer`: self-attention,
deformable cross-attention into the BEV at the reference point, FFN) each feed their own
classification and regression branches, and the boxes are refined iteratively as Deformable
DETR's `with_box_refine`: layer l predicts uv_l = sigmoid(reg_l[CX:CY+1] + inverse_sigmoid(
ref_l)) and the next layer's reference is uv_l detached (the first reference is not detached,
so the reference projection learns from the first layer's boxes). Every layer's outputs are
kept for the auxiliary losses.

Box code (BEVFormer `normalize_bbox`, the code VAD regresses, `BoxIndex` order): centre x, y
[m, planning frame], log width, log length [log m], centre z [m], log height, sin yaw,
cos yaw, velocity x, y [m/s]. Here yaw is the project's convention (radians counter-clockwise
from +x, `ppad_opt.types`), not mmdet3d's. BEVFormer's reference points are 3D with z
squashed into the point-cloud range; the reference here is 2D (the BEV has no height) and CZ
is regressed directly in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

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

__all__ = [
    "BOX_CODE_SIZE",
    "MIN_BOX_SIZE_M",
    "BoxIndex",
    "DecodedBoxes",
    "DetectionHead",
    "DetectionHeadConfig",
    "DetectionOutput",
    "decode_boxes",
    "encode_boxes",
]


class BoxIndex(IntEnum):
    """Slots of the 10-value box code (module docstring)."""

    CX = 0
    CY = 1
    W_LOG = 2
    L_LOG = 3
    CZ = 4
    H_LOG = 5
    SIN = 6
    COS = 7
    VX = 8
    VY = 9


BOX_CODE_SIZE = len(BoxIndex)
MIN_BOX_SIZE_M = 1e-3
"""Sizes are clamped to this before the log, so a degenerate annotation gives a finite code."""


@dataclass(frozen=True)
class DecodedBoxes:
    """Boxes in physical units: center (..., 3) [m] planning frame; size_wlh (..., 3) [m]
    width, length, height; yaw (...) [rad] ccw from +x; velocity (..., 2) [m/s]."""

    center: torch.Tensor
    size_wlh: torch.Tensor
    yaw: torch.Tensor
    velocity: torch.Tensor


def encode_boxes(
    center: torch.Tensor, size_wlh: torch.Tensor, yaw: torch.Tensor, velocity: torch.Tensor
) -> torch.Tensor:
    """(..., 10) box code (`BoxIndex`) of center (..., 3) [m], size_wlh (..., 3) [m]
    (clamped to >= `MIN_BOX_SIZE_M`), yaw (...) [rad] and velocity (..., 2) [m/s]."""
    log_size = size_wlh.clamp(min=MIN_BOX_SIZE_M).log()
    return torch.cat(
        [
            center[..., :2],
            log_size[..., :2],
            center[..., 2:3],
            log_size[..., 2:3],
            yaw.sin()[..., None],
            yaw.cos()[..., None],
            velocity,
        ],
        dim=-1,
    )


def decode_boxes(code: torch.Tensor) -> DecodedBoxes:
    """`DecodedBoxes` of a (..., 10) box code; yaw = atan2(sin, cos), sizes = exp(log)."""
    if code.shape[-1] != BOX_CODE_SIZE:
        raise ValueError(f"box code must end in {BOX_CODE_SIZE}, got {tuple(code.shape)}")
    i = BoxIndex
    return DecodedBoxes(
        center=code[..., [i.CX, i.CY, i.CZ]],
        size_wlh=code[..., [i.W_LOG, i.L_LOG, i.H_LOG]].exp(),
        yaw=torch.atan2(code[..., i.SIN], code[..., i.COS]),
        velocity=code[..., i.VX : i.VY + 1],
    )


@dataclass(frozen=True)
class DetectionHeadConfig:
    """embed_dims C; num_queries: agent queries (VAD 300); num_layers: decoder layers (VAD
    6, VAD-tiny 3); num_heads: self- and cross-attention heads; num_points: deformable
    sampling points per head; ffn_dims: FFN hidden width; dropout; num_classes: K
    (`DetectionClass`, 10)."""

    embed_dims: int = 256
    num_queries: int = 300
    num_layers: int = 6
    num_heads: int = 8
    num_points: int = 4
    ffn_dims: int = 512
    dropout: float = 0.1
    num_classes: int = 10

    def __post_init__(self) -> None:
        check_positive_fields(
            self,
            (
                "embed_dims",
                "num_queries",
                "num_layers",
                "num_heads",
                "num_points",
                "ffn_dims",
                "num_classes",
            ),
        )


@dataclass(frozen=True)
class DetectionOutput:
    """The detection head's predictions. L = decoder layers, B batch, Nq queries, K classes.

    queries: (B, Nq, C) last-layer agent queries (VAD's agent features for motion/planning);
    logits: (L, B, Nq, K) per-layer class logits (sigmoid scores, no background logit);
    boxes: (L, B, Nq, 10) per-layer box code (`BoxIndex`; CX, CY, CZ in metres of the
    planning frame).
    """

    queries: torch.Tensor
    logits: torch.Tensor
    boxes: torch.Tensor

    def __post_init__(self) -> None:
        if self.logits.ndim != 4 or self.boxes.ndim != 4:
            raise ValueError(
                f"DetectionOutput: logits (L, B, Nq, K) and boxes (L, B, Nq, 10) expected, got "
                f"{tuple(self.logits.shape)} and {tuple(self.boxes.shape)}"
            )
        if self.boxes.shape[:3] != self.logits.shape[:3] or self.boxes.shape[3] != BOX_CODE_SIZE:
            raise ValueError(
                f"DetectionOutput.boxes: expected {(*self.logits.shape[:3], BOX_CODE_SIZE)}, "
                f"got {tuple(self.boxes.shape)}"
            )
        if self.queries.ndim != 3 or self.queries.shape[:2] != self.logits.shape[1:3]:
            raise ValueError(
                f"DetectionOutput.queries: expected (B, Nq, C) = "
                f"{(*self.logits.shape[1:3], 'C')}, got {tuple(self.queries.shape)}"
            )

    @property
    def num_layers(self) -> int:
        return int(self.logits.shape[0])

    @property
    def centers_xy(self) -> torch.Tensor:
        """(B, Nq, 2) [m] planning-frame box centres of the last layer (the agents' current
        positions for the motion and planning modules)."""
        return self.boxes[-1, ..., BoxIndex.CX : BoxIndex.CY + 1]

    @property
    def scores(self) -> torch.Tensor:
        """(B, Nq) the last layer's highest class probability (sigmoid) per query."""
        return self.logits[-1].sigmoid().amax(-1)

    @property
    def labels(self) -> torch.Tensor:
        """(B, Nq) int64 `DetectionClass` of that highest score."""
        return self.logits[-1].argmax(-1)

    def decoded_boxes(self) -> DecodedBoxes:
        """Last-layer boxes in physical units, each field (B, Nq, ...)."""
        return decode_boxes(self.boxes[-1])


class DetectionHead(nn.Module):
    """Agent queries -> boxes and classes per decoder layer (module docstring).

    grid: the BEV grid the input BEV lives on (its ranges convert the normalised refined
    references into metres).
    """

    def __init__(self, cfg: DetectionHeadConfig, grid: BEVGridConfig) -> None:
        super().__init__()
        self.cfg, self.grid = cfg, grid
        c = cfg.embed_dims
        self.query_embedding = nn.Embedding(cfg.num_queries, 2 * c)
        self.reference_points = nn.Linear(c, 2)
        self.layers = nn.ModuleList(
            VectorDecoderLayer(c, cfg.num_heads, cfg.num_points, cfg.ffn_dims, cfg.dropout)
            for _ in range(cfg.num_layers)
        )
        self.cls_branches = nn.ModuleList(
            classification_branch(c, cfg.num_classes) for _ in range(cfg.num_layers)
        )
        self.reg_branches = nn.ModuleList(
            regression_branch(c, BOX_CODE_SIZE) for _ in range(cfg.num_layers)
        )
        nn.init.xavier_uniform_(self.reference_points.weight)
        nn.init.zeros_(self.reference_points.bias)

    def forward(self, bev: torch.Tensor) -> DetectionOutput:
        """bev: (B, H * W, C) row-major BEV features on `grid`. Returns `DetectionOutput`."""
        cfg, grid = self.cfg, self.grid
        c = cfg.embed_dims
        if bev.ndim != 3 or bev.shape[1:] != (grid.num_cells, c):
            raise ValueError(
                f"bev must have shape (B, H * W = {grid.num_cells}, C = {c}), got "
                f"{tuple(bev.shape)}"
            )
        b = bev.shape[0]
        pos, query = self.query_embedding.weight.split(c, dim=1)
        pos, query = pos[None].expand(b, -1, -1), query[None].expand(b, -1, -1)
        ref = self.reference_points(pos).sigmoid()  # (B, Nq, 2) normalised (u, v)
        shape = [(grid.bev_h, grid.bev_w)]
        logits, boxes = [], []
        for layer, cls_branch, reg_branch in zip(
            self.layers, self.cls_branches, self.reg_branches, strict=True
        ):
            query = layer(query, pos, bev, ref, shape)
            reg = reg_branch(query)
            uv = (reg[..., : BoxIndex.CY + 1] + inverse_sigmoid(ref)).sigmoid()
            boxes.append(torch.cat([normalised_to_xy(uv, grid), reg[..., BoxIndex.CY + 1 :]], -1))
            logits.append(cls_branch(query))
            ref = uv.detach()
        return DetectionOutput(queries=query, logits=torch.stack(logits), boxes=torch.stack(boxes))
