"""Deformable attention of a few queries into a large map: the value projection after sampling.

`MSDeformAttn.forward` projects every value position (value_proj: S x C x C multiply-adds,
S = 1250 for the tiny BEV) and then samples Q x heads x L x P of them. The Planning process
has 3 ego queries, which sample 48 points of the BEV, so almost all of that projection is
thrown away, six times per forward. Sampling is linear and the projection affine, so per head
h (weights W_h (d, C), bias b_h) and attention weights a summing to 1 over the points:

    sum_p a_p sample_p(W_h v + b_h) = W_h (sum_p a_p sample_p(v)) + b_h sum_p a_p sample_p(1)

where sample_p(1) is the bilinear weight that falls inside the map (less than 1 near its edge:
zero padding). `deform_attn_project_after` samples the raw C channels plus a ones channel,
sums them with the attention weights and projects each head's result: the module's own output
up to float rounding, with the same weights and gradients.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

from learned.perception.deformable_attention import MSDeformAttn

__all__ = ["deform_attn_project_after", "sampling_maps"]


def sampling_maps(
    value: torch.Tensor, spatial_shapes: Sequence[tuple[int, int]]
) -> list[torch.Tensor]:
    """The maps `deform_attn_project_after` samples: per level, (B, C + 1, H_l, W_l), the raw
    channels of value (B, S, C) plus the ones channel. They depend on the value alone, so a
    caller that attends to the same value several times (the Planning process of every
    iteration reads the same BEV) builds them once."""
    b, s, c = value.shape
    if sum(h * w for h, w in spatial_shapes) != s:
        raise ValueError(f"value has S={s} positions, spatial_shapes {list(spatial_shapes)} differ")
    raw = torch.cat([value, value.new_ones(b, s, 1)], dim=-1)  # the ones channel: in-map weight
    return [
        raw_l.transpose(1, 2).reshape(b, c + 1, h, w)
        for raw_l, (h, w) in zip(
            raw.split([h * w for h, w in spatial_shapes], dim=1), spatial_shapes, strict=True
        )
    ]


def deform_attn_project_after(
    attn: MSDeformAttn,
    query: torch.Tensor,
    value: torch.Tensor,
    reference_points: torch.Tensor,
    spatial_shapes: Sequence[tuple[int, int]],
    query_pos: torch.Tensor | None = None,
    maps: Sequence[torch.Tensor] | None = None,
) -> torch.Tensor:
    """attn(query, value, reference_points, spatial_shapes, query_pos=query_pos) (module
    docstring): (B, Q, C), the residual included; maps: `sampling_maps(value,
    spatial_shapes)` when the caller has them, else built here.

    query: (B, Q, C); value: (B, S, C), the levels of `spatial_shapes` ((H_l, W_l) pairs)
    flattened row-major and concatenated; reference_points: (B, Q, 2) or (B, Q, L, 2)
    normalised (x, y). Under autocast it runs the module's own forward (the kernel's dtype
    rules live there)."""
    device = value.device.type
    if device in ("cpu", "cuda") and torch.is_autocast_enabled(device):
        return attn(query, value, reference_points, spatial_shapes, query_pos=query_pos)
    cfg = attn.cfg
    b, _, c = value.shape
    heads, d = cfg.num_heads, c // cfg.num_heads
    if maps is None:
        maps = sampling_maps(value, spatial_shapes)
    q = query if query_pos is None else query + query_pos
    locations, weights = attn.sampling(q, reference_points, spatial_shapes)
    nq, p = locations.shape[1], locations.shape[4]
    grids = 2.0 * locations - 1.0  # (B, Q, heads, L, P, 2), grid_sample's [-1, 1]
    summed = value.new_zeros(b, c + 1, nq * heads)
    for level, map_l in enumerate(maps):
        grid = grids[:, :, :, level].reshape(b, nq * heads, p, 2)  # row q * heads + head
        sampled = F.grid_sample(
            map_l, grid, mode="bilinear", padding_mode="zeros", align_corners=False
        )  # (B, C + 1, Q * heads, P)
        a = weights[:, :, :, level].reshape(b, 1, nq * heads, p)
        summed = summed + (sampled * a).sum(dim=-1)
    x = summed.view(b, c + 1, nq, heads).permute(0, 2, 3, 1)  # (B, Q, heads, C + 1)
    w_v = attn.value_proj.weight.view(heads, d, c)
    out = torch.einsum("bqhc,hdc->bqhd", x[..., :c], w_v)
    out = out + x[..., c:] * attn.value_proj.bias.view(heads, d)
    return query + attn.dropout(attn.output_proj(out.reshape(b, nq, c)))
