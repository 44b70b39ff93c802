"""Planning losses of PPAD (ECCV 2024, §3.5): the planning L1 (eq. 7) and the constraint loss
L_C = λ3 L_CA-Col + λ4 L_bd + λ5 L_dir (eq. 6), as pure functions of tensors.

The constraint terms follow VAD (`projects/mmdet3d_plugin/VAD/utils/plan_loss.py`:
`PlanCollisionLoss`, `PlanMapBoundLoss`, `PlanMapDirectionLoss`, called from
`VADHead.loss_planning`) on the GT-command plan, except the collision term, which is PPAD's
confidence-aware one. This module holds the L1 and `planning_loss`, which combines the terms; they
live in `learned.planning.plan_collision_loss` and `learned.planning.plan_map_losses`, the config
and scene inputs in `learned.planning.planning_loss_config` (which also says which inputs get
gradients), the shared tensor helpers in `learned.planning.loss_tensors`. Every public name is
re-exported here.

Reductions: every term is the mean of VAD's per-element loss tensor over the supervised
elements (the valid GT future steps of `Batch.ego_fut_valid`, as VAD's `weight=ego_fut_masks`),
pooled over the batch: coordinates for the L1 (as `learned/models/ego_mlp.py`; VAD's mean over all
3 x T x 2 slots is a third of it), (step, axis) pairs for the collision (VAD's (B, T, 2) tensor:
the per-step penalty relu(1.5-|dx|) + relu(3.0-|dy|) counts halved), steps for the boundary
and direction terms. An empty set gives 0 that is still a function of the plan.

Frames: planning frame (LiDAR_TOP: x right, y forward), metres, radians; T = 6 steps of 0.5 s.
The same functions take predicted perception (scores thresholded) or the ground truth
(`gt_scene_for_losses`, scores 1).
"""

from __future__ import annotations

import torch

from learned.planning.loss_tensors import expect_shape, masked_mean
from learned.planning.plan_collision_loss import ca_collision_loss, vad_collision_loss
from learned.planning.plan_map_losses import boundary_loss, direction_loss
from learned.planning.planning_loss_config import LossScene, PlanningLossConfig, gt_scene_for_losses
from ppad_opt.data.batch import Batch

__all__ = [
    "LossScene",
    "PlanningLossConfig",
    "boundary_loss",
    "ca_collision_loss",
    "direction_loss",
    "gt_scene_for_losses",
    "offsets_from_positions",
    "plan_l1_loss",
    "planning_loss",
    "vad_collision_loss",
]


def offsets_from_positions(
    xy: torch.Tensor, valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-step offsets from absolute positions that start at the origin.

    xy: (..., T, 2) [m] positions after steps 1..T (relative to the start point); valid:
    (..., T) bool. Returns offsets (..., T, 2) [m] (xy[t] - xy[t-1], xy[-1] = 0) and their
    validity (..., T): both endpoints valid (the start always is).
    """
    prev = torch.cat([torch.zeros_like(xy[..., :1, :]), xy[..., :-1, :]], dim=-2)
    prev_ok = torch.cat([torch.ones_like(valid[..., :1]), valid[..., :-1]], dim=-1)
    return xy - prev, valid & prev_ok


def plan_l1_loss(ego_offsets: torch.Tensor, batch: Batch) -> torch.Tensor:
    """Eq. 7 / VAD `loss_plan_reg`: L1 [m] of the GT-command mode's per-step offsets.

    ego_offsets: (B, 3, T, 2) [m] in `Command` order. The GT offsets difference
    `batch.ego_fut_xy` from the origin; an offset counts when both of its endpoints are valid.
    Returns () the mean over the supervised coordinates of the batch.
    """
    _check_plans(ego_offsets, batch)
    pred = ego_offsets[torch.arange(ego_offsets.shape[0], device=ego_offsets.device), batch.command]
    gt, ok = offsets_from_positions(batch.ego_fut_xy.to(pred), batch.ego_fut_valid.to(pred.device))
    return masked_mean((pred - gt).abs(), ok[..., None].expand_as(pred))


def planning_loss(
    ego_offsets: torch.Tensor,
    agent_traj: torch.Tensor,
    agent_mode_logits: torch.Tensor,
    agent_scores: torch.Tensor,
    agent_labels: torch.Tensor,
    map_points: torch.Tensor,
    map_labels: torch.Tensor,
    map_scores: torch.Tensor,
    batch: Batch,
    cfg: PlanningLossConfig,
    *,
    agent_step_valid: torch.Tensor | None = None,
    ego_start_xy: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """L_Plan + L_C of eq. 6-7 for one branch (clean or noisy), each term already weighted.

    ego_offsets: (B, 3, T, 2) [m] per-step offsets in `Command` order; the constraint terms
    use the GT command's plan, cumulated from the origin, on the steps valid in
    `batch.ego_fut_valid`. ego_start_xy: optional (B, 3, T, 2) [m] where each step starts
    (the noisy branch: the noisy GT positions, `PredictionPlanningOutput.ego_start_xy`): the
    constraint terms then use ego_start_xy + ego_offsets, the positions that branch reaches,
    while the L1 term stays on the offsets (§3.4: the offset to the next GT waypoint whatever
    the noisy start). Perception inputs: see `LossScene` (`planning_loss(off,
    **gt_scene_for_losses(batch)._asdict(), batch=batch, cfg=cfg)` for the ground truth).
    Returns () tensors 'plan_l1', 'plan_collision' (CA or VAD per `use_ca_collision`),
    'plan_boundary', 'plan_direction'; their sum is L_C + L_Plan, so the model forms eq. 8 as
    L_S + 0.6 sum(clean terms) + 0.4 sum(noisy terms).
    """
    _check_plans(ego_offsets, batch)
    rows = torch.arange(ego_offsets.shape[0], device=ego_offsets.device)
    plan = ego_offsets[rows, batch.command].cumsum(dim=1)  # (B, T, 2)
    if ego_start_xy is not None:
        expect_shape("ego_start_xy", ego_start_xy, tuple(ego_offsets.shape))
        plan = ego_start_xy[rows, batch.command].to(plan.dtype) + ego_offsets[rows, batch.command]
    steps = batch.ego_fut_valid.to(plan.device)
    collision = ca_collision_loss if cfg.use_ca_collision else vad_collision_loss
    col = collision(
        plan,
        agent_traj,
        agent_mode_logits,
        agent_scores,
        agent_labels,
        cfg,
        step_valid=steps,
        agent_step_valid=agent_step_valid,
    )
    bound = boundary_loss(plan, map_points, map_labels, map_scores, cfg, step_valid=steps)
    direction = direction_loss(plan, map_points, map_labels, map_scores, cfg, step_valid=steps)
    return {
        "plan_l1": cfg.plan_l1_weight * plan_l1_loss(ego_offsets, batch),
        "plan_collision": cfg.collision_weight * col,
        "plan_boundary": cfg.boundary_weight * bound,
        "plan_direction": cfg.direction_weight * direction,
    }


# ----------------------------------------------------------------------------- helpers


def _check_plans(ego_offsets: torch.Tensor, batch: Batch) -> None:
    expect_shape(
        "ego_offsets", ego_offsets, (*batch.ego_fut_xy.shape[:1], 3, batch.ego_fut_xy.shape[1], 2)
    )
