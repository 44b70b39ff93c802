"""`PPADPredictions`: everything one PPAD forward pass predicts, in physical units, for export.

`ppad plan --checkpoint` writes these into the PLANS file (`ppad_opt.plans.format`): the ego plans
of every command, the agents with their boxes, detection scores and forecast modes, and the
map vectors. They are gathered here from the network's raw outputs (`collect_predictions`)
so the network module stays about the network, and so both perception modes give the same
layout:

- camera perception: the agents are the detection head's queries and the map elements the
  map head's instances, all of them (valid everywhere; nothing filtered or sorted, so query
  i of a sample is slot i: filtering by score is the reader's choice);
- oracle perception: the agents and the map are the batch's GT slots (score 1 where valid,
  0 on padding), with the planner's predicted forecast modes.

All tensors are detached, on the CPU, float32 (labels int64, masks bool). Positions are
absolute in each sample's planning frame (LiDAR_TOP of its keyframe: x right, y forward) [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from learned.heads.detection_head import DetectionOutput
from learned.heads.map_head import MapOutput
from learned.planning.prediction_planning import PredictionPlanningOutput
from ppad_opt.data.batch import Batch

__all__ = ["AgentPredictions", "MapPredictions", "PPADPredictions", "collect_predictions"]


@dataclass(frozen=True)
class AgentPredictions:
    """B samples, A agent slots, K modes, T steps.

    center: (B, A, 3) [m] box centres; size_wlh: (B, A, 3) [m] width, length, height;
    yaw: (B, A) [rad] counter-clockwise from +x; velocity: (B, A, 2) [m/s]; label: (B, A)
    int64 `DetectionClass` (-1 on oracle padding); score: (B, A) detection confidence in
    [0, 1] (the highest class sigmoid; 1 for GT agents, 0 on padding); valid: (B, A) bool;
    modes_xy: (B, A, K, T, 2) [m] absolute forecast positions; mode_probs: (B, A, K) softmax
    of the planner's mode logits (sums to 1 over K).
    """

    center: torch.Tensor
    size_wlh: torch.Tensor
    yaw: torch.Tensor
    velocity: torch.Tensor
    label: torch.Tensor
    score: torch.Tensor
    valid: torch.Tensor
    modes_xy: torch.Tensor
    mode_probs: torch.Tensor


@dataclass(frozen=True)
class MapPredictions:
    """B samples, M map elements of P points.

    points: (B, M, P, 2) [m] ordered along each element; label: (B, M) int64 `MapClass` (-1 on
    oracle padding); score: (B, M) class confidence in [0, 1] (1 for GT elements, 0 on
    padding); valid: (B, M) bool.
    """

    points: torch.Tensor
    label: torch.Tensor
    score: torch.Tensor
    valid: torch.Tensor


@dataclass(frozen=True)
class PPADPredictions:
    """ego_plans: (B, 3, T, 2) [m] one plan per command in `Command` order; agents; map."""

    ego_plans: torch.Tensor
    agents: AgentPredictions
    map: MapPredictions


def _f32(x: torch.Tensor) -> torch.Tensor:
    return x.detach().to("cpu", torch.float32)


def _i64(x: torch.Tensor) -> torch.Tensor:
    return x.detach().to("cpu", torch.int64)


def _bool(x: torch.Tensor) -> torch.Tensor:
    return x.detach().to("cpu", torch.bool)


def collect_predictions(
    batch: Batch,
    plan: PredictionPlanningOutput,
    detection: DetectionOutput | None,
    map_out: MapOutput | None,
) -> PPADPredictions:
    """The export layout (module docstring) of one forward pass: `plan` from the planner,
    `detection` / `map_out` from the perception heads (both None in oracle mode, where the
    agents and the map are `batch`'s GT slots)."""
    modes = _f32(plan.agent_trajectories)
    probs = plan.agent_mode_logits.detach().float().softmax(dim=-1).cpu()
    if (detection is None) != (map_out is None):
        raise ValueError("collect_predictions: give both perception outputs or neither")
    if detection is None or map_out is None:
        valid = _bool(batch.agent_valid)
        agents = AgentPredictions(
            center=_f32(batch.agent_center), size_wlh=_f32(batch.agent_size_wlh),
            yaw=_f32(batch.agent_yaw), velocity=_f32(batch.agent_velocity),
            label=_i64(batch.agent_label), score=valid.float(), valid=valid,
            modes_xy=modes, mode_probs=probs,
        )  # fmt: skip
        map_valid = _bool(batch.map_valid)
        vectors = MapPredictions(
            points=_f32(batch.map_points), label=_i64(batch.map_label),
            score=map_valid.float(), valid=map_valid,
        )  # fmt: skip
    else:
        boxes = detection.decoded_boxes()
        scores = _f32(detection.scores)
        agents = AgentPredictions(
            center=_f32(boxes.center), size_wlh=_f32(boxes.size_wlh), yaw=_f32(boxes.yaw),
            velocity=_f32(boxes.velocity), label=_i64(detection.labels), score=scores,
            valid=torch.ones_like(scores, dtype=torch.bool), modes_xy=modes, mode_probs=probs,
        )  # fmt: skip
        map_scores = _f32(map_out.scores)
        vectors = MapPredictions(
            points=_f32(map_out.points_xy), label=_i64(map_out.labels), score=map_scores,
            valid=torch.ones_like(map_scores, dtype=torch.bool),
        )  # fmt: skip
    a, k = agents.valid.shape[1], probs.shape[-1]
    if modes.shape[1:3] != (a, k) or probs.shape[1] != a:
        raise ValueError(
            f"collect_predictions: forecasts (B, A, K, T, 2) = {tuple(modes.shape)} and mode "
            f"logits {tuple(probs.shape)} do not match the {a} agent slots"
        )
    return PPADPredictions(_f32(plan.ego_plans), agents, vectors)
