"""Set-prediction loss of the detection head (VAD / BEVFormer `loss_single` per decoder layer).

Every decoder layer is matched to the ground truth on its own (mmdet `multi_apply` over the
layers) by `HungarianAssigner3D`: cost = match_cls_cost * FocalLossCost + match_bbox_cost *
L1 between box codes. Then, for that layer:
- classification: sigmoid focal loss over all queries, unmatched queries with the background
  label, summed and divided by max(number of GT boxes in the batch, 1) (VAD's
  `cls_avg_factor` with `bg_cls_weight = 0`; the all-reduce over processes of
  `sync_cls_avg_factor` is left out);
- regression: L1 between matched box codes (`learned.heads.detection_head.BoxIndex`; centres in
  metres, sizes in log metres, as BEVFormer's `normalize_bbox`) weighted by `code_weights`
  (VAD: 1 for every slot, 0.2 for velocity), summed and divided by the same count.
Both are multiplied by their loss weights (VAD: focal 2.0, L1 0.25), as mmdet losses apply
`loss_weight` inside, so the returned terms add up to the detection loss.

Two deliberate differences from BEVFormer: a box whose velocity the devkit does not have
keeps its other 8 slots (BEVFormer drops a target with a NaN slot from the L1 entirely; here
only its velocity slots get weight 0), and the matching cost is the code-weighted L1 over all
10 slots with the same velocity mask (`HungarianAssigner3D` uses the unweighted L1 of the
first 8 slots); with velocity weighted 0.2 the matchings rarely differ.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from learned.heads.detection_head import BOX_CODE_SIZE, BoxIndex, DetectionOutput, encode_boxes
from learned.heads.focal_loss import focal_cost, sigmoid_focal_loss
from learned.heads.matching import Match, match_batch
from ppad_opt.data.batch import Batch

__all__ = [
    "DetectionLossConfig",
    "DetectionTargets",
    "detection_cost",
    "detection_loss",
    "detection_targets",
]

VAD_CODE_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2)


@dataclass(frozen=True)
class DetectionLossConfig:
    """Loss weights (cls_weight, bbox_weight), matching-cost weights (match_cls_cost,
    match_bbox_cost), focal alpha / gamma (loss and cost) and per-slot code_weights
    (`BoxIndex` order). Defaults: VAD's e2e / stage-1 config."""

    cls_weight: float = 2.0
    bbox_weight: float = 0.25
    match_cls_cost: float = 2.0
    match_bbox_cost: float = 0.25
    alpha: float = 0.25
    gamma: float = 2.0
    code_weights: tuple[float, ...] = VAD_CODE_WEIGHTS

    def __post_init__(self) -> None:
        for name in ("cls_weight", "bbox_weight", "match_cls_cost", "match_bbox_cost", "gamma"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(
                    f"DetectionLossConfig.{name} must be >= 0, got {getattr(self, name)}"
                )
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"DetectionLossConfig.alpha must be in [0, 1], got {self.alpha}")
        if len(self.code_weights) != BOX_CODE_SIZE or min(self.code_weights) < 0.0:
            raise ValueError(
                f"DetectionLossConfig.code_weights must be {BOX_CODE_SIZE} weights >= 0, got "
                f"{self.code_weights}"
            )


@dataclass(frozen=True)
class DetectionTargets:
    """Per-sample detection targets (tuples of B tensors, G_b = valid agents of sample b).

    boxes: (G_b, 10) box code (`BoxIndex`; velocity 0 where unknown); labels: (G_b,) int64
    `DetectionClass`; velocity_valid: (G_b,) bool; agent_index: (G_b,) int64 the agent slot
    in the Batch (so a matched query can be linked to `agent_fut_xy` etc.).
    """

    boxes: tuple[torch.Tensor, ...]
    labels: tuple[torch.Tensor, ...]
    velocity_valid: tuple[torch.Tensor, ...]
    agent_index: tuple[torch.Tensor, ...]

    @property
    def num_targets(self) -> int:
        """Number of GT boxes in the batch."""
        return sum(int(t.shape[0]) for t in self.labels)

    def code_weights(self, weights: tuple[float, ...]) -> tuple[torch.Tensor, ...]:
        """Per-sample (G_b, 10) L1 weights: `weights` per slot, velocity slots 0 where the
        velocity is unknown."""
        out = []
        for boxes, vel_ok in zip(self.boxes, self.velocity_valid, strict=True):
            w = boxes.new_tensor(weights).expand(boxes.shape[0], -1).clone()
            w[:, BoxIndex.VX : BoxIndex.VY + 1] *= vel_ok[:, None].to(w.dtype)
            out.append(w)
        return tuple(out)


def detection_targets(batch: Batch, num_classes: int = 10) -> DetectionTargets:
    """`DetectionTargets` of the agents with agent_valid True and a label in 0..num_classes-1
    (padding, label -1, is never a target), in the Batch's agent order."""
    valid = batch.agent_valid & (batch.agent_label >= 0) & (batch.agent_label < num_classes)
    boxes, labels, vel_valid, index = [], [], [], []
    for b in range(batch.batch_size):
        idx = valid[b].nonzero().squeeze(1)
        vel_ok = batch.agent_velocity_valid[b, idx].bool()
        velocity = torch.where(vel_ok[:, None], batch.agent_velocity[b, idx], 0.0)
        boxes.append(
            encode_boxes(
                batch.agent_center[b, idx],
                batch.agent_size_wlh[b, idx],
                batch.agent_yaw[b, idx],
                velocity,
            )
        )
        labels.append(batch.agent_label[b, idx].long())
        vel_valid.append(vel_ok)
        index.append(idx)
    return DetectionTargets(tuple(boxes), tuple(labels), tuple(vel_valid), tuple(index))


def _weighted_l1(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Elementwise |pred - target| * weights, 0 where the weight is 0 (even for NaN)."""
    return torch.where(weights > 0, (pred - target).abs() * weights, 0.0)


def detection_cost(
    logits: torch.Tensor,
    boxes: torch.Tensor,
    labels: torch.Tensor,
    target_boxes: torch.Tensor,
    target_weights: torch.Tensor,
    cfg: DetectionLossConfig,
) -> torch.Tensor:
    """(Nq, G) matching cost of one sample: match_cls_cost * focal cost + match_bbox_cost *
    sum over slots of target_weights * |box code difference|.

    logits: (Nq, K); boxes: (Nq, 10); labels: (G,); target_boxes / target_weights: (G, 10).
    """
    cls = focal_cost(logits, labels, cfg.alpha, cfg.gamma)
    l1 = _weighted_l1(boxes[:, None], target_boxes[None], target_weights[None]).sum(-1)
    return cfg.match_cls_cost * cls + cfg.match_bbox_cost * l1


def detection_loss(
    out: DetectionOutput, batch: Batch, cfg: DetectionLossConfig | None = None
) -> tuple[dict[str, torch.Tensor], Match]:
    """Detection loss terms and the last layer's `Match` (module docstring).

    Terms (scalars, loss weights applied): 'det_cls', 'det_bbox' for the last layer and
    'det_cls_d{i}', 'det_bbox_d{i}' for the earlier layers i = 0..L-2. The Match's gt_idx
    index `detection_targets(batch)` (map them to Batch slots with its agent_index).
    """
    cfg = cfg or DetectionLossConfig()
    num_layers, b, num_queries, k = out.logits.shape
    if b != batch.batch_size:
        raise ValueError(f"detection_loss: output batch {b}, Batch has {batch.batch_size}")
    device, dtype = out.boxes.device, out.boxes.dtype
    t = detection_targets(batch, k)
    t = DetectionTargets(
        tuple(x.to(device, dtype) for x in t.boxes),
        tuple(x.to(device) for x in t.labels),
        tuple(x.to(device) for x in t.velocity_valid),
        tuple(x.to(device) for x in t.agent_index),
    )
    weights = t.code_weights(cfg.code_weights)
    norm = max(t.num_targets, 1)
    terms: dict[str, torch.Tensor] = {}
    match = Match((), ())
    for layer in range(num_layers):
        logits, boxes = out.logits[layer], out.boxes[layer]
        with torch.no_grad():
            costs = [
                detection_cost(logits[i], boxes[i], t.labels[i], t.boxes[i], weights[i], cfg)
                for i in range(b)
            ]
        match = match_batch(costs)
        cls_target = torch.full((b, num_queries), k, dtype=torch.int64, device=device)
        for i in range(b):
            cls_target[i, match.pred_idx[i]] = t.labels[i][match.gt_idx[i]]
        cls = sigmoid_focal_loss(logits, cls_target, cfg.alpha, cfg.gamma).sum() / norm
        l1 = _weighted_l1(
            match.gather_pred(boxes), match.gather_gt(t.boxes), match.gather_gt(weights)
        )
        suffix = "" if layer == num_layers - 1 else f"_d{layer}"
        terms[f"det_cls{suffix}"] = cfg.cls_weight * cls
        terms[f"det_bbox{suffix}"] = cfg.bbox_weight * l1.sum() / norm
    return terms, match
