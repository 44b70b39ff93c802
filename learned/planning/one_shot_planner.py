"""`OneShotPlanner`: the VAD-like one-shot motion and planning head (PPAD Table 4, row 1).

VAD (Jiang et al. 2023, `VAD_head.py`) predicts all T waypoints at once; PPAD's ablation
compares it with the iterative module (`prediction_planning.PredictionPlanning`). This head
takes the same `SceneTokens` and `PredictionPlanningConfig` and returns the same
`PredictionPlanningOutput`, so a model switches between the two with one config field.

Motion (VAD's `motion_decoder` + `motion_map_decoder`, one layer each):
- agent-mode queries (agent query + learnable mode embedding, A x K of them) self-attend
  (invalid agents masked as keys), then an FFN;
- they cross-attend to the map queries (masks around the agents' current centres; with
  `key_object_attention` off, i.e. Table 4 row 1, that is validity only), then an FFN;
- MLPs on [self-attention output, map output] (2 C) give all T offsets and the mode logits.

Planning (VAD's `ego_agent_decoder` + `ego_map_decoder`):
- agent features for the ego: VAD's `agent_fus_mlp` on the K modes' [self, map] features
  concatenated (K * 2 C -> C);
- the 3 ego command queries (VAD has one ego query decoded to 3 x T x 2; one query per command
  here, as in the iterative module) cross-attend to those agent features, then to the map,
  each followed by an FFN, with masks around the ego origin and the agents' current centres;
- an MLP on [ego-agent output, ego-map output] (2 C) gives all T offsets of each command.

Config fields used: embed_dims, num_heads, num_agent_modes, num_ego_modes, num_steps,
dropout, ego_status_in_planner, key_object_attention / key_object_ranges_m /
key_object_shared_layers, and the
interactions ego_agent (ego <- agents) and map (agents <- map, ego <- map); num_iterations,
bev_points, interactions.bev (VAD's planner reads no BEV) and interactions.agent_agent (the
agent self-attention of VAD's motion decoder is always on) are ignored. The head has no
per-step ego positions, so `ego_start_override` (the noisy-trajectory branch, §3.4, which
needs the iterative module) is rejected with a ValueError; `supports_ego_start_override` says
so to callers.
"""

from __future__ import annotations

import torch
from torch import nn

from learned.planning.key_object_attention import KeyObjectAttention
from learned.planning.planning_blocks import EgoQueries, FeedForward, PositionEmbedding, mlp
from learned.planning.prediction_planning import check_planner_inputs
from learned.planning.prediction_planning_config import (
    PredictionPlanningConfig,
    PredictionPlanningOutput,
)
from learned.planning.scene_tokens import SceneTokens

__all__ = ["OneShotPlanner"]


class _CrossLayer(nn.Module):
    """Post-norm decoder layer: x = LN(x + Dropout(KeyObjectAttention(x, keys))), then FFN."""

    def __init__(self, cfg: PredictionPlanningConfig, ranges_m: tuple[float, ...]) -> None:
        super().__init__()
        c = cfg.embed_dims
        self.attn = KeyObjectAttention(
            c, cfg.num_heads, ranges_m, cfg.dropout, cfg.key_object_shared_layers
        )
        self.dropout = nn.Dropout(cfg.dropout)
        self.norm = nn.LayerNorm(c)
        self.ffn = FeedForward(c, cfg.dropout)

    def forward(
        self,
        x: torch.Tensor,
        keys: torch.Tensor,
        x_xy: torch.Tensor,
        key_xy: torch.Tensor,
        key_valid: torch.Tensor,
        x_pos: torch.Tensor,
        key_pos: torch.Tensor,
    ) -> torch.Tensor:
        y = self.attn(x, keys, x_xy, key_xy, key_valid, query_pos=x_pos, key_pos=key_pos)
        return self.ffn(self.norm(x + self.dropout(y)))


class OneShotPlanner(nn.Module):
    """The one-shot VAD-like head (module docstring)."""

    supports_ego_start_override = False

    def __init__(self, cfg: PredictionPlanningConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c, k, t = cfg.embed_dims, cfg.num_agent_modes, cfg.num_steps
        inter = cfg.interactions
        self.pos_embed = PositionEmbedding(c)
        self.agent_mode_embed = nn.Parameter(torch.randn(k, c))
        self.agent_self = _CrossLayer(cfg, (float("inf"),))
        self.agent_map = _CrossLayer(cfg, cfg.ranges_m) if inter.map else None
        self.traj_head = mlp(2 * c, c, 2 * t)
        self.mode_score = mlp(2 * c, c, 1)
        self.ego_queries = EgoQueries(cfg.num_ego_modes, c, cfg.ego_status_in_planner)
        self.agent_fuse: nn.Module | None = None
        self.ego_agent: _CrossLayer | None = None
        if inter.ego_agent:
            self.agent_fuse = nn.Sequential(
                nn.Linear(k * 2 * c, c), nn.LayerNorm(c), nn.ReLU(inplace=True), nn.Linear(c, c)
            )
            self.ego_agent = _CrossLayer(cfg, cfg.ranges_m)
        self.ego_map = _CrossLayer(cfg, cfg.ranges_m) if inter.map else None
        self.plan_head = mlp(2 * c, c, 2 * t)

    def forward(
        self, tokens: SceneTokens, ego_start_override: torch.Tensor | None = None
    ) -> PredictionPlanningOutput:
        """All T steps at once (`PredictionPlanningOutput`); ego_start_override must be None."""
        if ego_start_override is not None:
            raise ValueError(
                "OneShotPlanner has no step-wise ego positions: ego_start_override (the "
                "noisy-trajectory branch, paper §3.4) needs the iterative PredictionPlanning"
            )
        cfg = self.cfg
        check_planner_inputs(cfg, tokens)
        b, a, c = tokens.agent_queries.shape
        k, e, t, grid = cfg.num_agent_modes, cfg.num_ego_modes, cfg.num_steps, tokens.grid
        agent_xy = tokens.agent_xy.detach()
        mode_xy = agent_xy[:, :, None].expand(b, a, k, 2).flatten(1, 2)  # (B, A * K, 2)
        mode_valid = tokens.agent_valid[:, :, None].expand(b, a, k).flatten(1, 2)
        mode_pos = self.pos_embed(mode_xy, grid)
        map_pos = self.pos_embed(tokens.map_points.mean(dim=2), grid)

        modes = (tokens.agent_queries[:, :, None] + self.agent_mode_embed).flatten(1, 2)
        modes = self.agent_self(modes, modes, mode_xy, mode_xy, mode_valid, mode_pos, mode_pos)
        modes_map = modes
        if self.agent_map is not None:
            modes_map = self.agent_map(
                modes,
                tokens.map_queries,
                mode_xy,
                tokens.map_points,
                tokens.map_valid,
                mode_pos,
                map_pos,
            )
        motion = torch.cat([modes, modes_map], dim=-1).view(b, a, k, 2 * c)
        agent_offsets = self.traj_head(motion).view(b, a, k, t, 2)

        ego = self.ego_queries(b, tokens.ego_status)
        ego_xy = agent_xy.new_zeros(b, e, 2)
        ego_pos = self.pos_embed(ego_xy, grid)
        ego_agent = ego
        if self.ego_agent is not None and self.agent_fuse is not None:
            agent_feats = self.agent_fuse(motion.flatten(2))  # (B, A, C)
            ego_agent = self.ego_agent(
                ego,
                agent_feats,
                ego_xy,
                agent_xy,
                tokens.agent_valid,
                ego_pos,
                self.pos_embed(agent_xy, grid),
            )
        ego_map = ego_agent
        if self.ego_map is not None:
            ego_map = self.ego_map(
                ego_agent,
                tokens.map_queries,
                ego_xy,
                tokens.map_points,
                tokens.map_valid,
                ego_pos,
                map_pos,
            )
        ego_offsets = self.plan_head(torch.cat([ego_agent, ego_map], dim=-1)).view(b, e, t, 2)
        ego_plans = ego_offsets.cumsum(dim=2)
        starts = torch.cat([ego_xy[:, :, None], ego_plans.detach()[:, :, :-1]], dim=2)
        return PredictionPlanningOutput(
            agent_offsets=agent_offsets,
            agent_trajectories=agent_xy[:, :, None, None] + agent_offsets.cumsum(dim=3),
            agent_mode_logits=self.mode_score(motion).squeeze(-1),
            ego_offsets=ego_offsets,
            ego_plans=ego_plans,
            ego_start_xy=starts,
        )
