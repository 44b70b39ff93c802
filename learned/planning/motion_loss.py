"""Motion-forecasting loss of the agents (part of PPAD's scene loss L_S, eq. 5; as VAD).

VAD (`projects/mmdet3d_plugin/VAD/VAD_head.py`, `VADHead.loss_single`,
`get_best_fut_preds`, `get_traj_cls_target`; config `loss_traj` L1 0.2, `loss_traj_cls`
Focal 0.2, alpha 0.25, gamma 2) supervises the K predicted modes of every detected agent that
the detection matching paired with a ground-truth agent (winner-takes-all):

- 'motion_traj': L1 [m] between the per-step offsets of the best mode and the GT offsets,
  over the valid GT steps. The best mode has the smallest final displacement (cumulated
  offsets vs the GT future relative to the agent's own centre). VAD reads the last step
  (0 for every mode if it is masked, hence mode 0); here it is each agent's last *valid* step.
- 'motion_cls': sigmoid focal loss on the mode logits, target = the best-mode index; every
  unmatched predicted agent gets the background class K (all modes negative).

Normalisation (VAD: `avg_factor=num_total_pos`, `traj_bg_cls_weight = 0`): both sums are
divided by the number of supervised matched agents (those with at least one valid future
step), floored at 1; so 'motion_traj' is summed over an agent's steps and both coordinates,
12 times a per-coordinate mean for a full future. A matched agent with no valid future step
is left out of both terms (VAD would give it target 0). The count is per process (VAD also
averages it across GPUs); multiply by the world size / all-reduce outside if needed.

Predictions are per-step **offsets** from each predicted agent's current centre, as VAD's
`traj_branches` output (and PPAD's step-by-step prediction), so the loss is independent of the
detection's position error. Planning frame (x right, y forward), metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch

from learned.heads.focal_loss import sigmoid_focal_loss
from learned.planning.planning_losses import offsets_from_positions
from ppad_opt.data.batch import Batch

__all__ = ["MotionLossConfig", "best_modes", "motion_loss"]


@dataclass(frozen=True)
class MotionLossConfig:
    """traj_weight / cls_weight: multipliers of 'motion_traj' / 'motion_cls' (VAD 0.2 each);
    alpha, gamma: focal-loss parameters of the mode classification (VAD 0.25, 2.0)."""

    traj_weight: float = 0.2
    cls_weight: float = 0.2
    alpha: float = 0.25
    gamma: float = 2.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"MotionLossConfig.{f.name} must be finite and >= 0, got {v}")
        if self.alpha > 1:
            raise ValueError(f"MotionLossConfig.alpha must be in [0, 1], got {self.alpha}")


def best_modes(
    pred_offsets: torch.Tensor, gt_rel_xy: torch.Tensor, gt_valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The mode with the smallest displacement at each agent's last valid step.

    pred_offsets: (P, K, T, 2) [m] per-step offsets; gt_rel_xy: (P, T, 2) [m] GT future
    positions relative to the agent's centre; gt_valid: (P, T) bool. Returns best (P,) int64
    (0 where there is no valid step) and has_future (P,) bool. No gradient.
    """
    with torch.no_grad():
        p, t = pred_offsets.shape[0], pred_offsets.shape[2]
        steps = torch.arange(t, device=gt_valid.device)
        last = torch.where(gt_valid, steps, -1).max(dim=-1).values  # (P,)
        has_future = last >= 0
        rows, at = torch.arange(p, device=last.device), last.clamp_min(0)
        end = pred_offsets.detach().cumsum(dim=2)[rows, :, at]  # (P, K, 2)
        gap = end - gt_rel_xy.to(end)[rows, at][:, None]
        best = (gap * gap).sum(dim=-1).argmin(dim=-1)
    return torch.where(has_future, best, 0), has_future


def motion_loss(
    agent_offsets: torch.Tensor,
    agent_mode_logits: torch.Tensor,
    batch_idx: torch.Tensor,
    pred_idx: torch.Tensor,
    gt_idx: torch.Tensor,
    batch: Batch,
    cfg: MotionLossConfig,
) -> dict[str, torch.Tensor]:
    """VAD's `loss_traj` and `loss_traj_cls`, weighted (see the module docstring).

    agent_offsets: (B, A, K, T, 2) [m] per-step offsets of the predicted agents' K modes from
    their current centres; agent_mode_logits: (B, A, K). The matching, flattened over the
    batch: batch_idx, pred_idx, gt_idx (P,) int64: predicted agent `pred_idx[i]` of sample
    `batch_idx[i]` is paired with GT agent slot `gt_idx[i]` of the Batch
    (`batch.agent_*[batch_idx, gt_idx]`, not an index into a compacted target list); one-to-one
    within a sample. GT: `agent_fut_xy - agent_center[..., :2]`, valid where
    `agent_fut_valid & agent_valid`; an offset counts when both of its endpoints are valid.
    Returns () tensors 'motion_traj' [m] and 'motion_cls', each times its weight.
    """
    if agent_offsets.ndim != 5 or agent_offsets.shape[-1] != 2 or 0 in agent_offsets.shape[2:4]:
        raise ValueError(
            f"agent_offsets: expected (B, A, K >= 1, T >= 1, 2), got {tuple(agent_offsets.shape)}"
        )
    b, a, k, t = agent_offsets.shape[:4]
    if agent_mode_logits.shape != (b, a, k):
        raise ValueError(
            f"agent_mode_logits: expected {(b, a, k)}, got {tuple(agent_mode_logits.shape)}"
        )
    if batch.agent_fut_xy.shape[0] != b or batch.agent_fut_xy.shape[2] != t:
        raise ValueError(
            f"batch: expected {b} samples of {t} future steps, agent_fut_xy is "
            f"{tuple(batch.agent_fut_xy.shape)}"
        )
    idx = (batch_idx, pred_idx, gt_idx)
    if any(i.ndim != 1 or i.shape != batch_idx.shape for i in idx):
        raise ValueError(
            "batch_idx, pred_idx, gt_idx must be 1-D of one length, got "
            f"{[tuple(i.shape) for i in idx]}"
        )
    device = agent_offsets.device
    bi, pi, gi = (i.to(device=device, dtype=torch.long) for i in idx)
    gt_xy = batch.agent_fut_xy.to(agent_offsets)[bi, gi]  # (P, T, 2)
    gt_rel = gt_xy - batch.agent_center.to(agent_offsets)[bi, gi, None, :2]
    gt_ok = (batch.agent_fut_valid.to(device) & batch.agent_valid.to(device)[..., None])[bi, gi]
    gt_off, off_ok = offsets_from_positions(gt_rel, gt_ok)

    pred = agent_offsets[bi, pi]  # (P, K, T, 2)
    best, has_future = best_modes(pred, gt_rel, gt_ok)
    num_pos = has_future.sum().clamp_min(1).to(agent_offsets.dtype)
    chosen = pred[torch.arange(pred.shape[0], device=device), best]  # (P, T, 2)
    err = torch.where(off_ok[..., None], (chosen - gt_off).abs(), 0.0)
    traj = err.sum() / num_pos

    targets = torch.full((b, a), k, dtype=torch.long, device=device)
    targets[bi, pi] = torch.where(has_future, best, k)
    weights = torch.ones((b, a), dtype=agent_mode_logits.dtype, device=device)
    weights[bi[~has_future], pi[~has_future]] = 0.0
    focal = sigmoid_focal_loss(agent_mode_logits, targets, alpha=cfg.alpha, gamma=cfg.gamma)
    cls = (focal * weights).sum() / num_pos.to(focal.dtype)
    return {"motion_traj": cfg.traj_weight * traj, "motion_cls": cfg.cls_weight * cls}
