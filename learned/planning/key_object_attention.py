"""Hierarchical key-object attention (PPAD paper §3.3, Algorithm 1; used in eq. 1 and 3).

Driving depends mostly on a few nearby objects, so a query (the ego, or an agent mode) attends
to the keys (agents, map elements) inside a distance s of its current position, for each s of
a coarse-to-fine set of ranges S = {inf, 15 m, 7.5 m}, and the results are summed:
sum_{s in S} MHCA(query, keys, M(p_query, p_keys, s)) (eq. 1 and 3). `key_object_mask` is the
operator M of §3.2.2 / Algorithm 1; `KeyObjectAttention` is the sum over ranges.

Choices where the paper is silent:

- One `nn.MultiheadAttention` per range by default. Algorithm 1 shows a single `layer` for
  one range; eq. 1 sums one MHCA per range, and a separate layer per range lets each range
  learn what to take from its scale (the "hierarchical" reading). That multiplies the
  attention parameters by the number of ranges, so an ablation against one range also
  changes the capacity; `shared=True` runs every range through one layer (the same weights,
  R masks, the R outputs summed), the other reading of Algorithm 1, with the parameters of
  the single-range module. With `ranges_m=(inf,)` the module is one plain cross-attention
  that only masks invalid keys (the "no key-object attention" ablation, Table 4 rows 2 and
  4).
- The distance of a key given as several points (a map polyline, (B, Lk, P, 2)) is the minimum
  over its points.
- Masks are computed under `torch.no_grad` from detached positions: they select keys and carry
  no gradient (positions reach the loss through the predicted offsets instead).
- A range with no valid key within s takes nothing from the scene: the row attends to a zero
  pad key (feature and position 0, so its value is the layer's value bias), as VAD pads its
  empty key sets, never to keys outside the range (a global fallback would make the 7.5 m
  layer a second global one whenever nothing is near: on 80 demo val samples at t = 0 the
  ego's 7.5 m layer had no key in range in 39% of the samples, the 15 m one in 8%). The pad
  is open only in such rows, so a row with a key in range is the plain masked attention. A
  sample with no valid key at all gets 0 from `KeyObjectAttention` (no information from
  padding).
- Algorithm 1 expands the mask to the heads with `repeat(num_head, 1, 1)`, which mixes up the
  (batch, head) order of `nn.MultiheadAttention` for a batch > 1; here every head of sample b
  reads sample b's mask (`nn.MultiheadAttention`'s `repeat_interleave` order).
- `query_pos` / `key_pos` are added to the query / key (not to the value), as in mmcv's
  attention layers. The output has no residual and no normalisation: callers add them.

Computation: the masks of all ranges come from one distance matrix in one pass
(`key_object_masks`; a caller whose queries of several modules share the keys passes them in
precomputed), and the R attention layers run as one batched attention with their own weights
(`planning_blocks.summed_attention`: R x heads heads, the sum over ranges one output
projection). That is the sum of the R `nn.MultiheadAttention` calls up to float rounding; in
training their attention dropout is drawn in one call instead of R (same distribution). The
pad key is in every finite-range call, its score `planning_blocks.PAD_SCORE_GAP` below its
own, so that it takes all the weight of an empty row and none of another without a test of
which rows are empty: off a CPU the module reads no tensor value to decide its work (no
host-device sync).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import torch
from torch import nn

from learned.planning.planning_blocks import PackCache, cross_attention, summed_attention

__all__ = ["KeyObjectAttention", "key_distances", "key_object_mask", "key_object_masks"]


def _check_positions(query_xy: torch.Tensor, key_xy: torch.Tensor, key_valid: torch.Tensor) -> None:
    if query_xy.ndim != 3 or query_xy.shape[2] != 2:
        raise ValueError(f"query_xy must have shape (B, Lq, 2), got {tuple(query_xy.shape)}")
    b = query_xy.shape[0]
    if key_xy.ndim not in (3, 4) or key_xy.shape[0] != b or key_xy.shape[-1] != 2:
        raise ValueError(
            f"key_xy must have shape (B={b}, Lk, 2) or (B, Lk, P, 2), got {tuple(key_xy.shape)}"
        )
    if key_xy.shape[1] < 1 or (key_xy.ndim == 4 and key_xy.shape[2] < 1):
        raise ValueError(f"key_xy needs at least one key (and point), got {tuple(key_xy.shape)}")
    if key_valid.dtype != torch.bool or key_valid.shape != key_xy.shape[:2]:
        raise ValueError(
            f"key_valid must be bool of shape {tuple(key_xy.shape[:2])}, got "
            f"{key_valid.dtype} {tuple(key_valid.shape)}"
        )


def _check_range(max_dist_m: float) -> None:
    if not max_dist_m > 0:  # also rejects NaN
        raise ValueError(f"key-object range must be > 0 m (inf allowed), got {max_dist_m}")


_FEW_PAIRS = 16384  # query-point pairs up to which `key_distances` takes the difference form


@torch.no_grad()
def key_distances(query_xy: torch.Tensor, key_xy: torch.Tensor) -> torch.Tensor:
    """(B, Lq, Lk) [m] distances from each query position to each key, without gradients.

    query_xy: (B, Lq, 2) [m]; key_xy: (B, Lk, 2) [m] key positions, or (B, Lk, P, 2) [m]
    points per key, whose distance is the minimum over its P points.
    """
    q = query_xy.detach()
    k = key_xy.detach()
    if k.ndim == 3:
        k = k[:, :, None]
    b, lk, p, _ = k.shape
    if q.shape[1] * lk * p <= _FEW_PAIRS:  # few pairs: one exact difference-form kernel
        dist = torch.cdist(
            q.to(torch.float64),
            k.reshape(b, lk * p, 2).to(torch.float64),
            compute_mode="donot_use_mm_for_euclid_dist",
        )
        return dist.view(b, q.shape[1], lk, p).amin(dim=-1).to(q.dtype)
    # |q - k|^2 = |q|^2 + |k|^2 - 2 q.k as one matrix product with inner size 4, in float64:
    # its cancellation error (about 1e-16 x |q|^2, 1e-13 m^2 at 30 m) is far below float32's
    # resolution of the difference form, and one product plus one minimum over the points is
    # 3x faster on a CPU than the six elementwise passes of the difference form (for many
    # pairs, the map's; for a few, the ego's agents, `torch.cdist`'s one exact pass is faster)
    q64 = q.to(torch.float64)
    k64 = k.reshape(b, lk * p, 2).to(torch.float64)
    q_sq, k_sq = q64.square().sum(-1, keepdim=True), k64.square().sum(-1, keepdim=True)
    lhs = torch.cat([q64, torch.ones_like(q_sq), q_sq], dim=-1)  # (B, Lq, 4)
    rhs = torch.cat([-2.0 * k64, k_sq, torch.ones_like(k_sq)], dim=-1)  # (B, Lk * P, 4)
    sq = torch.bmm(lhs, rhs.transpose(1, 2))  # (B, Lq, Lk * P) [m^2]
    return sq.view(b, q.shape[1], lk, p).amin(dim=-1).clamp_min_(0.0).sqrt_().to(q.dtype)


@torch.no_grad()
def _masks_from_distances(
    dist: torch.Tensor | None,
    ranges_m: Sequence[float],
    key_valid: torch.Tensor,
    num_queries: int,
) -> torch.Tensor:
    """(B, R, Lq, Lk) bool, the mask of `key_object_mask` for each range s of ranges_m, from
    precomputed (B, Lq, Lk) distances (None: every range is inf)."""
    b, lk = key_valid.shape
    invalid = ~key_valid.view(b, 1, 1, lk)
    if dist is None:
        return invalid.expand(b, len(ranges_m), num_queries, lk)
    # an inf range masks no valid key (dist > inf is False): the plain validity mask; one
    # comparison with each Python number (a tensor of the ranges would cost more ops)
    return torch.stack([dist > r for r in ranges_m], dim=1) | invalid


@torch.no_grad()
def key_object_mask(
    query_xy: torch.Tensor, key_xy: torch.Tensor, max_dist_m: float, key_valid: torch.Tensor
) -> torch.Tensor:
    """The key-object mask M(p_query, p_keys, s) of §3.2.2: (B, Lq, Lk) bool, True = masked.

    query_xy: (B, Lq, 2) [m] query positions; key_xy: (B, Lk, 2) [m] key positions or
    (B, Lk, P, 2) [m] key points (distance = min over points); max_dist_m: s [m] (> 0, inf
    allowed); key_valid: (B, Lk) bool. A key is masked when it is invalid or farther than s,
    so a row with no valid key within s is all True (`KeyObjectAttention` gives it the pad
    key). Computed without gradients from detached positions.
    """
    return key_object_masks(query_xy, key_xy, (max_dist_m,), key_valid)[:, 0]


@torch.no_grad()
def key_object_masks(
    query_xy: torch.Tensor,
    key_xy: torch.Tensor,
    ranges_m: Sequence[float],
    key_valid: torch.Tensor,
) -> torch.Tensor:
    """(B, R, Lq, Lk) bool: `key_object_mask` for each range s of ranges_m (R ranges), from
    one distance matrix (none when every range is inf)."""
    _check_positions(query_xy, key_xy, key_valid)
    if not ranges_m:
        raise ValueError("ranges_m must name at least one range")
    for r in ranges_m:
        _check_range(r)
    finite = any(not math.isinf(r) for r in ranges_m)
    dist = key_distances(query_xy, key_xy) if finite else None
    return _masks_from_distances(dist, ranges_m, key_valid, query_xy.shape[1])


class KeyObjectAttention(nn.Module):
    """sum over ranges s of MHCA_s(query, key, M(query_xy, key_xy, s)) (eq. 1 / 3).

    embed_dims: C; num_heads: heads of each `nn.MultiheadAttention`; ranges_m: the distance
    set S [m] (paper: inf, 15, 7.5); dropout: on the attention weights
    (`nn.MultiheadAttention`'s dropout); shared: one attention layer for every range instead
    of one per range (module docstring).
    """

    def __init__(
        self,
        embed_dims: int,
        num_heads: int,
        ranges_m: Sequence[float] = (math.inf, 15.0, 7.5),
        dropout: float = 0.0,
        shared: bool = False,
    ) -> None:
        super().__init__()
        ranges = tuple(float(r) for r in ranges_m)
        if not ranges:
            raise ValueError("ranges_m must name at least one range")
        for r in ranges:
            _check_range(r)
        self.embed_dims = embed_dims
        self.num_heads = num_heads
        self.ranges_m = ranges
        self.shared = shared
        self.attentions = nn.ModuleList(
            cross_attention(embed_dims, num_heads, dropout)
            for _ in (ranges[:1] if shared else ranges)
        )
        self._packed = PackCache()

    def range_masks(
        self, query_xy: torch.Tensor, key_xy: torch.Tensor, key_valid: torch.Tensor
    ) -> torch.Tensor:
        """(B, R, Lq, Lk) bool: `key_object_masks` for this module's ranges."""
        return key_object_masks(query_xy, key_xy, self.ranges_m, key_valid)

    def masks(
        self, query_xy: torch.Tensor, key_xy: torch.Tensor, key_valid: torch.Tensor
    ) -> list[torch.Tensor]:
        """One (B, Lq, Lk) bool mask per range (`range_masks` split by range)."""
        return list(self.range_masks(query_xy, key_xy, key_valid).unbind(dim=1))

    def forward(
        self,
        query: torch.Tensor,
        key: torch.Tensor,
        query_xy: torch.Tensor,
        key_xy: torch.Tensor,
        key_valid: torch.Tensor,
        query_pos: torch.Tensor | None = None,
        key_pos: torch.Tensor | None = None,
        masks: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, Lq, C): the summed attention outputs (no residual).

        query: (B, Lq, C); key: (B, Lk, C), also the value; query_xy: (B, Lq, 2) [m];
        key_xy: (B, Lk, 2) or (B, Lk, P, 2) [m]; key_valid: (B, Lk) bool; query_pos /
        key_pos: (B, Lq, C) / (B, Lk, C) positional embeddings added to query / key; masks:
        `range_masks(query_xy, key_xy, key_valid)` when the caller has it already (a caller
        whose queries share keys with another module's computes them once), else None.
        Rows with no valid key within a range attend to a zero pad key in that range;
        queries of a sample without any valid key get 0.
        """
        c = self.embed_dims
        if query.ndim != 3 or query.shape[2] != c:
            raise ValueError(f"query must have shape (B, Lq, C={c}), got {tuple(query.shape)}")
        b, lq, _ = query.shape
        if key.ndim != 3 or key.shape[0] != b or key.shape[2] != c:
            raise ValueError(f"key must have shape (B={b}, Lk, C={c}), got {tuple(key.shape)}")
        if query_xy.shape != (b, lq, 2) or key_xy.shape[:2] != key.shape[:2]:
            raise ValueError(
                f"query_xy must be ({b}, {lq}, 2) and key_xy ({b}, {key.shape[1]}, [P,] 2), got "
                f"{tuple(query_xy.shape)} and {tuple(key_xy.shape)}"
            )
        q = query if query_pos is None else query + query_pos
        if key is query and key_pos is query_pos:  # self-attention: k is q (one projection)
            k = q
        else:
            k = key if key_pos is None else key + key_pos
        layers = cast(list[nn.MultiheadAttention], list(self.attentions))
        if self.shared:
            layers = layers * len(self.ranges_m)
        packed = self._packed.get(layers)
        dropout_p = layers[0].dropout if self.training else 0.0
        no_key = ~key_valid.any(dim=1)  # (B,): such a sample's queries get 0
        if masks is None and all(math.isinf(r) for r in self.ranges_m):
            # key padding only, the same for every query: a sample without any valid key
            # attends to all its keys (no row all masked, no pad key) and is zeroed below; no
            # mask when every key is valid, tested on a CPU only (elsewhere the test would be
            # a host-device sync, dearer than the mask)
            pad_key = False
            if key_valid.device.type == "cpu" and bool(key_valid.all()):
                masks = None
            else:
                padding = ~key_valid & ~no_key.view(b, 1)
                masks = padding.view(b, 1, 1, -1).expand(b, len(self.ranges_m), 1, key.shape[1])
        else:
            if masks is None:
                masks = self.range_masks(query_xy, key_xy, key_valid)  # (B, R, Lq, Lk)
            elif masks.dtype != torch.bool or masks.shape != (
                b,
                len(self.ranges_m),
                lq,
                key.shape[1],
            ):
                raise ValueError(
                    f"masks must be bool of shape ({b}, {len(self.ranges_m)}, {lq}, "
                    f"{key.shape[1]}), got {masks.dtype} {tuple(masks.shape)}"
                )
            # sum_{s in S} MHCA_s(q, k, M(p_q, p_k, s)), the R layers in one batched attention,
            # with a zero pad key that takes the whole weight of a row with no key in range and
            # none of any other (`summed_attention`'s pad_key: no test of which rows are empty)
            pad_key = True
            pad = key.new_zeros(b, 1, c)
            k, key = torch.cat([k, pad], 1), torch.cat([key, pad], 1)
        out = summed_attention(layers, q, k, key, masks, dropout_p, packed, pad_key)
        return out.masked_fill(no_key.view(b, 1, 1), 0.0)
