"""Multi-scale deformable attention (Zhu et al. 2021, "Deformable DETR") in pure PyTorch.

BEVFormer's temporal self-attention and spatial cross-attention and VAD's map/agent decoders
all sample a few learned points per query on multi-scale feature maps. The original code runs
a custom CUDA kernel (mmcv `MultiScaleDeformableAttnFunction`); this project has no custom ops,
so `ms_deform_attn` is the kernel written with one `torch.nn.functional.grid_sample` per level
(bilinear, zero padding, `align_corners=False`) over a (B * heads) batch and one weighted sum.
It has the contract of mmcv's `multi_scale_deformable_attn_pytorch`, runs on any device and
dtype, and is differentiable w.r.t. the values, the sampling locations and the weights.
`ms_deform_attn_reference` is the same computation as an explicit loop (slow; tests, bench).

Sampling-location convention: (x, y) normalised to [0, 1] over each level's map, (0, 0) the
top-left corner of the top-left pixel, pixel (i, j) (row i, column j) centred at
((j + 0.5) / W, (i + 0.5) / H). Bilinear interpolation between the 4 neighbouring pixel
centres; pixels outside the map read as 0, so a location more than one pixel outside gives 0.

`MSDeformAttn` is the module (mmcv `MultiScaleDeformableAttention`: value projection, offset
and weight heads initialised as Deformable DETR, output projection, dropout, residual).
Its `sampling` gives the locations and weights alone, also in BEVFormer's Z-anchor mode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "MSDeformAttn",
    "MSDeformAttnConfig",
    "SpatialShapes",
    "initial_offsets",
    "ms_deform_attn",
    "ms_deform_attn_reference",
]

SpatialShapes = torch.Tensor | Sequence[tuple[int, int]]
"""(L, 2) int64 tensor or a sequence of L (H_l, W_l) pairs, in the order of the levels."""


def _level_shapes(spatial_shapes: SpatialShapes) -> list[tuple[int, int]]:
    """[(H_l, W_l)] as Python ints (a tensor is read back to the host, as mmcv does)."""
    if isinstance(spatial_shapes, torch.Tensor):
        if spatial_shapes.ndim != 2 or spatial_shapes.shape[1] != 2:
            raise ValueError(
                f"spatial_shapes must have shape (L, 2) (H, W per level), got "
                f"{tuple(spatial_shapes.shape)}"
            )
        if spatial_shapes.is_floating_point():
            raise ValueError(f"spatial_shapes must be integer, got {spatial_shapes.dtype}")
        shapes = [(int(h), int(w)) for h, w in spatial_shapes.tolist()]
    else:
        shapes = []
        for hw in spatial_shapes:
            if len(hw) != 2:
                raise ValueError(f"spatial_shapes must hold (H, W) pairs, got {hw!r}")
            shapes.append((int(hw[0]), int(hw[1])))
    if not shapes or min(min(hw) for hw in shapes) < 1:
        raise ValueError(f"spatial_shapes must be L >= 1 positive (H, W) pairs, got {shapes}")
    return shapes


def _check_inputs(
    value: torch.Tensor,
    spatial_shapes: SpatialShapes,
    sampling_locations: torch.Tensor,
    attention_weights: torch.Tensor,
) -> list[tuple[int, int]]:
    """Validate the shapes of `ms_deform_attn`'s arguments; return [(H_l, W_l)]."""
    shapes = _level_shapes(spatial_shapes)
    if value.ndim != 4:
        raise ValueError(f"value must have shape (B, S, heads, D), got {tuple(value.shape)}")
    b, s, heads, _ = value.shape
    n_levels, total = len(shapes), sum(h * w for h, w in shapes)
    if s != total:
        raise ValueError(
            f"value has S={s} positions, spatial_shapes {shapes} sum to S={total} "
            "(value must be (B, sum of H_l * W_l, heads, D))"
        )
    loc = sampling_locations
    if loc.ndim != 6 or (loc.shape[0], *loc.shape[2:4], loc.shape[5]) != (b, heads, n_levels, 2):
        raise ValueError(
            f"sampling_locations must have shape (B={b}, Q, heads={heads}, L={n_levels}, P, 2), "
            f"got {tuple(loc.shape)}"
        )
    if attention_weights.shape != loc.shape[:5]:
        raise ValueError(
            f"attention_weights must have shape (B, Q, heads, L, P) = {tuple(loc.shape[:5])}, "
            f"got {tuple(attention_weights.shape)}"
        )
    named = {"value": value, "sampling_locations": loc, "attention_weights": attention_weights}
    for name, t in named.items():
        if not t.is_floating_point():
            raise ValueError(f"{name} must be a floating-point tensor, got {t.dtype}")
    return shapes


def _kernel_dtype(*tensors: torch.Tensor) -> torch.dtype:
    """The dtype `ms_deform_attn` computes in: the widest of the inputs, at least float32
    (under bf16 autocast the projections give bfloat16 values and offsets; sampling locations
    need float32's resolution, and mmcv's kernel samples in float32 too)."""
    dtype = torch.float32
    for t in tensors:
        dtype = torch.promote_types(dtype, t.dtype)
    return dtype


def ms_deform_attn(
    value: torch.Tensor,
    spatial_shapes: SpatialShapes,
    sampling_locations: torch.Tensor,
    attention_weights: torch.Tensor,
) -> torch.Tensor:
    """Multi-scale deformable attention: for every query and head, the weighted sum over levels
    and points of the bilinearly sampled values.

    value: (B, S, heads, D), S = sum of H_l * W_l, each level flattened row-major (y then x),
    levels concatenated in order; spatial_shapes: (L, 2) (H_l, W_l); sampling_locations:
    (B, Q, heads, L, P, 2) normalised (x, y) in [0, 1] of each level's map (module docstring;
    outside is allowed and reads zeros); attention_weights: (B, Q, heads, L, P), used as given
    (the caller normalises them). Returns (B, Q, heads * D), heads-major (head h's D channels
    at h * D ... (h + 1) * D - 1), on `value`'s device, in the widest dtype of the three
    inputs and at least float32 (autocast off inside: bfloat16 inputs are sampled in float32).
    """
    shapes = _check_inputs(value, spatial_shapes, sampling_locations, attention_weights)
    dtype = _kernel_dtype(value, sampling_locations, attention_weights)
    device = value.device.type
    if device in ("cpu", "cuda") and torch.is_autocast_enabled(device):
        with torch.autocast(device, enabled=False):
            return _sample(shapes, value.to(dtype), sampling_locations.to(dtype),
                           attention_weights.to(dtype))  # fmt: skip
    return _sample(
        shapes, value.to(dtype), sampling_locations.to(dtype), attention_weights.to(dtype)
    )


def _sample(
    shapes: list[tuple[int, int]],
    value: torch.Tensor,
    sampling_locations: torch.Tensor,
    attention_weights: torch.Tensor,
) -> torch.Tensor:
    """`ms_deform_attn` on checked inputs of one dtype."""
    b, _, heads, d = value.shape
    _, q, _, n_levels, p, _ = sampling_locations.shape
    grids = 2.0 * sampling_locations - 1.0  # grid_sample's [-1, 1], align_corners=False
    sampled = []
    for level, value_l in enumerate(value.split([h * w for h, w in shapes], dim=1)):
        h, w = shapes[level]
        maps = value_l.flatten(2).transpose(1, 2).reshape(b * heads, d, h, w)
        # (B * heads, Q, P, 2), contiguous: grid_sample is about 2x slower on a strided grid
        grid = grids[:, :, :, level].transpose(1, 2).reshape(b * heads, q, p, 2).contiguous()
        sampled.append(
            F.grid_sample(maps, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        )  # (B * heads, D, Q, P)
    weights = attention_weights.transpose(1, 2).reshape(b * heads, 1, q, n_levels * p)
    stacked = sampled[0] if n_levels == 1 else torch.stack(sampled, dim=-2).flatten(-2)
    out = (stacked * weights).sum(-1)  # (B * heads, D, Q)
    return out.view(b, heads * d, q).transpose(1, 2).contiguous()


def ms_deform_attn_reference(
    value: torch.Tensor,
    spatial_shapes: SpatialShapes,
    sampling_locations: torch.Tensor,
    attention_weights: torch.Tensor,
) -> torch.Tensor:
    """`ms_deform_attn` as an explicit loop over batch, query, head, level and point, with the
    bilinear interpolation written out: the 4 pixels around the location, weights from its
    fractional position in pixel units, pixels outside the map contributing 0.

    Same arguments, result and dtype; built from torch ops on the location and weight entries,
    so autograd differentiates it too (the floor is piecewise constant). Very slow (Python per
    sampled point, about 0.2 ms each on a CPU): only for tests and the benchmark.
    """
    shapes = _check_inputs(value, spatial_shapes, sampling_locations, attention_weights)
    b_size, _, heads, d = value.shape
    _, q_size, _, _, p_size, _ = sampling_locations.shape
    starts = [0]
    for h, w in shapes[:-1]:
        starts.append(starts[-1] + h * w)
    rows = []
    for b in range(b_size):
        for q in range(q_size):
            for head in range(heads):
                acc = value.new_zeros(d)
                for level, (h, w) in enumerate(shapes):
                    for p in range(p_size):
                        x = sampling_locations[b, q, head, level, p, 0] * w - 0.5  # pixel units
                        y = sampling_locations[b, q, head, level, p, 1] * h - 0.5
                        x0, y0 = math.floor(float(x.detach())), math.floor(float(y.detach()))
                        fx, fy = x - x0, y - y0
                        corner = value.new_zeros(d)
                        for iy, wy in ((y0, 1.0 - fy), (y0 + 1, fy)):
                            for ix, wx in ((x0, 1.0 - fx), (x0 + 1, fx)):
                                if 0 <= iy < h and 0 <= ix < w:
                                    pixel = value[b, starts[level] + iy * w + ix, head]
                                    corner = corner + wy * wx * pixel
                        acc = acc + attention_weights[b, q, head, level, p] * corner
                rows.append(acc)
    return torch.stack(rows).view(b_size, q_size, heads * d)


@dataclass(frozen=True)
class MSDeformAttnConfig:
    """embed_dims: C, the query/value width; num_heads: attention heads (C / heads channels
    each); num_levels: L feature levels; num_points: P sampling points per head and level;
    dropout: on the output before the residual (mmcv's default 0.1)."""

    embed_dims: int = 256
    num_heads: int = 8
    num_levels: int = 4
    num_points: int = 4
    dropout: float = 0.1

    def __post_init__(self) -> None:
        for name in ("embed_dims", "num_heads", "num_levels", "num_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.embed_dims % self.num_heads:
            raise ValueError(
                f"embed_dims ({self.embed_dims}) must be divisible by num_heads ({self.num_heads})"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")


def initial_offsets(num_heads: int, num_levels: int, num_points: int) -> torch.Tensor:
    """(heads, L, P, 2) Deformable DETR's initial sampling offsets [pixels of each level]:
    head h looks along theta_h = h * 2 pi / heads, direction (cos, sin) scaled so its larger
    component is +-1 (a point of the unit square's border), point p at (p + 1) times that
    direction; the same for every level. `MSDeformAttn.sampling_offsets.bias` starts as this."""
    thetas = torch.arange(num_heads, dtype=torch.float64) * (2.0 * math.pi / num_heads)
    grid = torch.stack([thetas.cos(), thetas.sin()], dim=-1)
    grid = grid / grid.abs().max(dim=-1, keepdim=True).values  # (heads, 2)
    scale = torch.arange(1, num_points + 1, dtype=torch.float64)
    out = grid[:, None, None, :] * scale[None, None, :, None]  # (heads, 1, P, 2)
    return out.expand(num_heads, num_levels, num_points, 2).float().contiguous()


class MSDeformAttn(nn.Module):
    """Multi-scale deformable attention with projections, dropout and residual (module doc).

    Offsets are in pixels of each level: location = reference + offset / (W_l, H_l).
    """

    def __init__(self, cfg: MSDeformAttnConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c, n_samples = cfg.embed_dims, cfg.num_heads * cfg.num_levels * cfg.num_points
        self.value_proj = nn.Linear(c, c)
        self.sampling_offsets = nn.Linear(c, n_samples * 2)
        self.attention_weights = nn.Linear(c, n_samples)
        self.output_proj = nn.Linear(c, c)
        self.dropout = nn.Dropout(cfg.dropout)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Deformable DETR's init: offset and weight heads 0 (bias of the offsets:
        `initial_offsets`, so uniform weights over the L x P points at first), value and
        output projections xavier-uniform with zero bias."""
        cfg = self.cfg
        with torch.no_grad():
            nn.init.zeros_(self.sampling_offsets.weight)
            bias = initial_offsets(cfg.num_heads, cfg.num_levels, cfg.num_points)
            self.sampling_offsets.bias.copy_(bias.view(-1))
            nn.init.zeros_(self.attention_weights.weight)
            nn.init.zeros_(self.attention_weights.bias)
            for proj in (self.value_proj, self.output_proj):
                nn.init.xavier_uniform_(proj.weight)
                nn.init.zeros_(proj.bias)

    def sampling(
        self,
        query: torch.Tensor,
        reference_points: torch.Tensor,
        spatial_shapes: SpatialShapes,
        *,
        z_anchors: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Sampling locations (B, Q, heads, L, P, 2) and softmax weights (B, Q, heads, L, P)
        (over the L x P points of each head) predicted from `query` (B, Q, C), query_pos
        already added.

        reference_points, normalised (x, y) as `ms_deform_attn`'s locations:
        (B, Q, 2), one point for all levels, or (B, Q, L, 2), one per level; with
        `z_anchors=True` (BEVFormer's `MSDeformableAttention3D`, several heights projected
        to the image), (B, Q, Z, 2), Z anchors shared by all levels, Z dividing P: point p of
        every head and level belongs to anchor p % Z (P / Z points per anchor) and is that
        anchor plus its offset.
        """
        cfg, shapes = self.cfg, _level_shapes(spatial_shapes)
        if query.ndim != 3 or query.shape[2] != cfg.embed_dims:
            raise ValueError(
                f"query must have shape (B, Q, C={cfg.embed_dims}), got {tuple(query.shape)}"
            )
        if len(shapes) != cfg.num_levels:
            raise ValueError(
                f"spatial_shapes has {len(shapes)} levels, num_levels is {cfg.num_levels}"
            )
        b, q, _ = query.shape
        heads, n_levels, n_points = cfg.num_heads, cfg.num_levels, cfg.num_points
        offsets = self.sampling_offsets(query).view(b, q, heads, n_levels, n_points, 2)
        logits = self.attention_weights(query).view(b, q, heads, n_levels * n_points)
        weights = logits.softmax(-1).view(b, q, heads, n_levels, n_points)
        normaliser = query.new_tensor([[w, h] for h, w in shapes])  # (L, 2) (W_l, H_l)
        offsets = offsets / normaliser[:, None, :]
        ref = reference_points
        if z_anchors:
            if ref.ndim != 4 or ref.shape[:2] != (b, q) or ref.shape[3] != 2:
                raise ValueError(
                    f"reference_points must have shape (B={b}, Q={q}, Z, 2) with z_anchors, "
                    f"got {tuple(ref.shape)}"
                )
            z = ref.shape[2]
            if n_points % z:
                raise ValueError(f"num_points ({n_points}) must be divisible by Z ({z})")
            grouped = offsets.view(b, q, heads, n_levels, n_points // z, z, 2)
            locations = (ref[:, :, None, None, None] + grouped).flatten(4, 5)
            return locations, weights
        if ref.shape != (b, q, 2) and ref.shape != (b, q, n_levels, 2):
            raise ValueError(
                f"reference_points must have shape (B={b}, Q={q}, 2) or (B, Q, L={n_levels}, 2)"
                f" (or (B, Q, Z, 2) with z_anchors=True), got {tuple(ref.shape)}"
            )
        return ref.reshape(b, q, 1, -1, 1, 2) + offsets, weights  # (B, Q, 1, 1 or L, 1, 2)

    def forward(
        self,
        query: torch.Tensor,
        value: torch.Tensor,
        reference_points: torch.Tensor,
        spatial_shapes: SpatialShapes,
        query_pos: torch.Tensor | None = None,
        key_padding_mask: torch.Tensor | None = None,
        identity: torch.Tensor | None = None,
        *,
        z_anchors: bool = False,
    ) -> torch.Tensor:
        """(B, Q, C): identity + dropout(output_proj(deformable attention)).

        query: (B, Q, C); value: (B, S, C), the levels of `spatial_shapes` flattened and
        concatenated as `ms_deform_attn`'s; reference_points: see `sampling`; query_pos:
        (B, Q, C) added to the query for the offset/weight heads (not to the identity);
        key_padding_mask: (B, S) bool, True = padded, those values are zeroed; identity:
        (B, Q, C) residual, the query (before query_pos) by default.
        """
        if identity is None:
            identity = query
        if query_pos is not None:
            if query_pos.shape != query.shape:
                raise ValueError(
                    f"query_pos must have the query's shape {tuple(query.shape)}, got "
                    f"{tuple(query_pos.shape)}"
                )
            query = query + query_pos
        b, c = query.shape[0], self.cfg.embed_dims
        if value.ndim != 3 or value.shape[0] != b or value.shape[2] != c:
            raise ValueError(f"value must have shape (B={b}, S, C={c}), got {tuple(value.shape)}")
        value = self.value_proj(value)
        if key_padding_mask is not None:
            if key_padding_mask.shape != value.shape[:2] or key_padding_mask.dtype != torch.bool:
                raise ValueError(
                    f"key_padding_mask must be bool of shape (B, S) = {tuple(value.shape[:2])}, "
                    f"got {key_padding_mask.dtype} {tuple(key_padding_mask.shape)}"
                )
            value = value.masked_fill(key_padding_mask[..., None], 0.0)
        locations, weights = self.sampling(
            query, reference_points, spatial_shapes, z_anchors=z_anchors
        )
        heads = self.cfg.num_heads
        out = ms_deform_attn(
            value.view(b, -1, heads, c // heads), spatial_shapes, locations, weights
        )
        return identity + self.dropout(self.output_proj(out))
