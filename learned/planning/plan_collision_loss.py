"""Collision terms of the planning constraint loss (PPAD eq. 6, L_CA-Col; VAD `PlanCollisionLoss`).

VAD keeps each agent's best-scoring mode (`vad_collision_loss`, the "CA-collision off" ablation);
PPAD's `ca_collision_loss` evaluates VAD's penalty with every agent mode k and multiplies it by that
mode's confidence softmax(mode logits)[k]. Per mode and ego step, among the usable agents (score >=
0.5, vehicle label <= 4, within 3 m) the nearest in |dx| gives relu(1.5 - |dx|) and, separately, the
nearest in |dy| gives relu(3.0 - |dy|), each times that agent's confidence. Reduction: mean over the
supervised (step, axis) pairs (VAD's (B, T, 2) tensor). Frames and gradients: see
`learned.planning.planning_losses`, `learned.planning.planning_loss_config`.
"""

from __future__ import annotations

import torch

from learned.planning.loss_tensors import FAR_M, expect_shape, masked_mean, safe_norm, step_mask
from learned.planning.planning_loss_config import PlanningLossConfig

__all__ = ["ca_collision_loss", "vad_collision_loss"]


def ca_collision_loss(
    ego_plan_xy: torch.Tensor,
    agent_traj: torch.Tensor,
    agent_mode_logits: torch.Tensor,
    agent_scores: torch.Tensor,
    agent_labels: torch.Tensor,
    cfg: PlanningLossConfig,
    *,
    step_valid: torch.Tensor | None = None,
    agent_step_valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """PPAD's confidence-aware collision loss (eq. 6, L_CA-Col) [m].

    ego_plan_xy: (B, T, 2) [m] absolute GT-command plan; agent_traj: (B, A, K, T, 2) [m]
    absolute; agent_mode_logits: (B, A, K) (confidence = softmax over K); agent_scores: (B, A)
    in [0, 1]; agent_labels: (B, A) `DetectionClass`; step_valid: (B, T) supervised ego steps
    (None: all); agent_step_valid: (B, A, K, T) or broadcastable (None: all). Returns () the
    mean over supervised (step, axis) of sum_k conf_k x VAD's penalty with every agent in mode k.
    """
    _check_agents(ego_plan_xy, agent_traj, agent_mode_logits, agent_scores, agent_labels)
    logits = agent_mode_logits.detach() if cfg.detach_confidence else agent_mode_logits
    conf = logits.softmax(dim=-1).to(ego_plan_xy.dtype)
    usable = _usable_agents(agent_traj, agent_scores, agent_labels, agent_step_valid, cfg)
    agents = (agent_traj.detach() if cfg.detach_perception else agent_traj).to(ego_plan_xy)
    terms = _collision_terms(ego_plan_xy, agents, conf, usable, cfg)
    return masked_mean(terms, step_mask(ego_plan_xy, step_valid)[..., None].expand_as(terms))


def vad_collision_loss(
    ego_plan_xy: torch.Tensor,
    agent_traj: torch.Tensor,
    agent_mode_logits: torch.Tensor,
    agent_scores: torch.Tensor,
    agent_labels: torch.Tensor,
    cfg: PlanningLossConfig,
    *,
    step_valid: torch.Tensor | None = None,
    agent_step_valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """VAD's `PlanCollisionLoss` [m]: each agent's best-scoring mode only, unweighted.

    Shapes and reduction as `ca_collision_loss`; the logits only pick argmax_k (no gradient):
    `ca_collision_loss` on that single mode (confidence 1).
    """
    _check_agents(ego_plan_xy, agent_traj, agent_mode_logits, agent_scores, agent_labels)
    b, a, k, t = agent_traj.shape[:4]
    if k > 1:
        best = agent_mode_logits.detach().argmax(dim=-1)[:, :, None, None]  # (B, A, 1, 1)
        agent_traj = agent_traj.gather(2, best[..., None].expand(b, a, 1, t, 2))
        if agent_step_valid is not None:
            agent_step_valid = agent_step_valid.expand(b, a, k, t).gather(
                2, best.expand(b, a, 1, t)
            )
    single = agent_mode_logits.new_zeros((b, a, min(k, 1)))  # one mode: confidence 1
    return ca_collision_loss(
        ego_plan_xy,
        agent_traj,
        single,
        agent_scores,
        agent_labels,
        cfg,
        step_valid=step_valid,
        agent_step_valid=agent_step_valid,
    )


# ----------------------------------------------------------------------------- helpers


def _collision_terms(
    ego: torch.Tensor,
    agents: torch.Tensor,
    weight: torch.Tensor,
    usable: torch.Tensor,
    cfg: PlanningLossConfig,
) -> torch.Tensor:
    """(B, T, 2) sum over modes of weight x VAD's x / y penalties of the nearest usable agent.

    ego: (B, T, 2); agents: (B, A, K, T, 2); weight: (B, A, K); usable: (B, A, K, T) bool.
    """
    if agents.shape[1] == 0 or agents.shape[2] == 0:
        return ego * 0.0
    rel = ego[:, None, None] - agents  # (B, A, K, T, 2)
    with torch.no_grad():
        near = usable & (safe_norm(rel) <= cfg.collision_dist_thresh_m)
    out = []
    for axis, thresh in ((0, cfg.x_dis_thresh_m), (1, cfg.y_dis_thresh_m)):
        gap = torch.where(near, rel[..., axis].abs(), FAR_M)  # (B, A, K, T)
        idx = gap.detach().argmin(dim=1, keepdim=True)  # nearest agent per (mode, step)
        w = weight[..., None].expand_as(gap).gather(1, idx)
        out.append((w * torch.relu(thresh - gap.gather(1, idx))).squeeze(1).sum(dim=1))
    return torch.stack(out, dim=-1)


def _usable_agents(
    agent_traj: torch.Tensor,
    scores: torch.Tensor,
    labels: torch.Tensor,
    step_valid: torch.Tensor | None,
    cfg: PlanningLossConfig,
) -> torch.Tensor:
    """(B, A, K, T) bool: confident vehicles at the steps where they exist."""
    ok = (scores.detach() >= cfg.agent_score_thresh) & (labels >= 0)
    ok = ok & (labels <= cfg.vehicle_max_label)
    usable = ok[:, :, None, None].expand(agent_traj.shape[:4])
    if step_valid is not None:
        usable = usable & step_valid.to(device=usable.device, dtype=torch.bool)
    return usable


def _check_agents(
    ego: torch.Tensor,
    traj: torch.Tensor,
    logits: torch.Tensor,
    scores: torch.Tensor,
    labels: torch.Tensor,
) -> None:
    expect_shape("ego_plan_xy", ego, (None, None, 2))
    expect_shape("agent_traj", traj, (ego.shape[0], None, None, ego.shape[1], 2))
    expect_shape("agent_mode_logits", logits, tuple(traj.shape[:3]))
    expect_shape("agent_scores", scores, tuple(traj.shape[:2]))
    expect_shape("agent_labels", labels, tuple(traj.shape[:2]))
