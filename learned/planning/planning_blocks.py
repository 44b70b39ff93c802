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
    "PAD_SCORE_GAP",
    "EgoQueries",
    "FeedForward",
    "PackCache",
    "PackedLayers",
    "Placement",
    "PositionEmbedding",
    "cross_attention",
    "mlp",
    "pack_layers",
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


@dataclass(frozen=True, eq=False)
class PackedLayers:
    """The weights of R `cross_attention` layers laid out for one batched attention, each
    piece taken out once (the packing is cached outside autograd, so a call reads them with
    no op): w_q / w_k / w_v (R * C, C) and b_q / b_k / b_v (R * C,), the q / k / v
    in-projections of the R layers side by side (layer r at rows r * C ... (r + 1) * C - 1),
    the q projection already multiplied by the softmax scale 1 / sqrt(head width) (no pass
    over the scores for it); w_qk (2 R * C, C) and b_qk, the q and k projections stacked (one
    product for self-attention); w_out (C, R * C), their output projections concatenated;
    b_out (C,), the sum of their output biases."""

    w_q: torch.Tensor
    b_q: torch.Tensor
    w_k: torch.Tensor
    b_k: torch.Tensor
    w_v: torch.Tensor
    b_v: torch.Tensor
    w_qk: torch.Tensor
    b_qk: torch.Tensor
    w_out: torch.Tensor
    b_out: torch.Tensor


def pack_layers(layers: Sequence[nn.MultiheadAttention]) -> PackedLayers:
    """`PackedLayers` of `layers` (differentiable: built from the parameters)."""
    c, r = layers[0].embed_dim, len(layers)
    scale = layers[0].in_proj_weight.new_tensor(
        [1.0 / math.sqrt(c // layers[0].num_heads), 1.0, 1.0]
    )
    w_in = torch.stack([layer.in_proj_weight.view(3, c, c) for layer in layers], dim=1)
    b_in = torch.stack([layer.in_proj_bias.view(3, c) for layer in layers], dim=1)
    w_in = (w_in * scale[:, None, None, None]).view(3, r * c, c)
    b_in = (b_in * scale[:, None, None]).view(3, r * c)
    return PackedLayers(
        w_in[0], b_in[0], w_in[1], b_in[1], w_in[2], b_in[2],
        w_in[:2].reshape(2 * r * c, c), b_in[:2].reshape(2 * r * c),
        torch.cat([layer.out_proj.weight for layer in layers], dim=1),
        torch.stack([layer.out_proj.bias for layer in layers]).sum(dim=0),
    )  # fmt: skip


class PackCache:
    """`pack_layers` of some layers, rebuilt only when a parameter changed (an optimizer step,
    `load_state_dict`, `.to`) and only outside autograd (with gradients enabled the packing is
    part of the graph and is redone every call, as it must be)."""

    def __init__(self) -> None:
        self._key: tuple[tuple[int, int], ...] | None = None
        self._packed: PackedLayers | None = None

    def get(self, layers: Sequence[nn.MultiheadAttention]) -> PackedLayers:
        if torch.is_grad_enabled():
            return pack_layers(layers)
        params = [p for layer in layers for p in layer.parameters()]
        key = tuple((p.data_ptr(), p._version) for p in params)
        if self._packed is None or key != self._key:
            self._packed, self._key = pack_layers(layers), key
        return self._packed


def summed_attention(
    layers: Sequence[nn.MultiheadAttention],
    query: torch.Tensor,
    key: torch.Tensor,
    value: torch.Tensor,
    masks: torch.Tensor | None = None,
    dropout_p: float = 0.0,
    packed: PackedLayers | None = None,
    pad_key: bool = False,
) -> torch.Tensor:
    """sum_r layers[r](query, key, value, attn_mask=masks[:, r], need_weights=False)[0].

    layers: R `cross_attention` layers of width C with the same number of heads; query:
    (B, Lq, C); key, value: (B, Lk, C) (key may be the query tensor itself: self-attention,
    whose q and k then come from one projection); masks: (B, R, Lq, Lk) bool, True = the
    query does not attend to the key in layer r (no row may be all True), or (B, R, 1, Lk),
    the same for every query (key padding), or None; dropout_p: attention-weight dropout (the
    layers' `dropout` in training, else 0); packed: `pack_layers(layers)` when the caller
    keeps it (`PackCache`); pad_key: the last key and value are a pad key (zeros) that masks
    do not cover (masks then have Lk - 1 keys, and a row may be all True): its score is put
    `PAD_SCORE_GAP` below its own, so that it takes the whole weight of a row whose keys are
    all masked and none (exp underflows to 0) of any other row, with no test of which rows
    are empty. Returns (B, Lq, C).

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
    w = pack_layers(layers) if packed is None else packed
    # multiply-adds of the key / value projections and the per-head products, against those
    # of the absorbed form (`_absorbed_attention`), which wins for a few queries
    if lq * heads * (lk + d) < lk * c + lq * lk:
        return _absorbed_attention(w, heads, query, key, value, masks, dropout_p, pad_key)

    def split(y: torch.Tensor) -> torch.Tensor:
        """(B, L, R * C) -> (B * R * heads, L, d): head h of layer l of sample i at
        (i * R + l) * heads + h."""
        return y.reshape(b, -1, r * heads, d).transpose(1, 2).reshape(b * r * heads, -1, d)

    if key is query:  # q and k from one product
        qk = F.linear(query, w.w_qk, w.b_qk)
        q, k = split(qk[..., : r * c]), split(qk[..., r * c :])
    else:
        q = split(F.linear(query, w.w_q, w.b_q))
        k = split(F.linear(key, w.w_k, w.b_k))
    v = split(F.linear(value, w.w_v, w.b_v))
    if r == 1 and not pad_key and (masks is None or masks.shape[2] == 1):  # key padding only
        return _key_padding_attention(w, heads, q, k, v, b, masks, dropout_p)
    scores = _masked_scores(torch.bmm(q, k.transpose(1, 2)), masks, b, r, heads, pad_key)
    weights = scores.softmax(dim=-1)  # (B * R * heads, Lq, Lk)
    if dropout_p > 0.0:
        weights = F.dropout(weights, dropout_p)
    out = torch.bmm(weights, v).view(b, r * heads, lq, d)
    out = out.transpose(1, 2).reshape(b, lq, r * c)  # layer l's output at l * C ... (l + 1) * C
    return F.linear(out, w.w_out, w.b_out)


PAD_SCORE_GAP = 1e4  # how far below its own score a pad key is put (`summed_attention`)


def _masked_scores(
    scores: torch.Tensor,
    masks: torch.Tensor | None,
    b: int,
    r: int,
    heads: int,
    pad_key: bool,
) -> torch.Tensor:
    """scores (B * R * heads, Lq, Lk), rows ordered (sample, layer, head, query) with -inf
    written where `masks` (B, R, Lq or 1, Lk or Lk - 1 with a pad key) is True, broadcast over
    the heads of a layer (no mask per head is built), and the pad key's column (the last)
    lowered by `PAD_SCORE_GAP`; in place."""
    lk = scores.shape[-1]
    grouped = scores.view(b, r, heads, -1, lk)
    if pad_key:
        grouped[..., -1].sub_(PAD_SCORE_GAP)
        grouped = grouped[..., :-1]
    if masks is not None:
        grouped.masked_fill_(masks[:, :, None], float("-inf"))
    return scores


def _absorbed_attention(
    w: PackedLayers,
    heads: int,
    query: torch.Tensor,
    key: torch.Tensor,
    value: torch.Tensor,
    masks: torch.Tensor | None,
    dropout_p: float,
    pad_key: bool = False,
) -> torch.Tensor:
    """`summed_attention` with the key and value projections moved to the query side, for a
    few queries and many keys (the ego's 3 queries against 50 agents): per head h,
    q_h . (W_kh x + b_kh) = (W_kh^T q_h) . x + q_h . b_kh, whose last term is the same for
    every key and cancels in the softmax; sum_j a_j (W_vh x_j + b_vh) = W_vh (sum_j a_j x_j)
    + b_vh sum_j a_j. So the keys and values enter raw (C channels), and no key is
    projected. The same function up to float rounding, dropout included."""
    b, lq, c = query.shape
    lk = key.shape[1]
    rh, d = w.w_q.shape[0] // (c // heads), c // heads  # R * heads, head width
    q = F.linear(query, w.w_q, w.b_q).view(b, lq, rh, d)
    w_k = w.w_k.view(rh, d, c)
    q_raw = torch.einsum("bqhd,hdc->bhqc", q, w_k).reshape(b, rh * lq, c)
    scores = torch.bmm(q_raw, key.transpose(1, 2))  # (B, RH Lq, Lk), q already scaled
    scores = _masked_scores(scores, masks, b, rh // heads, heads, pad_key)
    weights = scores.softmax(dim=-1)
    if dropout_p > 0.0:
        weights = F.dropout(weights, dropout_p)
    context = torch.bmm(weights, value).view(b, rh, lq, c)  # sum_j a_j x_j
    w_v, b_v = w.w_v.view(rh, d, c), w.b_v.view(rh, 1, d)
    out = torch.einsum("bhqc,hdc->bhqd", context, w_v)
    out = out + weights.view(b, rh, lq, lk).sum(-1, keepdim=True) * b_v
    return F.linear(out.permute(0, 2, 1, 3).reshape(b, lq, rh * d), w.w_out, w.b_out)


def _key_padding_attention(
    w: PackedLayers,
    heads: int,
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    b: int,
    masks: torch.Tensor | None,
    dropout_p: float,
) -> torch.Tensor:
    """`summed_attention` of one layer (weights `w`) whose mask is the same for every query
    ((B, 1, 1, Lk) bool, True = masked) or None, from its projected q (B * heads, Lq, d) and
    k, v (B * heads, Lk, d), through `F.scaled_dot_product_attention`: its fused CPU kernel
    takes such a mask without materialising one per score (about 2x faster for the
    agent-agent self-attention's 300 x 300 at C = 64)."""
    lq, d = q.shape[1], q.shape[2]
    q4, k4, v4 = (t.view(b, heads, t.shape[1], d) for t in (q, k, v))
    mask = None if masks is None else ~masks  # (B, 1, 1, Lk), True = attend
    out = F.scaled_dot_product_attention(  # q already scaled (`PackedLayers`)
        q4, k4, v4, attn_mask=mask, dropout_p=dropout_p, scale=1.0
    )
    out = out.transpose(1, 2).reshape(b, lq, heads * d)
    return F.linear(out, w.w_out, w.b_out)


@dataclass(frozen=True, eq=False)
class Placement:
    """Where a set of queries is, in the forms the attention layers read: xy (..., 2) [m]
    planning-frame positions, detached (key-object mask centres); uv (..., 2) the same
    normalised to the BEV grid (`bev_grid.xy_to_normalised`: deformable-attention reference
    points); embed (..., C) their `PositionEmbedding` (query / key positional embedding)."""

    xy: torch.Tensor
    uv: torch.Tensor
    embed: torch.Tensor

    def expand(self, *sizes: int) -> Placement:
        """The same placement broadcast to leading dims `sizes` (no copy)."""
        return Placement(
            self.xy.expand(*sizes, 2),
            self.uv.expand(*sizes, 2),
            self.embed.expand(*sizes, self.embed.shape[-1]),
        )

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
