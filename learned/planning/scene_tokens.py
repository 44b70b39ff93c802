"""`SceneTokens`: what the perception heads hand to the prediction-planning module.

PPAD's Perception Transformer (paper §3.1) encodes the scene as N_A agent queries, N_M map
queries and the BEV feature map; the Iterative Prediction-Planning Module (§3.2) reads only
those, plus the agents' and map elements' positions, which it needs for the key-object
distance masks (§3.3) and the BEV reference points (eq. 4). This dataclass bundles them with
their shapes checked once, so both planning heads (`prediction_planning.PredictionPlanning`,
`one_shot_planner.OneShotPlanner`) take the same input.

Frame and units: the planning frame (LiDAR_TOP: x right, y forward), metres; the ego is at
the origin at the current time. Positions are treated as constants by the planners (they
are detached before use), so gradients reach the perception heads through the queries only.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from learned.perception.bev_grid import BEVGridConfig
from ppad_opt.types import EgoStatusIndex

__all__ = ["SceneTokens"]

_EGO_STATUS_DIMS = len(EgoStatusIndex)


@dataclass(frozen=True, eq=False)
class SceneTokens:
    """Inputs of the planning heads (module docstring). B batch, A agents, M map elements,
    P points per map element, C channels, H x W BEV cells.

    agent_queries: (B, A, C) float, detection-decoder agent queries.
    agent_xy: (B, A, 2) [m] current agent centres; the start of the agent trajectories and
        the agents' positions in the distance masks (detached inside the planners).
    agent_valid: (B, A) bool; False (padding, low score) keeps the agent out of every
        attention as a key.
    map_queries: (B, M, C) float, map-decoder instance queries.
    map_points: (B, M, P, 2) [m] polyline points; a map element's distance to a position is
        the minimum over its points.
    map_valid: (B, M) bool; False keeps the element out of every attention as a key.
    bev: (B, H * W, C) float BEV features, row-major (`bev_grid` module docstring).
    grid: the BEV grid geometry (H = grid.bev_h, W = grid.bev_w).
    ego_status: optional (B, 9) ego status in `EgoStatusIndex` order (SI units), read only
        when a planner has `ego_status_in_planner` on.
    """

    agent_queries: torch.Tensor
    agent_xy: torch.Tensor
    agent_valid: torch.Tensor
    map_queries: torch.Tensor
    map_points: torch.Tensor
    map_valid: torch.Tensor
    bev: torch.Tensor
    grid: BEVGridConfig
    ego_status: torch.Tensor | None = None

    def __post_init__(self) -> None:
        aq = self.agent_queries
        _check(aq.ndim == 3 and aq.shape[1] >= 1, "agent_queries", "(B, A >= 1, C)", aq)
        b, a, c = aq.shape
        _check(aq.is_floating_point(), "agent_queries", "a float tensor", aq)
        _check(self.agent_xy.shape == (b, a, 2), "agent_xy", f"({b}, {a}, 2)", self.agent_xy)
        _check(self.agent_xy.is_floating_point(), "agent_xy", "a float tensor", self.agent_xy)
        _check_bool(self.agent_valid, "agent_valid", (b, a))
        mq = self.map_queries
        _check(
            mq.ndim == 3 and mq.shape[0] == b and mq.shape[1] >= 1 and mq.shape[2] == c,
            "map_queries",
            f"({b}, M >= 1, {c})",
            mq,
        )
        _check(mq.is_floating_point(), "map_queries", "a float tensor", mq)
        m = mq.shape[1]
        mp = self.map_points
        _check(
            mp.ndim == 4 and mp.shape[:2] == (b, m) and mp.shape[2] >= 1 and mp.shape[3] == 2,
            "map_points",
            f"({b}, {m}, P >= 1, 2)",
            mp,
        )
        _check(mp.is_floating_point(), "map_points", "a float tensor", mp)
        _check_bool(self.map_valid, "map_valid", (b, m))
        if not isinstance(self.grid, BEVGridConfig):
            raise ValueError(f"SceneTokens.grid must be a BEVGridConfig, got {type(self.grid)}")
        cells = self.grid.num_cells
        _check(self.bev.shape == (b, cells, c), "bev", f"({b}, H * W = {cells}, {c})", self.bev)
        _check(self.bev.is_floating_point(), "bev", "a float tensor", self.bev)
        if self.ego_status is not None:
            es = self.ego_status
            _check(es.shape == (b, _EGO_STATUS_DIMS), "ego_status", f"({b}, 9)", es)
            _check(es.is_floating_point(), "ego_status", "a float tensor", es)

    @property
    def batch_size(self) -> int:
        return int(self.agent_queries.shape[0])

    @property
    def embed_dims(self) -> int:
        return int(self.agent_queries.shape[2])


def _check(ok: bool, name: str, expected: str, tensor: torch.Tensor) -> None:
    if not ok:
        raise ValueError(
            f"SceneTokens.{name} must be {expected}, got {tensor.dtype} {tuple(tensor.shape)}"
        )


def _check_bool(tensor: torch.Tensor, name: str, shape: tuple[int, int]) -> None:
    _check(
        tensor.dtype == torch.bool and tensor.shape == shape, name, f"bool of shape {shape}", tensor
    )
