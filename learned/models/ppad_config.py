"""`PPADConfig`: the whole PPAD network, its losses and its ablation switches in one tree.

Mirrored by `configs/train/ppad_*.yaml` (under `model.ppad`). Sizes default to the paper's
(VAD-base: ResNet-50, 200 x 200 BEV, 300 agent and 100 map queries, C = 256, 6 layers); the
`tiny` YAML shrinks them for a CPU. The switches of the paper's Tables 4-6:

- `planner`: `iterative` (PPAD) or `one_shot` (VAD-like, Table 4 row 1);
- `prediction_planning.key_object_attention` (Table 4), `.num_iterations` 6 / 3 / 2
  (Table 6), `.interactions` EA / Map / BEV (Table 5);
- `planning_loss.use_ca_collision` (confidence-aware vs VAD's collision loss, Table 4);
- `noisy_trajectory.enabled` (Table 4);
- `perception`: `camera` (images -> BEV -> detection / map heads) or `oracle` (ground-truth
  agents and map as tokens, `learned/perception/oracle_scene.py`).

Loss weights (eq. 5 and 8): L = lambda_1 L_agent + lambda_2 L_map + zeta_1 (L_C + L_Plan)
+ zeta_2 (L_C^noisy + L_Plan^noisy) with lambda 1.0 / 1.0 and zeta 0.6 / 0.4; the weights
inside L_C (lambda_3..5 = 1.0 / 1.0 / 0.5) are in `planning_loss`. Zeta 0 trains perception
only (the first stage of the progressive schedule).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from learned.heads.detection_head import DetectionHeadConfig
from learned.heads.detection_loss import DetectionLossConfig
from learned.heads.map_head import MapHeadConfig
from learned.heads.map_loss import MapLossConfig
from learned.perception.camera_bev import CameraBEVConfig
from learned.perception.oracle_scene import OracleSceneConfig
from learned.planning.motion_loss import MotionLossConfig
from learned.planning.planning_losses import PlanningLossConfig
from learned.planning.prediction_planning_config import PredictionPlanningConfig

__all__ = ["LossWeights", "NoisyTrajectoryConfig", "PPADConfig"]


@dataclass(frozen=True)
class LossWeights:
    """agent / motion / map: lambda_1 of eq. 5 on the detection and on the motion terms (one
    lambda_1 in the paper; VAD's stage 2 lowers detection and map, not motion), lambda_2
    (map); plan / noisy: zeta_1 / zeta_2 of eq. 8 (the clean and the noisy planning branch)."""

    agent: float = 1.0
    motion: float = 1.0
    map: float = 1.0
    plan: float = 0.6
    noisy: float = 0.4

    def __post_init__(self) -> None:
        for name in ("agent", "motion", "map", "plan", "noisy"):
            if getattr(self, name) < 0:
                raise ValueError(f"LossWeights.{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class NoisyTrajectoryConfig:
    """The noisy-trajectory branch (paper §3.4, DN-DETR style), training only: the GT ego
    future positions plus N(0, noise_std_m^2) per coordinate [m] become the ego's start
    positions of each step; the branch is supervised with the GT offsets (the paper: "the
    original next step waypoint offset ... regardless of disturbance on its starting noisy
    positions") and the same constraint losses. Needs the iterative planner."""

    enabled: bool = True
    noise_std_m: float = 0.5

    def __post_init__(self) -> None:
        if self.noise_std_m < 0:
            raise ValueError(
                f"NoisyTrajectoryConfig.noise_std_m must be >= 0, got {self.noise_std_m}"
            )


@dataclass(frozen=True)
class PPADConfig:
    """perception: `camera` or `oracle` (module docstring); planner: `iterative` or
    `one_shot`; camera: backbone, FPN and BEV encoder (its `bev.grid` is the BEV of both
    perception modes); detection / map: the vectorised heads (camera mode); oracle: the GT
    encoders (oracle mode); prediction_planning: the planning module; *_loss: the loss
    terms; weights: eq. 5 / 8; noisy_trajectory: §3.4; plan_score_threshold: predicted
    agents below this detection score are left out of the planner's attention (VAD uses all
    queries: 0)."""

    perception: Literal["camera", "oracle"] = "camera"
    planner: Literal["iterative", "one_shot"] = "iterative"
    camera: CameraBEVConfig = field(default_factory=CameraBEVConfig)
    detection: DetectionHeadConfig = field(default_factory=DetectionHeadConfig)
    map: MapHeadConfig = field(default_factory=MapHeadConfig)
    oracle: OracleSceneConfig = field(default_factory=OracleSceneConfig)
    prediction_planning: PredictionPlanningConfig = field(default_factory=PredictionPlanningConfig)
    detection_loss: DetectionLossConfig = field(default_factory=DetectionLossConfig)
    map_loss: MapLossConfig = field(default_factory=MapLossConfig)
    motion_loss: MotionLossConfig = field(default_factory=MotionLossConfig)
    planning_loss: PlanningLossConfig = field(default_factory=PlanningLossConfig)
    weights: LossWeights = field(default_factory=LossWeights)
    noisy_trajectory: NoisyTrajectoryConfig = field(default_factory=NoisyTrajectoryConfig)
    plan_score_threshold: float = 0.0

    def __post_init__(self) -> None:
        c = self.prediction_planning.embed_dims
        widths = {"camera.bev.embed_dims": self.camera.bev.embed_dims}
        if self.perception == "camera":
            widths |= {
                "detection.embed_dims": self.detection.embed_dims,
                "map.embed_dims": self.map.embed_dims,
            }
        else:
            widths = {"oracle.embed_dims": self.oracle.embed_dims}
        for name, width in widths.items():
            if width != c:
                raise ValueError(
                    f"PPADConfig.{name} ({width}) must equal prediction_planning.embed_dims ({c})"
                )
        if self.noisy_trajectory.enabled and self.planner == "one_shot":
            raise ValueError(
                "PPADConfig.noisy_trajectory.enabled needs planner 'iterative' (the one-shot "
                "head has no per-step start positions)"
            )
        if not 0.0 <= self.plan_score_threshold < 1.0:
            raise ValueError(
                "PPADConfig.plan_score_threshold must be in [0, 1), got "
                f"{self.plan_score_threshold}"
            )
