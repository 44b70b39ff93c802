"""The Planning process of one PPAD iteration (paper §3.2.2, eq. 1-4): the ego plans its move.

Each of the 3 ego command-mode queries E, at its current position p_E^t, reads:

- agents (eq. 1-2): for each agent mode k separately, E^k = KeyObjectAttention(E, A^k) with
  masks from p_E^t to the agents' predicted positions p_A^{t+1} (the Prediction process of
  the same iteration has just moved them); E' = LayerNorm(E + MAX_k E^k + MEAN_k E^k);
- the map (eq. 3): E'' = LayerNorm(E' + KeyObjectAttention(E', M)), masks from p_E^t to the
  map points (the nearest point of each element);
- the BEV (eq. 4): E''' = LayerNorm(DeformAttn(E'', p_E^t, B)) (residual inside);
- motion planning: h_E = [E', E'', E'''] (3 C); an MLP on h_E gives the next T / N waypoint
  offsets w_E (x, y) [m]; another MLP on h_E updates the ego query for the next iteration:
  E_next = LayerNorm(E''' + MLP(h_E)).

The residuals and LayerNorms are not in the equations; they are the usual post-norm
transformer sub-layer (VAD's decoder layers) that keeps E's identity (its command) through
the attentions. A switched-off interaction (`InteractionConfig`) is skipped and its slot in
h_E holds the query it would have updated (E' = E without EA, E'' = E' without Map, E''' = E''
without BEV). The last iteration builds no update MLP (nothing would read its output).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from learned.perception.deformable_attention import MSDeformAttn, MSDeformAttnConfig
from learned.planning.few_query_deform_attn import deform_attn_project_after
from learned.planning.key_object_attention import KeyObjectAttention
from learned.planning.planning_blocks import Placement, mlp
from learned.planning.prediction_planning_config import PredictionPlanningConfig
from learned.planning.scene_tokens import SceneTokens

__all__ = ["PlanningLayer"]


def _fold_modes(x: torch.Tensor, modes: int) -> torch.Tensor:
    """(B, ...) -> (B * K, ...): x repeated for each of the K agent modes (mode-minor)."""
    return x.repeat_interleave(modes, dim=0)


class PlanningLayer(nn.Module):
    """One Planning process (module docstring); update_query: build the ego-query update MLP
    (False for the last iteration)."""

    def __init__(self, cfg: PredictionPlanningConfig, update_query: bool = True) -> None:
        super().__init__()
        c, heads, drop = cfg.embed_dims, cfg.num_heads, cfg.dropout
        inter = cfg.interactions
        self.steps = cfg.steps_per_iteration
        self.dropout = nn.Dropout(drop)
        self.agent_attn: KeyObjectAttention | None = None
        self.map_attn: KeyObjectAttention | None = None
        self.bev_attn: MSDeformAttn | None = None
        self.update_head: nn.Module | None = None
        if inter.ego_agent:
            self.agent_attn = KeyObjectAttention(
                c, heads, cfg.ranges_m, drop, cfg.key_object_shared_layers
            )
            self.agent_norm = nn.LayerNorm(c)
        if inter.map:
            self.map_attn = KeyObjectAttention(
                c, heads, cfg.ranges_m, drop, cfg.key_object_shared_layers
            )
            self.map_norm = nn.LayerNorm(c)
        if inter.bev:
            self.bev_attn = MSDeformAttn(MSDeformAttnConfig(c, heads, 1, cfg.bev_points, drop))
            self.bev_norm = nn.LayerNorm(c)
        self.offset_head = mlp(3 * c, c, 2 * self.steps)
        if update_query:
            self.update_head = mlp(3 * c, c, c)
            self.update_norm = nn.LayerNorm(c)

    def forward(
        self,
        ego: torch.Tensor,
        ego_at: Placement,
        agents: torch.Tensor,
        agents_at: Placement,
        tokens: SceneTokens,
        map_pos: torch.Tensor,
        map_masks: torch.Tensor | None = None,
        bev_maps: Sequence[torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor | None, torch.Tensor]:
        """Plan the next waypoints of every ego mode.

        ego: (B, 3, C) ego queries; ego_at: (B, 3) `Placement` of p_E^t, the ego's positions at
        the start of this iteration; agents: (B, K, A, C) agent-mode queries after this
        iteration's Prediction process, mode-major (agents[:, k] is A^k of eq. 1); agents_at:
        (B, K, A) `Placement` of their predicted positions p_A^{t+1}; tokens: the scene;
        map_pos: (B, M, C); map_masks: optional (B, R, 3, M) key-object masks of ego_at.xy
        against the map (`KeyObjectAttention.range_masks`), computed here when None;
        bev_maps: `few_query_deform_attn.sampling_maps` of the BEV (the same in every
        iteration), built here when None.
        Returns the next ego queries (B, 3, C) (None without an update MLP) and the offsets
        (B, 3, T / N, 2) [m] per step.
        """
        b, e, c = ego.shape
        e1 = ego
        if self.agent_attn is not None:
            # eq. 1, E^k = KeyObjectAttention(E, A^k) for every mode k at once: the K modes
            # folded into the batch (row b * K + k), the ego repeated for each
            k = agents.shape[1]
            folded = agents_at.flatten(0, 1)  # (B * K, A)
            y = self.agent_attn(
                _fold_modes(ego, k),
                agents.flatten(0, 1),  # (B * K, A, C)
                _fold_modes(ego_at.xy, k),
                folded.xy,
                _fold_modes(tokens.agent_valid, k),
                query_pos=_fold_modes(ego_at.embed, k),
                key_pos=folded.embed,
            ).view(b, k, e, c)
            e1 = self.agent_norm(ego + self.dropout(y.amax(dim=1) + y.mean(dim=1)))  # eq. 2
        e2 = e1
        if self.map_attn is not None:
            y = self.map_attn(
                e1,
                tokens.map_queries,
                ego_at.xy,
                tokens.map_points,
                tokens.map_valid,
                query_pos=ego_at.embed,
                key_pos=map_pos,
                masks=map_masks,
            )
            e2 = self.map_norm(e1 + self.dropout(y))  # eq. 3
        e3 = e2
        if self.bev_attn is not None:
            grid = tokens.grid
            shapes = [(grid.bev_h, grid.bev_w)]
            y = deform_attn_project_after(  # 3 queries: project the 48 samples, not the BEV
                self.bev_attn, e2, tokens.bev, ego_at.uv, shapes, ego_at.embed, bev_maps
            )
            e3 = self.bev_norm(y)  # eq. 4 (MSDeformAttn adds the residual itself)
        h = torch.cat([e1, e2, e3], dim=-1)
        offsets = self.offset_head(h).view(b, e, self.steps, 2)
        if self.update_head is None:
            return None, offsets
        return self.update_norm(e3 + self.update_head(h)), offsets
