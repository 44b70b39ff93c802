"""`PPAD`: the end-to-end network (paper Fig. 2) behind the trainer's `PlanningModel` interface.

camera perception: images of the temporal queue -> `CameraBEV` -> BEV -> detection and map heads ->
agent / map queries; oracle perception: `OracleScene` encodes the GT instead. Then the planning head
(`PredictionPlanning`, or `OneShotPlanner` for the VAD-like ablation) turns the `SceneTokens` into
agent forecasts and one ego plan per command. `PPAD.plan` returns the plans, `PPAD.predictions`
everything for export (boxes, scores, modes, map; `learned.models.predictions`).

Losses (`PPAD.loss`, eq. 5-8):
- L_agent = detection (camera) + motion (best-mode L1 and mode classification on the agents
  matched to the GT; in oracle mode the agents are the GT slots themselves), L_map = map
  (camera);
- L_C + L_Plan (`planning_losses.planning_loss`) on the planner's own scene: its forecasts
  with their mode confidences, the detection scores and classes and the predicted map
  (camera), or the GT boxes and map with the predicted forecasts (oracle);
- the noisy branch (training only): the planner run again with the GT ego positions plus
  noise as the start of each step, supervised with the same terms: L1 on its offsets, the
  constraint terms on the positions it reaches (noisy start + offset).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torch import nn

from learned.heads.detection_head import DetectionHead, DetectionOutput
from learned.heads.detection_loss import detection_loss, detection_targets
from learned.heads.map_head import MapHead, MapOutput
from learned.heads.map_loss import map_loss
from learned.models.model_api import LossOutput
from learned.models.ppad_config import PPADConfig
from learned.models.predictions import PPADPredictions, collect_predictions
from learned.perception.camera_bev import CameraBEV
from learned.perception.oracle_scene import OracleScene
from learned.planning.motion_loss import motion_loss
from learned.planning.one_shot_planner import OneShotPlanner
from learned.planning.planning_loss_config import LossScene
from learned.planning.planning_losses import planning_loss
from learned.planning.prediction_planning import PredictionPlanning, PredictionPlanningOutput
from learned.planning.scene_tokens import SceneTokens
from ppad_opt.data.batch import Batch
from ppad_opt.types import DetectionClass, MapClass

__all__ = ["PPAD", "PPADOutput"]


@dataclass(frozen=True)
class PPADOutput:
    """What one forward pass gives.

    detection / map: the perception heads' outputs (camera mode; None in oracle mode);
    tokens: the planner's inputs; plan: the planner's outputs (`PredictionPlanningOutput`:
    agent forecasts (B, A, K, T, 2) [m], mode logits, ego plans (B, 3, T, 2) [m] in `Command`
    order); noisy: the noisy-trajectory branch (training with it enabled; else None);
    noisy_start_xy: (B, T, 2) [m] the noisy GT positions it started from.
    """

    detection: DetectionOutput | None
    map: MapOutput | None
    tokens: SceneTokens
    plan: PredictionPlanningOutput
    noisy: PredictionPlanningOutput | None = None
    noisy_start_xy: torch.Tensor | None = None


class PPAD(nn.Module):
    """The PPAD network (module docstring); `cfg` is the whole `PPADConfig` (cfg.map.num_points
    is also the point count of the GT map elements the oracle reads)."""

    def __init__(self, cfg: PPADConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.grid = cfg.camera.bev.grid
        self.camera: CameraBEV | None = None
        self.detection: DetectionHead | None = None
        self.map_head: MapHead | None = None
        self.oracle: OracleScene | None = None
        if cfg.perception == "camera":
            self.camera = CameraBEV(cfg.camera)
            self.detection = DetectionHead(cfg.detection, self.grid)
            self.map_head = MapHead(cfg.map, self.grid)
        else:
            pp = cfg.prediction_planning
            reads_bev = cfg.planner == "iterative" and pp.interactions.bev
            self.oracle = OracleScene(cfg.oracle, self.grid, cfg.map.num_points, bev=reads_bev)
        planner = PredictionPlanning if cfg.planner == "iterative" else OneShotPlanner
        self.planner = planner(cfg.prediction_planning)

    # ------------------------------------------------------------------ interface flags

    @property
    def uses_images(self) -> bool:
        return self.cfg.perception == "camera"

    @property
    def ego_status_in_planner(self) -> bool:
        return self.cfg.prediction_planning.ego_status_in_planner

    @property
    def ego_status_in_bev(self) -> bool:
        return self.cfg.perception == "camera" and self.cfg.camera.bev.ego_status_in_bev

    def param_groups(self) -> Mapping[str, list[nn.Parameter]]:
        """`backbone` (the image ResNet, lr x backbone_lr_factor) and `default`."""
        backbone = list(self.camera.backbone.parameters()) if self.camera is not None else []
        ids = {id(p) for p in backbone}
        return {"backbone": backbone, "default": [p for p in self.parameters() if id(p) not in ids]}

    # ------------------------------------------------------------------ forward

    def scene_tokens(
        self, batch: Batch
    ) -> tuple[SceneTokens, DetectionOutput | None, MapOutput | None]:
        """The planner's inputs and the perception outputs (None in oracle mode)."""
        status = batch.ego_status if self.ego_status_in_planner else None
        if self.oracle is not None:
            return self.oracle(batch, status), None, None
        assert self.camera is not None and self.detection is not None and self.map_head is not None
        if batch.images is None:
            raise ValueError(
                "PPAD with perception 'camera' needs images: the batch has none (DataConfig "
                "perception 'oracle' or load_images false); set model.ppad.perception: oracle "
                "or load the images"
            )
        bev = self.camera(
            batch.images, batch.lidar2img, batch.queue_to_current, batch.queue_valid,
            batch.can_bus,
        ).bev  # fmt: skip
        det = self.detection(bev)
        vec = self.map_head(bev)
        agent_valid = det.scores.detach() >= self.cfg.plan_score_threshold
        tokens = SceneTokens(
            det.queries, det.centers_xy, agent_valid, vec.queries, vec.points_xy,
            torch.ones_like(agent_valid[:, :1]).expand(-1, vec.queries.shape[1]), bev,
            self.grid, status,
        )  # fmt: skip
        return tokens, det, vec

    def forward(self, batch: Batch) -> PPADOutput:
        tokens, det, vec = self.scene_tokens(batch)
        plan = self.planner(tokens)
        noisy = start = None
        if self.training and self.cfg.noisy_trajectory.enabled:
            start = self._noisy_start(batch, tokens.bev.dtype)
            noisy = self.planner(tokens, ego_start_override=start)
        return PPADOutput(det, vec, tokens, plan, noisy, start)

    def _noisy_start(self, batch: Batch, dtype: torch.dtype) -> torch.Tensor:
        """(B, T, 2) [m] GT future positions plus Gaussian noise; steps without GT hold the
        last valid position (the origin before the first)."""
        gt = batch.ego_fut_xy.to(dtype)
        valid = batch.ego_fut_valid
        held = torch.zeros_like(gt[:, 0])
        rows = []
        for t in range(gt.shape[1]):
            held = torch.where(valid[:, t, None], gt[:, t], held)
            rows.append(held)
        noise = torch.randn_like(gt) * self.cfg.noisy_trajectory.noise_std_m
        return torch.stack(rows, dim=1) + noise

    @torch.no_grad()
    def plan(self, batch: Batch) -> torch.Tensor:
        """(B, 3, T, 2) [m] ego plans in `Command` order (eval mode, no noisy branch)."""
        was = self.training
        self.eval()
        try:
            return self.forward(batch).plan.ego_plans
        finally:
            self.train(was)

    @torch.no_grad()
    def predictions(self, batch: Batch) -> PPADPredictions:
        """Ego plans, agents with boxes, scores and forecast modes, and map vectors of one
        eval-mode pass, on the CPU (`learned.models.predictions`: camera mode every detection and
        map query, oracle mode the batch's GT slots with the predicted modes)."""
        was = self.training
        self.eval()
        try:
            out = self.forward(batch)
            return collect_predictions(batch, out.plan, out.detection, out.map)
        finally:
            self.train(was)

    # ------------------------------------------------------------------ losses

    def loss(self, batch: Batch, out: PPADOutput) -> LossOutput:
        """Eq. 5-8 (module docstring); terms are logged as `loss/<name>`, weights applied."""
        cfg, w = self.cfg, self.cfg.weights
        terms: dict[str, torch.Tensor] = {}
        plan = out.plan
        if out.detection is not None and out.map is not None:
            det_terms, match = detection_loss(out.detection, batch, cfg.detection_loss)
            targets = detection_targets(batch, cfg.detection.num_classes)
            batch_idx = match.batch_index()
            pred_idx = torch.cat(match.pred_idx) if match.pred_idx else batch_idx
            gt_slot = [targets.agent_index[b][g] for b, g in enumerate(match.gt_idx)]
            gt_idx = torch.cat(gt_slot) if gt_slot else batch_idx
            map_terms, _ = map_loss(out.map, batch, cfg.map_loss, grid=self.grid)
            terms |= {k: w.agent * v for k, v in det_terms.items()}
            terms |= {k: w.map * v for k, v in map_terms.items()}
            scene = self._predicted_scene(out)
        else:
            batch_idx, gt_idx = batch.agent_valid.nonzero(as_tuple=True)
            pred_idx = gt_idx
            scene = self._gt_scene(batch, plan)
        mot = motion_loss(
            plan.agent_offsets, plan.agent_mode_logits, batch_idx, pred_idx, gt_idx, batch,
            cfg.motion_loss,
        )  # fmt: skip
        terms |= {k: w.motion * v for k, v in mot.items()}
        clean = planning_loss(
            plan.ego_offsets, **scene._asdict(), batch=batch, cfg=cfg.planning_loss
        )
        terms |= {k: w.plan * v for k, v in clean.items()}
        if out.noisy is not None:
            noisy_scene = (
                self._predicted_scene(out, out.noisy)
                if out.detection is not None
                else self._gt_scene(batch, out.noisy)
            )
            noisy = planning_loss(
                out.noisy.ego_offsets, **noisy_scene._asdict(), batch=batch, cfg=cfg.planning_loss,
                ego_start_xy=out.noisy.ego_start_xy,  # the positions reached from the noisy starts
            )  # fmt: skip
            terms |= {f"noisy_{k}": w.noisy * v for k, v in noisy.items()}
        total = torch.stack(list(terms.values())).sum()
        return LossOutput(total, terms)

    def _predicted_scene(
        self, out: PPADOutput, plan: PredictionPlanningOutput | None = None
    ) -> LossScene:
        """The constraint losses' scene from the model's own perception (VAD's choice)."""
        assert out.detection is not None and out.map is not None
        plan = plan if plan is not None else out.plan
        det, vec = out.detection, out.map
        return LossScene(
            plan.agent_trajectories, plan.agent_mode_logits, det.scores, det.labels,
            vec.points_xy, vec.labels, vec.scores, None,
        )  # fmt: skip

    def _gt_scene(self, batch: Batch, plan: PredictionPlanningOutput) -> LossScene:
        """Oracle mode: GT boxes and map (score 1 where valid) with the predicted forecasts."""
        dtype = plan.agent_trajectories.dtype
        labels = batch.agent_label.clamp(0, len(DetectionClass) - 1)
        map_labels = batch.map_label.clamp(0, len(MapClass) - 1)
        return LossScene(
            plan.agent_trajectories, plan.agent_mode_logits, batch.agent_valid.to(dtype), labels,
            batch.map_points.to(dtype), map_labels, batch.map_valid.to(dtype), None,
        )  # fmt: skip
