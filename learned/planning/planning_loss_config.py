"""Configuration and scene inputs of the planning losses (`learned.planning.planning_losses`).

`PlanningLossConfig` holds the weights and the VAD thresholds; `LossScene` bundles the
perception the losses take, either predicted (scores thresholded) or the ground truth
(`gt_scene_for_losses`, scores 1).

Gradients: the ego plan always gets them. Mode confidences do unless
`detach_confidence` (the paper's "penalise more when the confidence is higher" needs them).
Agent and map positions do unless `detach_perception` (default False, as VAD, whose plan losses
do not detach them; `PlanMapBoundLoss(perception_detach=False)`). Selections (which agent or
point is nearest, thresholds, crossings) carry none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import torch

from ppad_opt.data.batch import Batch
from ppad_opt.types import DetectionClass, MapClass

__all__ = ["LossScene", "PlanningLossConfig", "gt_scene_for_losses"]


@dataclass(frozen=True)
class PlanningLossConfig:
    """Weights and thresholds of the planning losses (defaults: the paper / VAD configs).

    *_weight: multipliers of the returned terms (plan_l1 1.0; λ3 collision 1.0, λ4 boundary
    1.0, λ5 direction 0.5, eq. 6). use_ca_collision: PPAD's confidence-aware collision (False:
    VAD's best-mode collision, the ablation). detach_confidence / detach_perception: stop the
    gradient to the mode logits / to agent and map positions (see the module docstring).
    agent_score_thresh, vehicle_max_label (`DetectionClass` <= 4: car .. construction vehicle),
    collision_dist_thresh_m [m] (agents farther from the waypoint are ignored),
    x_dis_thresh_m / y_dis_thresh_m [m]: VAD `PlanCollisionLoss`. map_score_thresh,
    boundary_class, boundary_dist_thresh_m [m]: `PlanMapBoundLoss`. divider_class,
    direction_dist_thresh_m [m] (farther nearest lane point: no loss), static_motion_thresh_m
    [m] (first-to-last waypoint displacement below it: no loss): `PlanMapDirectionLoss`.
    """

    plan_l1_weight: float = 1.0
    collision_weight: float = 1.0
    boundary_weight: float = 1.0
    direction_weight: float = 0.5
    use_ca_collision: bool = True
    detach_confidence: bool = False
    detach_perception: bool = False
    agent_score_thresh: float = 0.5
    vehicle_max_label: int = int(DetectionClass.CONSTRUCTION_VEHICLE)
    collision_dist_thresh_m: float = 3.0
    x_dis_thresh_m: float = 1.5
    y_dis_thresh_m: float = 3.0
    map_score_thresh: float = 0.5
    boundary_class: int = int(MapClass.BOUNDARY)
    boundary_dist_thresh_m: float = 1.0
    divider_class: int = int(MapClass.DIVIDER)
    direction_dist_thresh_m: float = 2.0
    static_motion_thresh_m: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            bad = (
                (f.name.endswith("_weight") and not (math.isfinite(v) and v >= 0))
                or (f.name.endswith("_m") and not (math.isfinite(v) and v > 0))
                or (f.name.endswith("_score_thresh") and not 0.0 <= v <= 1.0)
                or (f.name.endswith("_class") and v not in set(MapClass))
                or (f.name == "vehicle_max_label" and v not in set(DetectionClass))
            )
            if bad:
                raise ValueError(f"PlanningLossConfig.{f.name}: invalid value {v!r}")


class LossScene(NamedTuple):
    """Perception as the planning losses take it (keyword names of `planning_loss`).

    agent_traj: (B, A, K, T, 2) [m] absolute future positions; agent_mode_logits: (B, A, K);
    agent_scores: (B, A) detection confidence in [0, 1]; agent_labels: (B, A) int64
    `DetectionClass` (-1 padding); map_points: (B, M, N, 2) [m]; map_labels: (B, M) int64
    `MapClass` (-1 padding); map_scores: (B, M) in [0, 1]; agent_step_valid: (B, A, K, T) bool
    or broadcastable, or None (every step exists).
    """

    agent_traj: torch.Tensor
    agent_mode_logits: torch.Tensor
    agent_scores: torch.Tensor
    agent_labels: torch.Tensor
    map_points: torch.Tensor
    map_labels: torch.Tensor
    map_scores: torch.Tensor
    agent_step_valid: torch.Tensor | None


def gt_scene_for_losses(batch: Batch) -> LossScene:
    """The ground truth as a one-mode `LossScene` (scores 1 for real slots, 0 for padding).

    agent_traj = `agent_fut_xy` as K = 1 (zero logits: confidence 1); agent_step_valid =
    `agent_fut_valid` (an agent is absent where its future is not annotated).
    """
    dtype = batch.agent_fut_xy.dtype
    return LossScene(
        agent_traj=batch.agent_fut_xy[:, :, None],
        agent_mode_logits=batch.agent_fut_xy.new_zeros((*batch.agent_fut_xy.shape[:2], 1)),
        agent_scores=batch.agent_valid.to(dtype),
        agent_labels=batch.agent_label,
        map_points=batch.map_points,
        map_labels=batch.map_label,
        map_scores=batch.map_valid.to(batch.map_points.dtype),
        agent_step_valid=batch.agent_fut_valid[:, :, None],
    )
