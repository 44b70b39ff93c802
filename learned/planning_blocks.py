"""Small building blocks shared by the planning heads: MLPs, the position embedding and the FFN.

- `mlp`: Linear-ReLU-Linear, the regression / classification branches (VAD's `traj_branches`,
  `ego_fut_decoder`) and the ego-status embedding.
- `PositionEmbedding`: an MLP of a position normalised to the BEV grid, the query / key
  positional embedding of the attention layers (VAD embeds agent centres and map reference
  points with `pos_mlp`; the paper does not say, and attention alone would not tell a query
  where its agent or the ego currently is). Positions are detached, as for the masks.
- `EgoQueries`: the learnable ego query of each driving command (VAD: a learned ego query,
  `ego_his_encoder=None`), plus an MLP embedding of the 9-value ego status when switched on.
- `FeedForward`: mmcv's FFN sub-layer with the post-norm of VAD's decoder layers:
  LayerNorm(x + Dropout(Linear(Dropout(ReLU(Linear(x)))))), hidden width 2 C (VAD: 512 for
  C = 256).
"""

from __future__ import annotations

import torch
from torch import nn

from learned.bev_grid import BEVGridConfig, xy_to_normalised
from ppad_opt.types import EgoStatusIndex

__all__ = ["EgoQueries", "FeedForward", "PositionEmbedding", "mlp"]


def mlp(in_dims: int, hidden_dims: int, out_dims: int) -> nn.Sequential:
    """Linear(in, hidden) - ReLU - Linear(hidden, out)."""
    return nn.Sequential(
        nn.Linear(in_dims, hidden_dims), nn.ReLU(inplace=True), nn.Linear(hidden_dims, out_dims)
    )


class PositionEmbedding(nn.Module):
    """(..., 2) [m] planning-frame positions -> (..., C) embeddings, through an MLP of the
    grid-normalised (u, v) (`bev_grid.xy_to_normalised`; [0, 1] inside the grid)."""

    def __init__(self, embed_dims: int) -> None:
        super().__init__()
        self.mlp = mlp(2, embed_dims, embed_dims)

    def forward(self, xy: torch.Tensor, grid: BEVGridConfig) -> torch.Tensor:
        return self.mlp(xy_to_normalised(xy.detach(), grid))


class FeedForward(nn.Module):
    """Post-norm residual FFN (module docstring): (..., C) -> (..., C)."""

    def __init__(self, embed_dims: int, dropout: float) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            nn.Linear(embed_dims, 2 * embed_dims),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(2 * embed_dims, embed_dims),
            nn.Dropout(dropout),
        )
        self.norm = nn.LayerNorm(embed_dims)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x + self.layers(x))


class EgoQueries(nn.Module):
    """(B, modes, C) initial ego queries: one learnable query per command (`Command` order),
    plus MLP(ego status) (9 values, `EgoStatusIndex` order, SI units) when use_status."""

    def __init__(self, num_modes: int, embed_dims: int, use_status: bool) -> None:
        super().__init__()
        self.query = nn.Parameter(torch.randn(num_modes, embed_dims))
        self.status_embed = mlp(len(EgoStatusIndex), embed_dims, embed_dims) if use_status else None

    def forward(self, batch_size: int, ego_status: torch.Tensor | None) -> torch.Tensor:
        """ego_status: (B, 9), required when use_status (ValueError otherwise)."""
        ego = self.query[None].expand(batch_size, -1, -1)
        if self.status_embed is None:
            return ego
        if ego_status is None:
            raise ValueError("ego_status_in_planner is on but SceneTokens.ego_status is None")
        return ego + self.status_embed(ego_status)[:, None]
