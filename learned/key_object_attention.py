"""Hierarchical key-object attention (PPAD paper §3.3, Algorithm 1; used in eq. 1 and 3).

Driving depends mostly on a few nearby objects, so a query (the ego, or an agent mode) attends
to the keys (agents, map elements) inside a distance s of its current position, for each s of
a coarse-to-fine set of ranges S = {inf, 15 m, 7.5 m}, and the results are summed:
sum_{s in S} MHCA(query, keys, M(p_query, p_keys, s)) (eq. 1 and 3). `key_object_mask` is the
operator M of §3.2.2 / Algorithm 1; `KeyObjectAttention` is the sum over ranges.

Choices where the paper is silent:

- One `nn.MultiheadAttention` per range. Algorithm 1 shows a single `layer` for one range;
  eq. 1 sums one MHCA per range, and a separate layer per range lets each range learn what to
  take from its scale (the "hierarchical" reading). With `ranges_m=(inf,)` the module is one
  plain cross-attention that only masks invalid keys (the "no key-object attention" ablation,
  Table 4 rows 2 and 4).
- The distance of a key given as several points (a map polyline, (B, Lk, P, 2)) is the minimum
  over its points.
- Masks are computed under `torch.no_grad` from detached positions: they select keys and carry
  no gradient (positions reach the loss through the predicted offsets instead).
- A query never attends to nothing (a fully masked row gives NaN in softmax): if no valid key
  lies within s, the row falls back to all valid keys; if a sample has no valid key at all,
  the row attends to all keys (so the softmax is defined) and `KeyObjectAttention` returns 0
  for that sample's queries, i.e. no information from padding.
- Algorithm 1 expands the mask to the heads with `repeat(num_head, 1, 1)`, which mixes up the
  (batch, head) order of `nn.MultiheadAttention` for a batch > 1; here `repeat_interleave` puts
  head h of sample b at row b * heads + h, as PyTorch expects.
- `query_pos` / `key_pos` are added to the query / key (not to the value), as in mmcv's
  attention layers. The output has no residual and no normalisation: callers add them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["KeyObjectAttention", "key_distances", "key_object_mask"]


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
    # exact differences (the matrix-product form of cdist loses precision near thresholds)
    dist = torch.cdist(q, k.reshape(b, lk * p, 2), compute_mode="donot_use_mm_for_euclid_dist")
    return dist.view(b, q.shape[1], lk, p).amin(dim=-1)


@torch.no_grad()
def _mask_from_distances(
    dist: torch.Tensor | None, max_dist_m: float, key_valid: torch.Tensor, num_queries: int
) -> torch.Tensor:
    """The mask of `key_object_mask` from precomputed (B, Lq, Lk) distances (None: inf range)."""
    invalid = ~key_valid[:, None, :]  # (B, 1, Lk)
    shape = (key_valid.shape[0], num_queries, key_valid.shape[1])
    if dist is None or math.isinf(max_dist_m):
        mask = invalid.expand(shape)
    else:
        mask = (dist > max_dist_m) | invalid
        empty = mask.all(dim=-1, keepdim=True)  # nothing valid within range: all valid keys
        mask = torch.where(empty, invalid.expand(shape), mask)
    no_valid = invalid.all(dim=-1, keepdim=True)  # (B, 1, 1) no valid key at all: all keys
    return mask & ~no_valid


@torch.no_grad()
def key_object_mask(
    query_xy: torch.Tensor, key_xy: torch.Tensor, max_dist_m: float, key_valid: torch.Tensor
) -> torch.Tensor:
    """The key-object mask M(p_query, p_keys, s) of §3.2.2: (B, Lq, Lk) bool, True = masked.

    query_xy: (B, Lq, 2) [m] query positions; key_xy: (B, Lk, 2) [m] key positions or
    (B, Lk, P, 2) [m] key points (distance = min over points); max_dist_m: s [m] (> 0, inf
    allowed); key_valid: (B, Lk) bool. A key is masked when it is invalid or farther than s.
    Computed without gradients from detached positions. No row is ever fully masked: a row
    with no valid key within s is the validity mask alone; if a sample has no valid key at
    all, its rows mask nothing (`KeyObjectAttention` then zeroes those queries' outputs).
    """
    _check_positions(query_xy, key_xy, key_valid)
    _check_range(max_dist_m)
    dist = None if math.isinf(max_dist_m) else key_distances(query_xy, key_xy)
    return _mask_from_distances(dist, max_dist_m, key_valid, query_xy.shape[1])


class KeyObjectAttention(nn.Module):
    """sum over ranges s of MHCA_s(query, key, M(query_xy, key_xy, s)) (eq. 1 / 3).

    embed_dims: C; num_heads: heads of each `nn.MultiheadAttention`; ranges_m: the distance
    set S [m] (paper: inf, 15, 7.5), one attention layer per range; dropout: on the attention
    weights (`nn.MultiheadAttention`'s dropout).
    """

    def __init__(
        self,
        embed_dims: int,
        num_heads: int,
        ranges_m: Sequence[float] = (math.inf, 15.0, 7.5),
        dropout: float = 0.0,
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
        self.attentions = nn.ModuleList(
            nn.MultiheadAttention(embed_dims, num_heads, dropout=dropout, batch_first=True)
            for _ in ranges
        )

    def masks(
        self, query_xy: torch.Tensor, key_xy: torch.Tensor, key_valid: torch.Tensor
    ) -> list[torch.Tensor]:
        """One (B, Lq, Lk) bool mask per range (`key_object_mask`; distances computed once)."""
        _check_positions(query_xy, key_xy, key_valid)
        finite = any(not math.isinf(r) for r in self.ranges_m)
        dist = key_distances(query_xy, key_xy) if finite else None
        lq = query_xy.shape[1]
        return [_mask_from_distances(dist, r, key_valid, lq) for r in self.ranges_m]

    def forward(
        self,
        query: torch.Tensor,
        key: torch.Tensor,
        query_xy: torch.Tensor,
        key_xy: torch.Tensor,
        key_valid: torch.Tensor,
        query_pos: torch.Tensor | None = None,
        key_pos: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, Lq, C): the summed attention outputs (no residual).

        query: (B, Lq, C); key: (B, Lk, C), also the value; query_xy: (B, Lq, 2) [m];
        key_xy: (B, Lk, 2) or (B, Lk, P, 2) [m]; key_valid: (B, Lk) bool; query_pos /
        key_pos: (B, Lq, C) / (B, Lk, C) positional embeddings added to query / key.
        Queries of a sample without any valid key get 0.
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
        k = key if key_pos is None else key + key_pos
        out = torch.zeros_like(query)
        for mask, attn in zip(
            self.masks(query_xy, key_xy, key_valid), self.attentions, strict=True
        ):
            heads_mask = mask.repeat_interleave(self.num_heads, dim=0)  # (B * heads, Lq, Lk)
            out = out + attn(q, k, key, attn_mask=heads_mask, need_weights=False)[0]
        has_key = key_valid.any(dim=1)[:, None, None]  # (B, 1, 1)
        return torch.where(has_key, out, torch.zeros_like(out))
