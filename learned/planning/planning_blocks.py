"""Small building blocks shared by the planning heads: MLPs, the position embedding and the FFN.

- `mlp`: Linear-ReLU-Linear, the regression / classification branches (VAD's `traj_branches`,
  `ego_fut_decoder`) and the ego-status embedding.
- `PositionEmbedding`: an MLP of a position normalised to the BEV grid, the query / key
  positional embedding of the attention layers (VAD embeds agent centres and map reference
  points with `pos_mlp`; the paper does not say, and attention alone would not tell a query
  where its agent or the ego currently is). Positions are detached, as for the masks.
  `PositionEmbedding.place` gives a `Placement`: the positions in the three forms the
  attention layers read (metres, grid-normalised, embedded), each computed once.
- `EgoQueries`: the learnable ego query of each driving command (VAD: a learned ego query,
  `ego_his_encoder=None`), plus an MLP embedding of the 9-value ego status when switched on.
- `FeedForward`: mmcv's FFN sub-layer with the post-norm of VAD's decoder layers:
  LayerNorm(x + Dropout(Linear(Dropout(ReLU(Linear(x)))))), hidden width 2 C (VAD: 512 for
  C = 256).
- `cross_attention` / `summed_attention`: `nn.MultiheadAttention` layers and the sum of
  several of them over the same query / key / value (one per key-object range, eq. 1 / 3),
  computed with their own weights in one batched attention (the layers' heads side by side)
  and one output projection; with one layer it is that layer's cross-attention (through
  `F.scaled_dot_product_attention` when its mask is key padding only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from learned.perception.bev_grid import BEVGridConfig, xy_to_normalised
from ppad_opt.types import EgoStatusIndex

__all__ = [
    "EgoQueries",
    "FeedForward",
    "Placement",
    "PositionEmbedding",
    "cross_attention",
    "mlp",
    "summed_attention",
]


def mlp(in_dims: int, hidden_dims: int, out_dims: int) -> nn.Sequential:
    """Linear(in, hidden) - ReLU - Linear(hidden, out)."""
    return nn.Sequential(
        nn.Linear(in_dims, hidden_dims), nn.ReLU(inplace=True), nn.Linear(hidden_dims, out_dims)
    )


def cross_attention(embed_dims: int, num_heads: int, dropout: float) -> nn.MultiheadAttention:
    """nn.MultiheadAttention(C, heads, dropout, batch_first=True): the layers of the planning
    heads (default packed, biased projections), the kind `summed_attention` computes."""
    return nn.MultiheadAttention(embed_dims, num_heads, dropout=dropout, batch_first=True)


def summed_attention(
    layers: Sequence[nn.MultiheadAttention],
    query: torch.Tensor,
    key: torch.Tensor,
    value: torch.Tensor,
    masks: torch.Tensor | None = None,
    dropout_p: float = 0.0,
) -> torch.Tensor:
    """sum_r layers[r](query, key, value, attn_mask=masks[:, r], need_weights=False)[0].

    layers: R `cross_attention` layers of width C with the same number of heads; query:
    (B, Lq, C); key, value: (B, Lk, C); masks: (B, R, Lq, Lk) bool, True = the query does not
    attend to the key in layer r (no row may be all True), or (B, R, 1, Lk), the same for
    every query (key padding), or None; dropout_p: attention-weight dropout (the layers'
    `dropout` in training, else 0). Returns (B, Lq, C).

    All R layers at once, with their own weights: the in-projections of the R layers are one
    linear map each for q, k and v (their weights stacked), the R x heads attentions one
    batched softmax(q k^T / sqrt(d) + mask) v, and the sum over layers of out_proj_r(o_r) one
    linear map of the concatenated o_r (weights concatenated, biases summed). That is what
    `nn.MultiheadAttention` computes (its `scaled_dot_product_attention` call, written out:
    faster at these small sizes), up to float rounding; in training the dropout is drawn in
    one call instead of R, with the same distribution.
    """
    b, lq, c = query.shape
    lk = key.shape[1]
    r, heads = len(layers), layers[0].num_heads
    d = c // heads
    if r == 1:
        w_in = layers[0].in_proj_weight.view(3, 1, c, c)
        b_in = layers[0].in_proj_bias.view(3, 1, c)
    else:  # [q | k | v, layer]: the R layers' projections side by side
        w_in = torch.stack([layer.in_proj_weight.view(3, c, c) for layer in layers], dim=1)
        b_in = torch.stack([layer.in_proj_bias.view(3, c) for layer in layers], dim=1)

    def project(x: torch.Tensor, part: int) -> torch.Tensor:
        """(B, L, C) -> (B * R * heads, L, d): the q / k / v (part 0 / 1 / 2) of every head
        of every layer, head h of layer l of sample i at (i * R + l) * heads + h."""
        y = F.linear(x, w_in[part].view(r * c, c), b_in[part].view(r * c))
        return y.view(b, -1, r * heads, d).transpose(1, 2).reshape(b * r * heads, -1, d)

    q, k, v = project(query, 0), project(key, 1), project(value, 2)
    if r == 1 and (masks is None or masks.shape[2] == 1):  # one layer, key padding only
        return _key_padding_attention(layers[0], q, k, v, b, masks, dropout_p)
    scores = torch.bmm(q, k.transpose(1, 2)).mul_(1.0 / math.sqrt(d))
    if masks is not None:  # -inf where masked, broadcast over the heads of a layer (no copy)
        additive = torch.zeros(b, r, 1, masks.shape[2], lk, dtype=q.dtype, device=q.device)
        additive = additive.masked_fill_(masks[:, :, None], float("-inf"))
        scores = scores.view(b, r, heads, lq, lk).add_(additive).view(b * r * heads, lq, lk)
    weights = scores.softmax(dim=-1)  # (B * R * heads, Lq, Lk)
    if dropout_p > 0.0:
        weights = F.dropout(weights, dropout_p)
    out = torch.bmm(weights, v).view(b, r * heads, lq, d)
    out = out.transpose(1, 2).reshape(b, lq, r * c)  # layer l's output at l * C ... (l + 1) * C
    if r == 1:
        return F.linear(out, layers[0].out_proj.weight, layers[0].out_proj.bias)
    w_out = torch.cat([layer.out_proj.weight for layer in layers], dim=1)  # (C, R * C)
    b_out = torch.stack([layer.out_proj.bias for layer in layers]).sum(dim=0)
    return F.linear(out, w_out, b_out)


def _key_padding_attention(
    layer: nn.MultiheadAttention,
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    b: int,
    masks: torch.Tensor | None,
    dropout_p: float,
) -> torch.Tensor:
    """`summed_attention` of one layer whose mask is the same for every query ((B, 1, 1, Lk)
    bool, True = masked) or None, from its projected q (B * heads, Lq, d) and k, v
    (B * heads, Lk, d), through `F.scaled_dot_product_attention`: its fused CPU kernel takes
    such a mask without materialising one per score (about 2x faster for the agent-agent
    self-attention's 300 x 300 at C = 64)."""
    heads = layer.num_heads
    lq, d = q.shape[1], q.shape[2]
    q4, k4, v4 = (t.view(b, heads, t.shape[1], d) for t in (q, k, v))
    mask = None if masks is None else ~masks  # (B, 1, 1, Lk), True = attend
    out = F.scaled_dot_product_attention(q4, k4, v4, attn_mask=mask, dropout_p=dropout_p)
    out = out.transpose(1, 2).reshape(b, lq, heads * d)
    return F.linear(out, layer.out_proj.weight, layer.out_proj.bias)


@dataclass(frozen=True, eq=False)
class Placement:
    """Where a set of queries is, in the forms the attention layers read: xy (..., 2) [m]
    planning-frame positions, detached (key-object mask centres); uv (..., 2) the same
    normalised to the BEV grid (`bev_grid.xy_to_normalised`: deformable-attention reference
    points); embed (..., C) their `PositionEmbedding` (query / key positional embedding)."""

    xy: torch.Tensor
    uv: torch.Tensor
    embed: torch.Tensor

    def flatten(self, start_dim: int, end_dim: int) -> Placement:
        """The same placement with dims start_dim ... end_dim (>= 0, before the last) merged."""
        return Placement(
            self.xy.flatten(start_dim, end_dim),
            self.uv.flatten(start_dim, end_dim),
            self.embed.flatten(start_dim, end_dim),
        )


class PositionEmbedding(nn.Module):
    """(..., 2) [m] planning-frame positions -> (..., C) embeddings, through an MLP of the
    grid-normalised (u, v) (`bev_grid.xy_to_normalised`; [0, 1] inside the grid)."""

    def __init__(self, embed_dims: int) -> None:
        super().__init__()
        self.mlp = mlp(2, embed_dims, embed_dims)

    def forward(self, xy: torch.Tensor, grid: BEVGridConfig) -> torch.Tensor:
        return self.mlp(xy_to_normalised(xy.detach(), grid))

    def place(self, xy: torch.Tensor, grid: BEVGridConfig) -> Placement:
        """`Placement` of (..., 2) [m] positions: embed is forward(xy, grid)."""
        xy = xy.detach()
        uv = xy_to_normalised(xy, grid)
        return Placement(xy, uv, self.mlp(uv))


class FeedForward(nn.Module):
    """Post-norm residual FFN (module docstring): (..., C) -> (..., C)."""

    def __init__(self, embed_dims: int, dropout: float) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            nn.Linear(embed_dims, 2 * embed_dims),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(2 * embed_dims, embed_dims),
            nn.Dropout(dropout),
        )
        self.norm = nn.LayerNorm(embed_dims)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x + self.layers(x))


class EgoQueries(nn.Module):
    """(B, modes, C) initial ego queries: one learnable query per command (`Command` order),
    plus MLP(ego status) (9 values, `EgoStatusIndex` order, SI units) when use_status."""

    def __init__(self, num_modes: int, embed_dims: int, use_status: bool) -> None:
        super().__init__()
        self.query = nn.Parameter(torch.randn(num_modes, embed_dims))
        self.status_embed = mlp(len(EgoStatusIndex), embed_dims, embed_dims) if use_status else None

    def forward(self, batch_size: int, ego_status: torch.Tensor | None) -> torch.Tensor:
        """ego_status: (B, 9), required when use_status (ValueError otherwise)."""
        ego = self.query[None].expand(batch_size, -1, -1)
        if self.status_embed is None:
            return ego
        if ego_status is None:
            raise ValueError("ego_status_in_planner is on but SceneTokens.ego_status is None")
        return ego + self.status_embed(ego_status)[:, None]
