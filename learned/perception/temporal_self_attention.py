"""BEVFormer's temporal self-attention: BEV queries read the previous BEV and themselves.

The value is the pair (previous BEV aligned to the current frame by ego motion, current
queries); each query predicts sampling offsets and weights for both from [previous BEV,
query + pos] (2C inputs), samples both around its own cell (deformable attention, one BEV
level) and averages the two results, then projection, dropout and the residual. Without a
previous BEV (a scene's first frame) the queries stand in for it, as in BEVFormer.
"""

from __future__ import annotations

import torch
from torch import nn

from learned.perception.deformable_attention import (
    MSDeformAttnConfig,
    initial_offsets,
    ms_deform_attn,
)

__all__ = ["TemporalSelfAttention"]

_QUEUE = 2  # BEVFormer's num_bev_queue: previous BEV and current queries


class TemporalSelfAttention(nn.Module):
    """Temporal self-attention over (previous BEV, current queries) (module docstring).

    cfg: sizes; cfg.num_levels must be 1 (the BEV is one map).
    """

    def __init__(self, cfg: MSDeformAttnConfig) -> None:
        super().__init__()
        if cfg.num_levels != 1:
            raise ValueError(f"TemporalSelfAttention needs num_levels 1, got {cfg.num_levels}")
        self.cfg = cfg
        c, n_samples = cfg.embed_dims, _QUEUE * cfg.num_heads * cfg.num_points
        self.value_proj = nn.Linear(c, c)
        self.sampling_offsets = nn.Linear(_QUEUE * c, n_samples * 2)
        self.attention_weights = nn.Linear(_QUEUE * c, n_samples)
        self.output_proj = nn.Linear(c, c)
        self.dropout = nn.Dropout(cfg.dropout)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Deformable DETR's init, the same offsets for both queue entries."""
        cfg = self.cfg
        with torch.no_grad():
            nn.init.zeros_(self.sampling_offsets.weight)
            grid = initial_offsets(cfg.num_heads, 1, cfg.num_points)  # (heads, 1, P, 2)
            bias = grid[:, None].expand(cfg.num_heads, _QUEUE, 1, cfg.num_points, 2)
            self.sampling_offsets.bias.copy_(bias.reshape(-1))
            nn.init.zeros_(self.attention_weights.weight)
            nn.init.zeros_(self.attention_weights.bias)
            for proj in (self.value_proj, self.output_proj):
                nn.init.xavier_uniform_(proj.weight)
                nn.init.zeros_(proj.bias)

    def forward(
        self,
        query: torch.Tensor,
        prev_bev: torch.Tensor | None,
        reference_points: torch.Tensor,
        bev_hw: tuple[int, int],
        query_pos: torch.Tensor | None = None,
        prev_valid: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """query: (B, Q, C) current BEV queries (Q = H W, row-major); prev_bev: (B, Q, C) the
        previous BEV aligned to this frame, or None; reference_points: (Q, 2) normalised
        (u, v) cell centres (`bev_grid.bev_normalised_centres`); bev_hw: (H, W);
        query_pos: (B, Q, C); prev_valid: (B,) bool, False where a sample has no previous
        frame (its queries stand in for prev_bev). Returns (B, Q, C)."""
        b, q, c = query.shape
        if prev_bev is None:
            prev_bev = query
        elif prev_valid is not None:
            prev_bev = torch.where(prev_valid[:, None, None], prev_bev, query)
        if prev_bev.shape != query.shape:
            raise ValueError(
                f"prev_bev: expected {tuple(query.shape)} like the query, got "
                f"{tuple(prev_bev.shape)}"
            )
        if reference_points.shape != (q, 2):
            raise ValueError(
                f"reference_points: expected ({q}, 2), got {tuple(reference_points.shape)}"
            )
        cfg = self.cfg
        heads, points = cfg.num_heads, cfg.num_points
        residual = query
        if query_pos is not None:
            query = query + query_pos
        value = self.value_proj(torch.stack([prev_bev, residual]))  # values without the pos
        value = value.view(_QUEUE * b, q, heads, c // heads)  # queue-major: prev, then current
        heads_in = torch.cat([prev_bev, query], dim=-1)
        offsets = self.sampling_offsets(heads_in).view(b, q, heads, _QUEUE, 1, points, 2)
        logits = self.attention_weights(heads_in).view(b, q, heads, _QUEUE, points)
        weights = logits.softmax(-1).view(b, q, heads, _QUEUE, 1, points)
        h, w = bev_hw
        ref = reference_points.to(query.dtype)[None, :, None, None, None, None, :]
        locations = ref + offsets / query.new_tensor([w, h])
        locations = locations.permute(3, 0, 1, 2, 4, 5, 6).flatten(0, 1)  # (2 B, Q, heads, 1, P, 2)
        weights = weights.permute(3, 0, 1, 2, 4, 5).flatten(0, 1)
        out = ms_deform_attn(value, [(h, w)], locations, weights)  # (2 B, Q, C)
        out = out.view(_QUEUE, b, q, c).mean(0)
        return residual + self.dropout(self.output_proj(out))
