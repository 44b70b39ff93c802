"""The DETR-style decoder layer and prediction branches shared by VAD's detection and map heads.

BEVFormer's `DetectionTransformerDecoder` and MapTR's `MapTRDecoder` (both used by VAD) stack
`DetrTransformerDecoderLayer`s with operation order (self_attn, norm, cross_attn, norm, ffn,
norm): multi-head self-attention among the queries (query_pos added to queries and keys, not
to the values; dropout on the attention weights and on the output, residual), LayerNorm,
deformable cross-attention into the BEV at each query's reference point (one level, mmcv
`CustomMSDeformableAttention`: `MSDeformAttn` here, residual inside), LayerNorm, FFN
(Linear-ReLU-Dropout-Linear-Dropout, residual), LayerNorm.

Branches, as BEVFormer / MapTR heads build them with `num_reg_fcs = 2`: classification
Linear-LN-ReLU x 2 then Linear to the classes (bias at the 0.01 prior, mmcv
`bias_init_with_prob`); regression Linear-ReLU x 2 then Linear to the code size. With box
refinement every layer has its own branches. `inverse_sigmoid` is mmdet's (eps 1e-5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from learned.perception.bev_grid import BEVGridConfig
from learned.perception.deformable_attention import MSDeformAttn, MSDeformAttnConfig

__all__ = [
    "PRIOR_PROB",
    "VectorDecoderLayer",
    "check_positive_fields",
    "classification_branch",
    "inverse_sigmoid",
    "normalised_to_xy",
    "regression_branch",
]

PRIOR_PROB = 0.01
"""Initial foreground probability of every class logit (focal-loss prior, Lin et al. 2017)."""


def check_positive_fields(cfg: object, names: Sequence[str]) -> None:
    """Raise ValueError naming `Class.field` unless every named int field of `cfg` is >= 1,
    `cfg.dropout` is in [0, 1) and `cfg.embed_dims` is divisible by `cfg.num_heads`."""
    owner = type(cfg).__name__
    for name in names:
        value = getattr(cfg, name)
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{owner}.{name} must be an int >= 1, got {value!r}")
    dropout = cfg.dropout  # type: ignore[attr-defined]
    if not 0.0 <= dropout < 1.0:
        raise ValueError(f"{owner}.dropout must be in [0, 1), got {dropout}")
    embed_dims, num_heads = cfg.embed_dims, cfg.num_heads  # type: ignore[attr-defined]
    if embed_dims % num_heads:
        raise ValueError(
            f"{owner}.embed_dims ({embed_dims}) must be divisible by num_heads ({num_heads})"
        )


def inverse_sigmoid(x: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """log(x / (1 - x)) with x clamped to [0, 1] and both sides to >= eps (mmdet)."""
    x = x.clamp(0.0, 1.0)
    return torch.log(x.clamp(min=eps) / (1.0 - x).clamp(min=eps))


def normalised_to_xy(uv: torch.Tensor, grid: BEVGridConfig) -> torch.Tensor:
    """(..., 2) normalised BEV (u, v) -> (..., 2) [m] planning-frame (x, y); the inverse of
    `learned.perception.bev_grid.xy_to_normalised`."""
    (x0, x1), (y0, y1) = grid.x_range_m, grid.y_range_m
    return torch.stack([x0 + uv[..., 0] * (x1 - x0), y0 + uv[..., 1] * (y1 - y0)], dim=-1)


def classification_branch(embed_dims: int, num_classes: int) -> nn.Sequential:
    """(..., C) -> (..., K) logits: (Linear-LN-ReLU) x 2, Linear; last bias at the prior."""
    layers: list[nn.Module] = []
    for _ in range(2):
        layers += [nn.Linear(embed_dims, embed_dims), nn.LayerNorm(embed_dims), nn.ReLU()]
    last = nn.Linear(embed_dims, num_classes)
    nn.init.constant_(last.bias, -math.log((1.0 - PRIOR_PROB) / PRIOR_PROB))
    return nn.Sequential(*layers, last)


def regression_branch(embed_dims: int, code_size: int) -> nn.Sequential:
    """(..., C) -> (..., code_size): (Linear-ReLU) x 2, Linear."""
    layers: list[nn.Module] = []
    for _ in range(2):
        layers += [nn.Linear(embed_dims, embed_dims), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(embed_dims, code_size))


class VectorDecoderLayer(nn.Module):
    """One decoder layer (module docstring): self-attention, deformable BEV cross-attention,
    FFN, each followed by LayerNorm.

    embed_dims C; num_heads for both attentions; num_points: deformable sampling points per
    head; ffn_dims: FFN hidden width; dropout: attention-weight, output and FFN dropout.
    """

    def __init__(
        self, embed_dims: int, num_heads: int, num_points: int, ffn_dims: int, dropout: float
    ) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(
            embed_dims, num_heads, dropout=dropout, batch_first=True
        )
        self.self_attn_drop = nn.Dropout(dropout)
        self.cross_attn = MSDeformAttn(
            MSDeformAttnConfig(embed_dims, num_heads, 1, num_points, dropout)
        )
        self.ffn = nn.Sequential(
            nn.Linear(embed_dims, ffn_dims),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(ffn_dims, embed_dims),
            nn.Dropout(dropout),
        )
        self.norms = nn.ModuleList(nn.LayerNorm(embed_dims) for _ in range(3))

    def forward(
        self,
        query: torch.Tensor,
        query_pos: torch.Tensor,
        bev: torch.Tensor,
        reference_points: torch.Tensor,
        bev_shape: Sequence[tuple[int, int]],
    ) -> torch.Tensor:
        """(B, Q, C) updated queries.

        query / query_pos: (B, Q, C); bev: (B, H * W, C) row-major BEV features;
        reference_points: (B, Q, 2) normalised BEV (u, v) (`learned.perception.bev_grid`);
        bev_shape: [(H, W)].
        """
        qk = query + query_pos
        attn, _ = self.self_attn(qk, qk, query, need_weights=False)
        query = self.norms[0](query + self.self_attn_drop(attn))
        query = self.norms[1](
            self.cross_attn(query, bev, reference_points, bev_shape, query_pos=query_pos)
        )
        return self.norms[2](query + self.ffn(query))
