"""The Iterative Prediction-Planning Module of PPAD (paper §3.1-3.4), the paper's contribution.

Instead of predicting all T future waypoints in one go (VAD, `one_shot_planner`), the agents'
motion prediction and the ego's planning are interleaved N times (Fig. 2). Iteration i covers
the steps t = i * T / N ... (i + 1) * T / N - 1:

1. Prediction process (`prediction_process.PredictionLayer`): every agent-mode query reads the
   other agent modes, the latest ego queries, the map (key-object masks around its current
   predicted position) and the BEV (deformable attention there), then predicts its next T / N
   offsets; the agents' positions advance to p_A^{t + T/N}.
2. Planning process (`planning_process.PlanningLayer`, eq. 1-4): every ego command-mode query
   reads the updated agents of each mode (masks from p_E^t to p_A^{t + T/N}, MAX + MEAN over
   the modes), the map and the BEV at p_E^t, and predicts its next T / N offsets; an MLP
   updates the ego query, which the next Prediction process reads.

Agent-mode queries are agent query + learnable mode embedding (K per agent, §3.1); the ego has
one learnable query per command (`Command` order). Each iteration has its own weights (like
the layers of a transformer decoder); the position embedding is shared. Positions used for
masks and BEV reference points are detached; offsets stay differentiable for the losses. After
the last iteration an MLP scores the agent modes.

Noisy trajectory (§3.4): `forward(tokens, ego_start_override=noisy)` starts every iteration's
ego at the noisy GT position instead of the model's own plan; see `PredictionPlanningOutput`
for what is returned then.

Computation (the same function, arranged for fewer and larger tensor operations): the agent
modes are held mode-major, (B, K, A), so eq. 1's per-mode attention folds the modes into the
batch without copies; each new set of positions is normalised and embedded once
(`planning_blocks.Placement`), the agents' after their update serving this Planning process
and the next Prediction process; the key-object masks against the map of both processes come
from one distance matrix per iteration; each key-object attention runs its ranges as one
batched attention (`planning_blocks.summed_attention`); the BEV maps the Planning processes
sample (`few_query_deform_attn.sampling_maps`) are built once per forward.
"""

from __future__ import annotations

import torch
from torch import nn

from learned.planning.few_query_deform_attn import sampling_maps
from learned.planning.key_object_attention import key_object_masks
from learned.planning.planning_blocks import EgoQueries, PositionEmbedding, mlp
from learned.planning.planning_process import PlanningLayer
from learned.planning.prediction_planning_config import (
    InteractionConfig,
    PredictionPlanningConfig,
    PredictionPlanningOutput,
)
from learned.planning.prediction_process import PredictionLayer
from learned.planning.scene_tokens import SceneTokens

__all__ = [
    "InteractionConfig",
    "PredictionPlanning",
    "PredictionPlanningConfig",
    "PredictionPlanningOutput",
    "check_planner_inputs",
]


def check_planner_inputs(cfg: PredictionPlanningConfig, tokens: SceneTokens) -> None:
    """ValueError unless `tokens` fits `cfg` (channels; ego status when the planner reads it)."""
    if tokens.embed_dims != cfg.embed_dims:
        raise ValueError(
            f"SceneTokens have C={tokens.embed_dims}, the planner's embed_dims is {cfg.embed_dims}"
        )
    if cfg.ego_status_in_planner and tokens.ego_status is None:
        raise ValueError("ego_status_in_planner is on but SceneTokens.ego_status is None")


class PredictionPlanning(nn.Module):
    """The iterative prediction-planning module (module docstring)."""

    supports_ego_start_override = True

    def __init__(self, cfg: PredictionPlanningConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c, n = cfg.embed_dims, cfg.num_iterations
        self.pos_embed = PositionEmbedding(c)
        self.agent_mode_embed = nn.Parameter(torch.randn(cfg.num_agent_modes, c))
        self.ego_queries = EgoQueries(cfg.num_ego_modes, c, cfg.ego_status_in_planner)
        self.prediction = nn.ModuleList(PredictionLayer(cfg) for _ in range(n))
        self.planning = nn.ModuleList(PlanningLayer(cfg, update_query=i < n - 1) for i in range(n))
        self.mode_score = mlp(c, c, 1)

    def forward(
        self, tokens: SceneTokens, ego_start_override: torch.Tensor | None = None
    ) -> PredictionPlanningOutput:
        """Predict agent motions and plan the ego for every command (`PredictionPlanningOutput`).

        ego_start_override: optional (B, T, 2) [m] planning-frame ego positions (the noisy GT
        trajectory of §3.4). Iteration i then places every ego mode at override[:, i*T/N - 1]
        (the origin for i = 0) for its masks, its BEV reference point and its position
        embedding, instead of at its own cumulative plan; the agents are unaffected except
        through the ego queries. The override is detached.
        """
        cfg = self.cfg
        check_planner_inputs(cfg, tokens)
        b, a, c = tokens.agent_queries.shape
        k, e, s = cfg.num_agent_modes, cfg.num_ego_modes, cfg.steps_per_iteration
        override = _check_override(ego_start_override, b, cfg.num_steps, tokens.agent_xy)
        grid = tokens.grid
        map_pos = self.pos_embed(tokens.map_points.mean(dim=2), grid)  # (B, M, C) centroids
        # what the Planning processes sample from the BEV, the same in every iteration
        bev_maps = (
            sampling_maps(tokens.bev, [(grid.bev_h, grid.bev_w)]) if cfg.interactions.bev else None
        )

        # The agent modes are held mode-major, (B, K, A, ...), so A^k of eq. 1 is [:, k]; the
        # outputs are agent-major (B, A, K, ...) as `PredictionPlanningOutput` documents.
        # current positions; at the start every mode of an agent is at the agent (placed once)
        agents_at = self.pos_embed.place(tokens.agent_xy.detach()[:, None], grid).expand(b, k, a)
        queries = (tokens.agent_queries[:, None] + self.agent_mode_embed[:, None]).flatten(1, 2)
        mode_valid = tokens.agent_valid[:, None].expand(b, k, a).flatten(1, 2)  # (B, K * A)
        ego = self.ego_queries(b, tokens.ego_status)
        ego_xy = agents_at.xy.new_zeros(b, e, 2)  # the ego starts at the origin
        agent_steps: list[torch.Tensor] = []
        ego_steps: list[torch.Tensor] = []
        ego_starts: list[torch.Tensor] = []
        for i in range(cfg.num_iterations):
            t0 = i * s
            if override is not None and t0 > 0:
                ego_xy = override[:, None, t0 - 1].expand(b, e, 2)
            ego_at = self.pos_embed.place(ego_xy, grid)
            agent_map_masks = ego_map_masks = None
            if cfg.interactions.map:  # both processes' key-object masks on the map, at once
                modes = 1 if i == 0 else k  # at the start the modes share their agent's masks
                map_masks = key_object_masks(
                    torch.cat([agents_at.xy[:, :modes].flatten(1, 2), ego_xy], dim=1),
                    tokens.map_points,
                    cfg.ranges_m,
                    tokens.map_valid,
                )
                agent_map_masks, ego_map_masks = map_masks.split([modes * a, e], dim=2)
                if modes == 1:
                    r, m = map_masks.shape[1], map_masks.shape[3]
                    agent_map_masks = agent_map_masks[:, :, None].expand(b, r, k, a, m)
                    agent_map_masks = agent_map_masks.reshape(b, r, k * a, m)
            queries, a_off = self.prediction[i](
                queries,
                agents_at.flatten(1, 2),
                ego,
                ego_at,
                tokens,
                map_pos,
                agent_map_masks,
                mode_valid,
            )
            a_off = a_off.view(b, k, a, s, 2)
            # p_A^{t + T/N}, read by this Planning process and the next Prediction process
            agents_at = self.pos_embed.place(agents_at.xy + a_off.detach().sum(dim=3), grid)
            next_ego, e_off = self.planning[i](
                ego,
                ego_at,
                queries.view(b, k, a, c),
                agents_at,
                tokens,
                map_pos,
                ego_map_masks,
                bev_maps,
            )
            if override is not None:
                ego_starts.append(_override_starts(ego_xy, override, t0, s))
            agent_steps.append(a_off)
            ego_steps.append(e_off)
            ego_xy = ego_xy + e_off.detach().sum(dim=2)
            if next_ego is not None:
                ego = next_ego

        # (B, K, A, T, 2) -> (B, A, K, T, 2)
        agent_offsets = torch.cat(agent_steps, dim=3).transpose(1, 2).contiguous()
        ego_offsets = torch.cat(ego_steps, dim=2)  # (B, 3, T, 2)
        ego_plans = ego_offsets.cumsum(dim=2)
        if override is None:  # step t starts at the own plan point t - 1 (the origin for t = 0)
            own = ego_plans.detach()[:, :, :-1]
            ego_starts = [own.new_zeros(b, e, 1, 2), own]
        mode_logits = self.mode_score(queries).view(b, k, a).transpose(1, 2).contiguous()
        return PredictionPlanningOutput(
            agent_offsets=agent_offsets,
            agent_trajectories=tokens.agent_xy.detach()[:, :, None, None] + agent_offsets.cumsum(3),
            agent_mode_logits=mode_logits,
            ego_offsets=ego_offsets,
            ego_plans=ego_plans,
            ego_start_xy=torch.cat(ego_starts, dim=2),
        )


def _check_override(
    override: torch.Tensor | None, b: int, steps: int, like: torch.Tensor
) -> torch.Tensor | None:
    """The detached (B, T, 2) override in the dtype of the positions, or None."""
    if override is None:
        return None
    if override.shape != (b, steps, 2) or not override.is_floating_point():
        raise ValueError(
            f"ego_start_override must be a float tensor of shape ({b}, {steps}, 2), got "
            f"{override.dtype} {tuple(override.shape)}"
        )
    return override.detach().to(like.dtype)


def _override_starts(
    ego_xy: torch.Tensor, override: torch.Tensor, t0: int, steps: int
) -> torch.Tensor:
    """(B, 3, steps, 2) [m] start of each step of the iteration beginning at step t0 under an
    override, the ego at ego_xy (B, 3, 2): ego_xy, then override[:, t - 1]."""
    b, e, _ = ego_xy.shape
    prev = [override[:, None, t - 1].expand(b, e, 2) for t in range(t0 + 1, t0 + steps)]
    return torch.stack([ego_xy, *prev], dim=2)
