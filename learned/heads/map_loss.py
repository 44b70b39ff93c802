"""Permutation-invariant set loss of the map head (MapTR / VAD `loss_single` per layer).

A map element has no preferred point order: a polyline reads the same forwards and
backwards, and a closed polygon from any vertex in either direction. MapTR therefore matches
and regresses every prediction against the *closest* of each GT's equivalent orderings
(`map_gt_permutations`). Per decoder layer (each matched on its own):
- matching (MapTR `MapTRAssigner`): cost = match_cls_cost * FocalLossCost + match_pts_cost *
  min over the GT's orderings of the L1 distance between the point sets, with points
  normalised by the BEV range (x, y each to [0, 1], MapTR's `normalize_2d_pts` by pc_range).
  The L1 is `OrderedPtsL1Cost`'s: the *sum* over the N points and both coordinates (cdist
  with p = 1 on the flattened points), so match_pts_cost = 1.0 is VAD's weight; a
  per-point mean would make it 2N times weaker against the class cost;
- classification: sigmoid focal loss over all instance queries, unmatched = background,
  divided by max(number of GT elements in the batch, 1);
- points (`PtsL1Loss`): L1 in normalised coordinates between each matched prediction and the
  ordering of its GT chosen by the matching, summed over points and coordinates, divided by
  the same count;
- direction (`PtsDirCosLoss`, dir_interval 1): 1 - cos between consecutive-point direction
  vectors of the prediction and of that ordering, in metres, summed over the N - 1
  segments, divided by the same count.
Terms carry their loss weights (VAD: focal 2.0, points 1.0, direction 0.005). When the head
predicts a different number of points than the GT has, predictions are resampled to the GT's
count by linear interpolation, as MapTR does.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from learned.heads.focal_loss import focal_cost, sigmoid_focal_loss
from learned.heads.map_head import MapOutput
from learned.heads.matching import Match, match_batch
from learned.perception.bev_grid import BEVGridConfig, xy_to_normalised
from ppad_opt.data.batch import Batch

__all__ = [
    "CLOSED_TOL_M",
    "MapLossConfig",
    "MapTargets",
    "map_cost",
    "map_gt_permutations",
    "map_loss",
    "map_targets",
]

CLOSED_TOL_M = 1e-4
"""An element whose first and last points are this close [m] is a closed polygon (the data
keeps a ring's closing point exactly, `ppad_opt.data.map_vectors.resample_polyline`)."""


@dataclass(frozen=True)
class MapLossConfig:
    """Loss weights (cls_weight, pts_weight, dir_weight), matching-cost weights
    (match_cls_cost on the focal cost, match_pts_cost on the summed normalised L1, module
    docstring) and focal alpha / gamma. Defaults: VAD's e2e / stage-1 config."""

    cls_weight: float = 2.0
    pts_weight: float = 1.0
    dir_weight: float = 0.005
    match_cls_cost: float = 2.0
    match_pts_cost: float = 1.0
    alpha: float = 0.25
    gamma: float = 2.0

    def __post_init__(self) -> None:
        names = ("cls_weight", "pts_weight", "dir_weight", "match_cls_cost", "match_pts_cost")
        for name in (*names, "gamma"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"MapLossConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"MapLossConfig.alpha must be in [0, 1], got {self.alpha}")


def map_gt_permutations(
    points: torch.Tensor,
    labels: torch.Tensor,
    closed_classes: Collection[int] | None = None,
    closed_tol_m: float = CLOSED_TOL_M,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The equivalent point orderings of G map elements.

    points: (G, N, 2) [m], ordered along each element; labels: (G,) `MapClass`;
    closed_classes: classes whose closed elements get cyclic shifts (None: every class, as
    MapTR decides by geometry alone). Returns (orderings (G, P_max, N, 2), valid (G, P_max)
    bool); ordering 0 is the element as given; invalid slots hold zeros.
    - open polyline: itself and its reverse (2 orderings);
    - closed polygon (first point within `closed_tol_m` of the last): its N - 1 distinct
      points rolled by 0..N-2 positions and re-closed, for both directions (2 (N - 1)).
    P_max = 2 (N - 1) when any element is closed, else 2.

    MapTR's `shift_fixed_num_sampled_points_v2` (VAD's `map_gt_shift_pts_pattern='v2'`)
    rolls the *original* ring vertices, re-samples each shifted ring to N points and keeps
    one direction (at most N - 1 shifts); the batch only holds the N resampled points, so the
    shifts here roll those, which is MapTR's `_v4` (equal to v2 when the ring's vertices are
    the sample points). Both directions are kept, as v4 does: a polygon as a set of points
    has 2 (N - 1) orderings; the converter orients every ring the same way (exterior
    clockwise), so the reversed ones only spare a prediction that traverses a ring the
    other way. Open polylines get exactly v2's forward / reversed pair.
    """
    if points.ndim != 3 or points.shape[-1] != 2 or points.shape[1] < 2:
        raise ValueError(f"points must have shape (G, N >= 2, 2), got {tuple(points.shape)}")
    if labels.shape != points.shape[:1]:
        raise ValueError(f"labels must have shape ({points.shape[0]},), got {tuple(labels.shape)}")
    g, n = points.shape[:2]
    closed = (points[:, 0] - points[:, -1]).abs().amax(-1) <= closed_tol_m
    if closed_classes is not None:
        allowed = torch.tensor(sorted(closed_classes), dtype=labels.dtype, device=labels.device)
        closed = closed & torch.isin(labels, allowed)
    polyline = torch.stack([points, points.flip(1)], dim=1)  # (G, 2, N, 2)
    if not bool(closed.any()):
        return polyline, torch.ones(g, 2, dtype=torch.bool, device=points.device)
    m = n - 1
    j = torch.arange(m, device=points.device)
    roll = (j[None, :] - j[:, None]) % m  # roll[k, j] = (j - k) mod m, np.roll by k
    ring = points[:, :m]
    shifted = torch.cat([ring[:, roll], ring.flip(1)[:, roll]], dim=1)  # (G, 2m, m, 2)
    shifted = torch.cat([shifted, shifted[:, :, :1]], dim=2)  # re-close: (G, 2m, N, 2)
    padded = torch.cat([polyline, polyline.new_zeros(g, 2 * m - 2, n, 2)], dim=1)
    orderings = torch.where(closed[:, None, None, None], shifted, padded)
    valid = torch.arange(2 * m, device=points.device)[None] < 2
    valid = valid | closed[:, None]
    return orderings, valid


@dataclass(frozen=True)
class MapTargets:
    """Per-sample map targets (tuples of B tensors, G_b = valid elements of sample b).

    points: (G_b, N, 2) [m]; labels: (G_b,) int64 `MapClass`; orderings: (G_b, P, N, 2) [m]
    and ordering_valid: (G_b, P) from `map_gt_permutations`; map_index: (G_b,) int64 the
    element slot in the Batch.
    """

    points: tuple[torch.Tensor, ...]
    labels: tuple[torch.Tensor, ...]
    orderings: tuple[torch.Tensor, ...]
    ordering_valid: tuple[torch.Tensor, ...]
    map_index: tuple[torch.Tensor, ...]

    @property
    def num_targets(self) -> int:
        return sum(int(t.shape[0]) for t in self.labels)


def map_targets(batch: Batch, num_classes: int = 3) -> MapTargets:
    """`MapTargets` of the elements with map_valid True and a label in 0..num_classes-1
    (padding is never a target), in the Batch's order."""
    valid = batch.map_valid & (batch.map_label >= 0) & (batch.map_label < num_classes)
    out: list[list[torch.Tensor]] = [[], [], [], [], []]
    for b in range(batch.batch_size):
        idx = valid[b].nonzero().squeeze(1)
        pts, labels = batch.map_points[b, idx], batch.map_label[b, idx].long()
        orderings, ordering_valid = map_gt_permutations(pts, labels)
        for lst, t in zip(out, (pts, labels, orderings, ordering_valid, idx), strict=True):
            lst.append(t)
    return MapTargets(*(tuple(lst) for lst in out))


def map_cost(
    logits: torch.Tensor,
    points: torch.Tensor,
    labels: torch.Tensor,
    orderings: torch.Tensor,
    ordering_valid: torch.Tensor,
    cfg: MapLossConfig,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Matching cost of one sample: ((Nv, G) cost, (Nv, G) int64 index of the closest valid
    ordering of each GT for each prediction).

    logits: (Nv, K); points: (Nv, N, 2) and orderings: (G, P, N, 2), both normalised;
    ordering_valid: (G, P); labels: (G,).
    """
    nv, g, p = points.shape[0], orderings.shape[0], orderings.shape[1]
    cls = focal_cost(logits.float(), labels, cfg.alpha, cfg.gamma)
    if g == 0:
        return cls, torch.zeros(nv, 0, dtype=torch.int64, device=points.device)
    l1 = torch.cdist(points.flatten(1).float(), orderings.flatten(2).flatten(0, 1).float(), p=1)
    l1 = l1.view(nv, g, p).masked_fill(~ordering_valid[None], torch.inf)
    pts_cost, best = l1.min(-1)
    return cfg.match_cls_cost * cls + cfg.match_pts_cost * pts_cost, best


def _resample(points: torch.Tensor, n: int) -> torch.Tensor:
    """(..., Np, 2) -> (..., n, 2) by linear interpolation along the points (endpoints kept)."""
    if points.shape[-2] == n:
        return points
    lead = points.shape[:-2]
    flat = points.reshape(-1, *points.shape[-2:]).transpose(1, 2)
    out = F.interpolate(flat, size=n, mode="linear", align_corners=True)
    return out.transpose(1, 2).reshape(*lead, n, 2)


def map_loss(
    out: MapOutput,
    batch: Batch,
    cfg: MapLossConfig | None = None,
    *,
    grid: BEVGridConfig | None = None,
) -> tuple[dict[str, torch.Tensor], Match]:
    """Map loss terms and the last layer's `Match` (module docstring).

    grid: the BEV grid whose ranges normalise the points (default `BEVGridConfig()`, VAD's
    pc_range); pass the map head's grid. Terms (scalars, weights applied): 'map_cls',
    'map_pts', 'map_dir' for the last layer and 'map_cls_d{i}', 'map_pts_d{i}', 'map_dir_d{i}'
    for the earlier layers. The Match's gt_idx index `map_targets(batch)`.
    """
    cfg, grid = cfg or MapLossConfig(), grid or BEVGridConfig()
    num_layers, b, nv, k = out.logits.shape
    if b != batch.batch_size:
        raise ValueError(f"map_loss: output batch {b}, Batch has {batch.batch_size}")
    device, dtype = out.points.device, out.points.dtype
    t = map_targets(batch, k)
    n = batch.map_points.shape[2]
    orderings = [o.to(device, dtype) for o in t.orderings]
    orderings_n = [xy_to_normalised(o, grid) for o in orderings]
    valid = [v.to(device) for v in t.ordering_valid]
    labels = [x.to(device) for x in t.labels]
    norm = max(t.num_targets, 1)
    terms: dict[str, torch.Tensor] = {}
    match = Match((), ())
    for layer in range(num_layers):
        logits = out.logits[layer]
        pts_m = _resample(out.points[layer], n)  # (B, Nv, N, 2) [m]
        pts_n = xy_to_normalised(pts_m, grid)
        with torch.no_grad():
            costs = [
                map_cost(logits[i], pts_n[i], labels[i], orderings_n[i], valid[i], cfg)
                for i in range(b)
            ]
        match = match_batch([c for c, _ in costs])
        cls_target = torch.full((b, nv), k, dtype=torch.int64, device=device)
        chosen = []  # per sample (K_b,) ordering index of each matched pair
        for i in range(b):
            p_idx, g_idx = match.pred_idx[i], match.gt_idx[i]
            cls_target[i, p_idx] = labels[i][g_idx]
            chosen.append(orderings[i][g_idx, costs[i][1][p_idx, g_idx]])
        target_m = torch.cat(chosen)  # (K, N, 2) [m]
        pred_m = match.gather_pred(pts_m)
        cls = sigmoid_focal_loss(logits, cls_target, cfg.alpha, cfg.gamma).sum() / norm
        pts = (xy_to_normalised(pred_m, grid) - xy_to_normalised(target_m, grid)).abs().sum()
        cos = F.cosine_similarity(pred_m.diff(dim=1), target_m.diff(dim=1), dim=-1, eps=1e-8)
        suffix = "" if layer == num_layers - 1 else f"_d{layer}"
        terms[f"map_cls{suffix}"] = cfg.cls_weight * cls
        terms[f"map_pts{suffix}"] = cfg.pts_weight * pts / norm
        terms[f"map_dir{suffix}"] = cfg.dir_weight * (1.0 - cos).sum() / norm
    return terms, match
