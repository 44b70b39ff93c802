"""Config and output of the planning heads (iterative PPAD module and one-shot VAD-like head).

`PredictionPlanningConfig` holds the sizes and the ablation switches of the paper's Tables 4-6
(key-object attention on/off, the EA / Map / BEV interactions, 2 / 3 / 6 iterations);
`PredictionPlanningOutput` is what both heads return, so a model switches between them with
one config field. Frame: the planning frame (LiDAR_TOP: x right, y forward), metres, the ego
at the origin; T future steps of 0.5 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from ppad_opt.types import Command

__all__ = ["InteractionConfig", "PredictionPlanningConfig", "PredictionPlanningOutput"]


@dataclass(frozen=True)
class InteractionConfig:
    """The interactions of Table 5. agent_agent: self-attention among the agent-mode queries
    in each prediction process (the iterative module's; the one-shot head always has VAD's);
    ego_agent (EA): agents <- ego queries in the prediction process and ego <- agents
    (eq. 1-2) in the planning process; map: agents <- map and ego <- map (eq. 3); bev:
    agents <- BEV and ego <- BEV (eq. 4). A switched-off interaction is skipped: the query it
    would have updated is passed on unchanged."""

    agent_agent: bool = True
    ego_agent: bool = True
    map: bool = True
    bev: bool = True


@dataclass(frozen=True)
class PredictionPlanningConfig:
    """embed_dims: C (queries of `SceneTokens` must have it); num_heads: attention heads;
    num_agent_modes: K motion modes per agent (learnable mode embeddings); num_ego_modes: one
    ego query per driving command, in `Command` order (must be 3); num_steps: T future steps;
    num_iterations: N prediction-planning iterations, each predicting T / N waypoints (must
    divide T; the paper uses 6, and 3 / 2 in Table 6); key_object_attention: hierarchical
    key-object masks with the ranges key_object_ranges_m [m] (False: the single range inf,
    i.e. plain cross-attention with validity masks, Table 4); key_object_shared_layers: one
    attention layer for all the ranges of a key-object attention instead of one per range
    (the same parameter count as with key-object attention off); interactions: Table 5's
    switches; bev_points: deformable-attention sampling points per head into the BEV;
    dropout: attention-weight, deformable-output and FFN dropout; ego_status_in_planner: add
    an MLP embedding of `SceneTokens.ego_status` to the ego queries (off by default, as
    VAD's planner)."""

    embed_dims: int = 256
    num_heads: int = 8
    num_agent_modes: int = 6
    num_ego_modes: int = 3
    num_steps: int = 6
    num_iterations: int = 6
    key_object_attention: bool = True
    key_object_ranges_m: tuple[float, ...] = (math.inf, 15.0, 7.5)
    key_object_shared_layers: bool = False
    interactions: InteractionConfig = field(default_factory=InteractionConfig)
    bev_points: int = 4
    dropout: float = 0.1
    ego_status_in_planner: bool = False

    def __post_init__(self) -> None:
        for name in (
            "embed_dims",
            "num_heads",
            "num_agent_modes",
            "num_steps",
            "num_iterations",
            "bev_points",
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(
                    f"PredictionPlanningConfig.{name} must be an int >= 1, got {value!r}"
                )
        if self.embed_dims % self.num_heads:
            raise ValueError(
                f"PredictionPlanningConfig.embed_dims ({self.embed_dims}) must be divisible by "
                f"num_heads ({self.num_heads})"
            )
        if self.num_ego_modes != len(Command):
            raise ValueError(
                f"PredictionPlanningConfig.num_ego_modes must be {len(Command)} (one per Command), "
                f"got {self.num_ego_modes}"
            )
        if self.num_steps % self.num_iterations:
            raise ValueError(
                f"PredictionPlanningConfig.num_iterations ({self.num_iterations}) must divide "
                f"num_steps ({self.num_steps})"
            )
        ranges = self.key_object_ranges_m
        if not ranges or not all(float(r) > 0 for r in ranges):  # rejects NaN too
            raise ValueError(
                f"PredictionPlanningConfig.key_object_ranges_m must be ranges > 0 m (inf "
                f"allowed), got {ranges}"
            )
        if not isinstance(self.interactions, InteractionConfig):
            raise ValueError(
                "PredictionPlanningConfig.interactions must be an InteractionConfig, got "
                f"{type(self.interactions).__name__}"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(
                f"PredictionPlanningConfig.dropout must be in [0, 1), got {self.dropout}"
            )

    @property
    def steps_per_iteration(self) -> int:
        """T / N waypoints predicted by each iteration."""
        return self.num_steps // self.num_iterations

    @property
    def ranges_m(self) -> tuple[float, ...]:
        """The key-object ranges in use: key_object_ranges_m, or (inf,) when switched off."""
        if self.key_object_attention:
            return tuple(float(r) for r in self.key_object_ranges_m)
        return (math.inf,)


@dataclass(frozen=True, eq=False)
class PredictionPlanningOutput:
    """What a planning head returns. B batch, A agents, K agent modes, T steps; [m] in the
    planning frame. The 3 ego modes are in `Command` order (RIGHT, LEFT, STRAIGHT).

    agent_offsets: (B, A, K, T, 2) per-step displacements [m] of each agent mode.
    agent_trajectories: (B, A, K, T, 2) absolute positions [m]: agent_xy + cumsum of offsets.
    agent_mode_logits: (B, A, K) unnormalised mode scores (softmax over K for confidences).
    ego_offsets: (B, 3, T, 2) predicted per-step ego displacements [m] (w_E^t of eq. 7).
    ego_plans: (B, 3, T, 2) absolute ego positions [m]: cumsum of ego_offsets from the origin.
    ego_start_xy: (B, 3, T, 2) [m], detached: where step t starts, i.e. the position offset t
        is predicted from. Without an override: the model's own plan point t - 1 (the origin
        for t = 0), so ego_plans = ego_start_xy + ego_offsets. With `ego_start_override` (the
        noisy-trajectory branch, paper §3.4): override[:, t - 1] (the origin for t = 0) for
        every mode; the noisy-branch loss compares ego_offsets[:, :, t] with the GT offset of
        step t, and ego_start_xy + ego_offsets are the positions reached from the noisy starts.
        The iterative module reads the start of each iteration's first step, ego_start_xy[:, :,
        i * T / N], for its distance masks and BEV reference points.
    """

    agent_offsets: torch.Tensor
    agent_trajectories: torch.Tensor
    agent_mode_logits: torch.Tensor
    ego_offsets: torch.Tensor
    ego_plans: torch.Tensor
    ego_start_xy: torch.Tensor
