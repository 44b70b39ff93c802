"""Map terms of the planning constraint loss (PPAD eq. 6: L_bd, L_dir).

As VAD (`projects/mmdet3d_plugin/VAD/utils/plan_loss.py`: `PlanMapBoundLoss`,
`PlanMapDirectionLoss`) on the GT-command plan: distance to the nearest road boundary and heading
difference to the nearest lane divider, each the mean over the supervised steps. Frames and
gradients: see `learned.planning.planning_losses`, `learned.planning.planning_loss_config`.
"""

from __future__ import annotations

import math

import torch

from learned.planning.loss_tensors import (
    FAR_M,
    expect_shape,
    masked_mean,
    safe_atan2,
    safe_norm,
    step_mask,
)
from learned.planning.planning_loss_config import PlanningLossConfig

__all__ = ["boundary_loss", "direction_loss"]


def boundary_loss(
    ego_plan_xy: torch.Tensor,
    map_points: torch.Tensor,
    map_labels: torch.Tensor,
    map_scores: torch.Tensor,
    cfg: PlanningLossConfig,
    *,
    step_valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """VAD `PlanMapBoundLoss` [m]: relu(dis_thresh - d) per waypoint, d the distance to the
    nearest point of a usable boundary (label `boundary_class`, score >= map_score_thresh).

    ego_plan_xy: (B, T, 2) [m] absolute; map_points: (B, M, N, 2) [m]; map_labels, map_scores:
    (B, M). If step t's segment (waypoint t-1 -> t, the origin before step 0) intersects the
    boundary instance nearest to waypoint t, steps t.. are zeroed (VAD's rule). Returns () the
    mean over supervised steps.
    """
    _check_map(ego_plan_xy, map_points, map_labels, map_scores)
    b = ego_plan_xy.shape[0]
    steps = step_mask(ego_plan_xy, step_valid)
    if map_points.shape[1] == 0:
        return masked_mean(ego_plan_xy[..., 0] * 0.0, steps)
    points = (map_points.detach() if cfg.detach_perception else map_points).to(ego_plan_xy)
    usable = _usable_map(map_labels, map_scores, cfg.boundary_class, cfg)  # (B, M)
    dist = safe_norm(ego_plan_xy[:, :, None, None] - points[:, None])  # (B, T, M, N)
    dist = torch.where(usable[:, None, :, None], dist, FAR_M)
    loss = torch.relu(cfg.boundary_dist_thresh_m - dist.flatten(2).min(dim=-1).values)
    with torch.no_grad():
        inst = dist.min(dim=-1).values.argmin(dim=-1)  # (B, T) nearest instance
        rows = torch.arange(b, device=inst.device)[:, None]
        poly = points.detach()[rows, inst]  # (B, T, N, 2)
        ends = ego_plan_xy.detach()
        starts = torch.cat([torch.zeros_like(ends[:, :1]), ends[:, :-1]], dim=1)
        hit = _segments_intersect(
            starts[:, :, None], ends[:, :, None], poly[:, :, :-1], poly[:, :, 1:]
        )
        crossed = hit.any(dim=-1) & usable[rows, inst]
        after = crossed.to(torch.int32).cummax(dim=1).values.bool()
    return masked_mean(torch.where(after, 0.0, loss), steps)


def direction_loss(
    ego_plan_xy: torch.Tensor,
    map_points: torch.Tensor,
    map_labels: torch.Tensor,
    map_scores: torch.Tensor,
    cfg: PlanningLossConfig,
    *,
    step_valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """VAD `PlanMapDirectionLoss` [rad]: |ego yaw - lane yaw| modulo π, in [0, π/2].

    ego_plan_xy: (B, T, 2) [m]; map inputs as `boundary_loss`, usable dividers = label
    `divider_class`. Ego yaw at step t = atan2 of waypoint t -> t+1, the last repeats the
    previous (VAD; no segment from the origin). Lane yaw: from the divider point nearest to
    waypoint t to the next point (the end point uses the previous one, reversed; lanes are
    undirected, so the difference is wrapped to [-π/2, π/2]: 180° costs 0, 120° costs π/3).
    Zero where that point is farther than direction_dist_thresh_m, and for the whole sample if
    |waypoint T-1 - waypoint 0| < static_motion_thresh_m. Returns () the mean over supervised
    steps.
    """
    _check_map(ego_plan_xy, map_points, map_labels, map_scores)
    b, t = ego_plan_xy.shape[:2]
    n = map_points.shape[2]
    steps = step_mask(ego_plan_xy, step_valid)
    if map_points.shape[1] == 0 or t < 2:
        return masked_mean(ego_plan_xy[..., 0] * 0.0, steps)
    points = (map_points.detach() if cfg.detach_perception else map_points).to(ego_plan_xy)
    usable = _usable_map(map_labels, map_scores, cfg.divider_class, cfg)
    with torch.no_grad():
        ego = ego_plan_xy.detach()
        dist = safe_norm(ego[:, :, None, None] - points.detach()[:, None])  # (B, T, M, N)
        dist = torch.where(usable[:, None, :, None], dist, FAR_M).flatten(2)
        nearest, flat = dist.min(dim=-1)  # (B, T)
        inst, pt = flat // n, flat % n
        nxt = torch.where(pt == n - 1, pt - 1, pt + 1)
        moving = safe_norm(ego[:, -1] - ego[:, 0]) >= cfg.static_motion_thresh_m  # (B,)
        active = (nearest <= cfg.direction_dist_thresh_m) & moving[:, None]
    rows = torch.arange(b, device=inst.device)[:, None]
    lane = points[rows, inst, nxt] - points[rows, inst, pt]  # (B, T, 2)
    seg = ego_plan_xy[:, 1:] - ego_plan_xy[:, :-1]  # (B, T-1, 2)
    seg = torch.cat([seg, seg[:, -1:]], dim=1)
    diff = safe_atan2(seg) - safe_atan2(lane)
    wrapped = torch.remainder(diff + math.pi / 2, math.pi) - math.pi / 2
    return masked_mean(torch.where(active, wrapped.abs(), 0.0), steps)


# ----------------------------------------------------------------------------- helpers


def _usable_map(
    labels: torch.Tensor, scores: torch.Tensor, cls: int, cfg: PlanningLossConfig
) -> torch.Tensor:
    """(B, M) bool: elements of class `cls` with score >= map_score_thresh."""
    return (labels == cls) & (scores.detach() >= cfg.map_score_thresh)


def _segments_intersect(
    p0: torch.Tensor, p1: torch.Tensor, q0: torch.Tensor, q1: torch.Tensor
) -> torch.Tensor:
    """Broadcast (..., 2) segments p0-p1 and q0-q1 -> (...) bool, VAD `segments_intersect`:
    both parameters in [0, 1]; parallel or coincident segments never intersect."""
    d1, d2, w = p1 - p0, q1 - q0, q0 - p0
    det = d1[..., 0] * d2[..., 1] - d2[..., 0] * d1[..., 1]
    safe = torch.where(det != 0, det, 1.0)
    t1 = (w[..., 0] * d2[..., 1] - w[..., 1] * d2[..., 0]) / safe
    t2 = (w[..., 0] * d1[..., 1] - w[..., 1] * d1[..., 0]) / safe
    return (det != 0) & (t1 >= 0) & (t1 <= 1) & (t2 >= 0) & (t2 <= 1)


def _check_map(
    ego: torch.Tensor, points: torch.Tensor, labels: torch.Tensor, scores: torch.Tensor
) -> None:
    expect_shape("ego_plan_xy", ego, (None, None, 2))
    expect_shape("map_points", points, (ego.shape[0], None, None, 2))
    if points.shape[2] < 2:
        raise ValueError(f"map_points: need N >= 2 points per element, got {points.shape[2]}")
    expect_shape("map_labels", labels, tuple(points.shape[:2]))
    expect_shape("map_scores", scores, tuple(points.shape[:2]))
