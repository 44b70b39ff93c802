"""BEVFormer's spatial cross-attention: BEV queries read the camera features at their pillars.

Each BEV cell's pillar points (`bev_grid.bev_pillar_points`, Z heights) are projected into
every camera with its lidar2img matrix (`project_pillars`). A query takes part in a camera's
attention when at least one of its Z points lands inside that image in front of the camera
(BEVFormer's `bev_mask`); its P sampling points are split among the Z anchors
(`MSDeformAttn.sampling(z_anchors=True)`, as BEVFormer's `MSDeformableAttention3D`). The
results are summed over the cameras that see the query and divided by their number, then
projected, with dropout and the residual. Queries no camera sees get the residual plus the
projection's bias, as in BEVFormer.

Like BEVFormer, the queries of each camera are gathered into a padded batch of the queries it
sees ("rebatching"), so the cost scales with the hits, not with cameras x cells.
"""

from __future__ import annotations

import torch
from torch import nn

from learned.perception.deformable_attention import MSDeformAttn, MSDeformAttnConfig, ms_deform_attn

__all__ = ["SpatialCrossAttention", "project_pillars"]

_MIN_DEPTH_M = 1e-5  # BEVFormer's eps: points closer to the image plane do not count as seen


def project_pillars(
    points: torch.Tensor,
    lidar2img: torch.Tensor,
    image_hw: tuple[int, int],
    canvas_hw: tuple[int, int] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pillar points in the cameras.

    points: (Q, Z, 3) [m] planning frame; lidar2img: (B, N, 4, 4) planning-frame point ->
    (u d, v d, d, 1) pixels of the (resized) image of each of N cameras; image_hw: (H, W)
    [px] of that image; canvas_hw: (H', W') [px] of the padded canvas the features were
    computed on (images padded at the bottom and right; default: image_hw). Returns (uv, hit):
    uv (B, N, Q, Z, 2) normalised canvas coordinates (u / W', v / H'; pixel centres at
    (j + 0.5) / W'), hit (B, N, Q, Z) bool: depth > 0 and (u, v) inside the image. Computed
    without gradients (the projection is geometry, not a learned quantity).
    """
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected (Q, Z, 3), got {tuple(points.shape)}")
    if lidar2img.ndim != 4 or lidar2img.shape[-2:] != (4, 4):
        raise ValueError(f"lidar2img: expected (B, N, 4, 4), got {tuple(lidar2img.shape)}")
    with torch.no_grad():
        homo = torch.cat([points, torch.ones_like(points[..., :1])], dim=-1)
        cam = torch.einsum("bnij,qzj->bnqzi", lidar2img.to(points.dtype), homo)
        depth = cam[..., 2]
        uv = cam[..., :2] / depth.clamp(min=_MIN_DEPTH_M)[..., None]
        h, w = image_hw
        inside = (uv >= 0.0).all(-1) & (uv[..., 0] <= w) & (uv[..., 1] <= h)
        hit = (depth > _MIN_DEPTH_M) & inside
        ch, cw = canvas_hw if canvas_hw is not None else image_hw
        uv = uv / uv.new_tensor([cw, ch])
    return uv, hit


class SpatialCrossAttention(nn.Module):
    """Spatial cross-attention of BEV queries to multi-camera features (module docstring).

    cfg: the deformable attention sizes (num_levels = camera feature levels; num_points
    divisible by the number of pillar heights Z).
    """

    def __init__(self, cfg: MSDeformAttnConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.attention = MSDeformAttn(cfg)  # value/output projections and sampling heads
        # on the meta device (sizes only) the most queries a camera sees; None: all of them
        self.meta_max_len: int | None = None

    def forward(
        self,
        query: torch.Tensor,
        value: torch.Tensor,
        spatial_shapes: list[tuple[int, int]],
        uv: torch.Tensor,
        hit: torch.Tensor,
        query_pos: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """query: (B, Q, C) BEV queries; value: (B, N, S, C) flattened camera features of N
        cameras (S = sum of H_l W_l, levels concatenated); spatial_shapes: L (H_l, W_l);
        uv, hit: `project_pillars` of the Q pillars, (B, N, Q, Z, 2) and (B, N, Q, Z);
        query_pos: (B, Q, C) added to the query for the sampling heads. Returns (B, Q, C)."""
        b, q, c = query.shape
        n = value.shape[1]
        if value.shape != (b, n, value.shape[2], c):
            raise ValueError(f"value: expected (B={b}, N, S, C={c}), got {tuple(value.shape)}")
        if uv.shape[:3] != (b, n, q) or hit.shape != uv.shape[:-1]:
            raise ValueError(
                f"uv / hit: expected (B={b}, N={n}, Q={q}, Z, 2) / (B, N, Q, Z), got "
                f"{tuple(uv.shape)} / {tuple(hit.shape)}"
            )
        residual = query
        if query_pos is not None:
            query = query + query_pos
        seen = hit.any(-1).flatten(0, 1)  # (B N, Q): the camera sees the query
        counts = seen.sum(-1)  # (B N,)
        if counts.is_meta:  # size estimates (`ppad bench model`): hits cannot be read
            max_len = self.meta_max_len if self.meta_max_len is not None else q
        else:
            max_len = int(counts.max()) if counts.numel() else 0
        slots = query.new_zeros(b * q, c)
        if max_len > 0:
            # rebatch: per (sample, camera), the queries it sees first, padded to max_len
            order = torch.argsort((~seen).to(torch.int8), dim=1, stable=True)[:, :max_len]
            valid = torch.arange(max_len, device=query.device)[None] < counts[:, None]
            per_cam = query[:, None].expand(b, n, q, c).flatten(0, 1)  # (B N, Q, C)
            picked = per_cam.gather(1, order[..., None].expand(-1, -1, c))
            ref = uv.flatten(0, 1).to(query.dtype)  # (B N, Q, Z, 2)
            z = ref.shape[2]
            ref = ref.gather(1, order[..., None, None].expand(-1, -1, z, 2))
            att = self.attention
            heads = self.cfg.num_heads
            values = att.value_proj(value.flatten(0, 1))  # (B N, S, C)
            values = values.view(b * n, values.shape[1], heads, c // heads)
            locations, weights = att.sampling(picked, ref, spatial_shapes, z_anchors=True)
            out = ms_deform_attn(values, spatial_shapes, locations, weights)  # (B N, L', C)
            out = out * valid[..., None].to(out.dtype)
            offsets = (torch.arange(b, device=query.device) * q).repeat_interleave(n)
            slots = out.new_zeros(b * q, c)  # out's dtype: float32 under bf16 autocast
            slots = slots.index_add(0, (order + offsets[:, None]).flatten(), out.flatten(0, 1))
        cams = seen.view(b, n, q).sum(1).clamp(min=1).to(query.dtype)  # (B, Q)
        slots = slots.view(b, q, c) / cams[..., None]
        return residual + self.attention.dropout(self.attention.output_proj(slots))
