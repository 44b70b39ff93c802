"""The Prediction process of one PPAD iteration (paper §3.2.1): agents predict their next move.

Every agent-mode query (A agents x K modes) is conditioned on the ego's latest plan and on its
surroundings, in the paper's order:

0. agents <- agents: self-attention among all A x K agent-mode queries (invalid agents
   masked as keys, a zero pad key where a sample has none), the agent-agent interaction of
   the paper's introduction and of VAD's motion decoder; without it an agent's prediction
   could not react to the other agents' latest moves (`InteractionConfig.agent_agent`);
1. agents <- ego: cross-attention to the ego queries updated by the previous Planning process
   ("the latest driving plan of the ego vehicle"); the EA interaction of Table 5;
2. agents <- map: hierarchical key-object attention (§3.3) to the map queries, distance masks
   around the agent mode's current predicted position (map elements do not move);
3. agents <- BEV: deformable attention into the BEV at that position (low-level geometry);
4. an FFN, then an MLP predicts the next T / N per-step offsets (x, y) [m].

Each attention is a post-norm residual sub-layer (x = LayerNorm(x + Dropout(attn(x))), VAD's
decoder layers). A switched-off interaction (`InteractionConfig`) is skipped. The
self-attention has one global range (plain attention with validity masks): §3.3 applies the
key-object ranges to the ego and map interactions, and VAD's motion decoder has none.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from learned.perception.deformable_attention import MSDeformAttn, MSDeformAttnConfig
from learned.planning.key_object_attention import KeyObjectAttention
from learned.planning.planning_blocks import (
    FeedForward,
    PackCache,
    Placement,
    cross_attention,
    mlp,
    summed_attention,
)
from learned.planning.prediction_planning_config import PredictionPlanningConfig
from learned.planning.scene_tokens import SceneTokens

__all__ = ["PredictionLayer"]


class PredictionLayer(nn.Module):
    """One Prediction process (module docstring); the weights of one iteration."""

    def __init__(self, cfg: PredictionPlanningConfig) -> None:
        super().__init__()
        c, heads, drop = cfg.embed_dims, cfg.num_heads, cfg.dropout
        inter = cfg.interactions
        self.steps = cfg.steps_per_iteration
        self.dropout = nn.Dropout(drop)
        self.self_attn: KeyObjectAttention | None = None
        self.ego_attn: nn.MultiheadAttention | None = None
        self.map_attn: KeyObjectAttention | None = None
        self.bev_attn: MSDeformAttn | None = None
        if inter.agent_agent:
            self.self_attn = KeyObjectAttention(c, heads, (math.inf,), drop)
            self.self_norm = nn.LayerNorm(c)
        if inter.ego_agent:
            self.ego_attn = cross_attention(c, heads, drop)
            self.ego_norm = nn.LayerNorm(c)
            self._ego_packed = PackCache()
        if inter.map:
            self.map_attn = KeyObjectAttention(
                c, heads, cfg.ranges_m, drop, cfg.key_object_shared_layers
            )
            self.map_norm = nn.LayerNorm(c)
        if inter.bev:
            self.bev_attn = MSDeformAttn(MSDeformAttnConfig(c, heads, 1, cfg.bev_points, drop))
            self.bev_norm = nn.LayerNorm(c)
        self.ffn = FeedForward(c, drop)
        self.offset_head = mlp(c, c, 2 * self.steps)

    def forward(
        self,
        queries: torch.Tensor,
        at: Placement,
        ego: torch.Tensor,
        ego_at: Placement,
        tokens: SceneTokens,
        map_pos: torch.Tensor,
        map_masks: torch.Tensor | None = None,
        agent_valid: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Update the agent-mode queries and predict their next offsets.

        queries: (B, L, C) agent-mode queries (L = A * K; any order, every step is per query);
        at: (B, L) `Placement` of their current predicted positions (mask centres, BEV
        reference points, position embeddings); ego: (B, 3, C) latest ego queries; ego_at:
        (B, 3) `Placement` of the ego's current positions (its embedding is read); tokens: the
        scene; map_pos: (B, M, C) map position embeddings; map_masks: optional (B, R, L, M)
        key-object masks of at.xy against the map (`KeyObjectAttention.range_masks`), computed
        here when None; agent_valid: (B, L) bool, which queries are real agents (the keys of
        the agent-agent self-attention; required when it is on).
        Returns the updated queries (B, L, C) and offsets (B, L, T / N, 2) [m] per step.
        """
        query_pos = at.embed
        if self.self_attn is not None:  # agents <- agents
            if agent_valid is None:
                raise ValueError("PredictionLayer with agent_agent on needs agent_valid (B, L)")
            y = self.self_attn(
                queries, queries, at.xy, at.xy, agent_valid, query_pos=query_pos, key_pos=query_pos
            )
            queries = self.self_norm(queries + self.dropout(y))
        if self.ego_attn is not None:  # agents <- ego: one cross-attention layer
            drop = self.ego_attn.dropout if self.training else 0.0
            layers = [self.ego_attn]
            y = summed_attention(
                layers,
                queries + query_pos,
                ego + ego_at.embed,
                ego,
                None,
                drop,
                self._ego_packed.get(layers),
            )
            queries = self.ego_norm(queries + self.dropout(y))
        if self.map_attn is not None:
            y = self.map_attn(
                queries,
                tokens.map_queries,
                at.xy,
                tokens.map_points,
                tokens.map_valid,
                query_pos=query_pos,
                key_pos=map_pos,
                masks=map_masks,
            )
            queries = self.map_norm(queries + self.dropout(y))
        if self.bev_attn is not None:
            grid = tokens.grid
            y = self.bev_attn(
                queries,
                tokens.bev,
                reference_points=at.uv,
                spatial_shapes=[(grid.bev_h, grid.bev_w)],
                query_pos=query_pos,
            )
            queries = self.bev_norm(y)  # MSDeformAttn adds the residual and dropout itself
        queries = self.ffn(queries)
        b, length, _ = queries.shape
        return queries, self.offset_head(queries).view(b, length, self.steps, 2)
