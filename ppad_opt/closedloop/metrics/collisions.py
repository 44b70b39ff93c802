"""no_ego_at_fault_collisions (NC): the ego's collisions, who was at fault, and the score.

Source: nuplan-devkit `planning/metrics/evaluation_metrics/common/no_ego_at_fault_collisions.py`
and `planning/simulation/observation/idm/utils.py` (`is_agent_behind`, `is_track_stopped`);
the score as NAVSIM computes it (`pdm_scorer.py`, `_calculate_no_at_fault_collision`).

- A collision: the ego box and an agent box (present at that step) overlap (separating-axis
  test, `ppad_opt.boxes.sat_overlap` > 0). Only the first step of each collision with an agent
  counts; later steps with the same agent are ignored (nuPlan `find_new_collisions`).
- Its kind, in this order: the ego is stopped (speed <= 0.05 m/s): STOPPED_EGO; the agent is
  stopped (|speed| <= 0.05 m/s, static objects always): STOPPED_TRACK; the agent's centre is
  behind the ego (angle between the ego heading and rear axle -> agent centre > 150 deg):
  ACTIVE_REAR; the ego's front edge touches the agent box: ACTIVE_FRONT; else ACTIVE_LATERAL.
- At fault: STOPPED_TRACK, ACTIVE_FRONT, and ACTIVE_LATERAL while the ego is not in a single
  lane (several lanes or outside the lanes, `ego_lanes`).
- Agent class from the nuScenes category: `human.pedestrian.*` pedestrian,
  `vehicle.bicycle` / `vehicle.motorcycle` cyclist, `movable_object.*` / `static_object.*`
  (and anything else, e.g. `animal`) object, other `vehicle.*` vehicle.
- NC = the minimum over at-fault collisions of 0 (vehicle, pedestrian, cyclist) or 0.5
  (object), 1 without one (NAVSIM). nuPlan instead multiplies per class
  max(0, 1 - n / (allowed + 1)) with 0 allowed for vehicles / VRUs and 1 for objects, so two
  object hits give 0 there and 0.5 here.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from shapely.geometry import LineString, Polygon

from ppad_opt.boxes import rect_corners, sat_overlap
from ppad_opt.closedloop.metrics.config import MetricsConfig
from ppad_opt.closedloop.tracks import AgentTracks, EgoTrack

__all__ = [
    "AGENT_CLASSES",
    "Collision",
    "CollisionType",
    "agent_class",
    "find_collisions",
    "no_at_fault_collisions",
    "relative_angle",
]

AGENT_CLASSES: tuple[str, ...] = ("vehicle", "pedestrian", "cyclist", "object")
_CYCLISTS = ("vehicle.bicycle", "vehicle.motorcycle")


class CollisionType(IntEnum):
    """nuPlan `CollisionType`."""

    STOPPED_EGO = 0
    STOPPED_TRACK = 1
    ACTIVE_FRONT = 2
    ACTIVE_REAR = 3
    ACTIVE_LATERAL = 4


@dataclass(frozen=True)
class Collision:
    """The first step of one ego collision with agent `agent` (index into AgentTracks)."""

    step: int
    agent: int
    agent_class: str
    kind: CollisionType
    at_fault: bool


def agent_class(category: str) -> str:
    """vehicle / pedestrian / cyclist / object of a nuScenes category (module docstring)."""
    if category.startswith("human.pedestrian"):
        return "pedestrian"
    if category.startswith(_CYCLISTS):
        return "cyclist"
    if category.startswith("vehicle."):
        return "vehicle"
    return "object"


def relative_angle(ego_xy: np.ndarray, ego_yaw: np.ndarray, agent_xy: np.ndarray) -> np.ndarray:
    """(...) angle [rad] in [0, pi] between the ego heading and the ego -> agent direction
    (nuPlan `get_agent_relative_angle`); ego_xy, agent_xy (..., 2) [m], ego_yaw (...)."""
    d = agent_xy - ego_xy
    norm = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9)
    cos = (np.cos(ego_yaw) * d[..., 0] + np.sin(ego_yaw) * d[..., 1]) / norm
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _half_diagonal(length: np.ndarray | float, width: np.ndarray | float) -> np.ndarray:
    return np.asarray(0.5 * np.hypot(length, width), dtype=np.float64)


def overlap_pairs(ego: EgoTrack, agents: AgentTracks) -> tuple[np.ndarray, np.ndarray]:
    """(agent (P,), step (P,)) of every present agent box overlapping the ego box, sorted by
    agent then step; boxes far apart (centres further than both half-diagonals) are skipped
    before the separating-axis test."""
    if len(agents) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    center = ego.center_xy
    reach = _half_diagonal(ego.length_m, ego.width_m) + _half_diagonal(
        agents.size_wlh_m[:, 1], agents.size_wlh_m[:, 0]
    )
    dist = np.hypot(*(agents.xy - center[None]).transpose(2, 0, 1))
    a_idx, k_idx = np.nonzero(agents.present & (dist <= reach[:, None]))
    if a_idx.size == 0:
        return a_idx, k_idx
    ego_c = rect_corners(center[k_idx], ego.length_m, ego.width_m, ego.yaw[k_idx])
    size = agents.size_wlh_m[a_idx]
    agent_c = rect_corners(
        agents.xy[a_idx, k_idx], size[:, 1], size[:, 0], agents.yaw[a_idx, k_idx]
    )
    hit = sat_overlap(ego_c, agent_c) > 0
    return a_idx[hit], k_idx[hit]


def _kind(ego: EgoTrack, agents: AgentTracks, a: int, k: int, cfg: MetricsConfig) -> CollisionType:
    if ego.speed_mps[k] <= cfg.stopped_speed_mps:
        return CollisionType.STOPPED_EGO
    if bool(agents.static[a]) or abs(float(agents.speed_mps[a, k])) <= cfg.stopped_speed_mps:
        return CollisionType.STOPPED_TRACK
    angle = relative_angle(ego.xy[k], ego.yaw[k], agents.xy[a, k])
    if angle > np.deg2rad(cfg.agent_behind_deg):
        return CollisionType.ACTIVE_REAR
    ego_c = rect_corners(ego.center_xy[k], ego.length_m, ego.width_m, ego.yaw[k])
    size = agents.size_wlh_m[a]
    agent_c = rect_corners(agents.xy[a, k], size[1], size[0], agents.yaw[a, k])
    if LineString(ego_c[:2]).intersects(Polygon(agent_c)):  # corners 0, 1: the front edge
        return CollisionType.ACTIVE_FRONT
    return CollisionType.ACTIVE_LATERAL


def find_collisions(
    ego: EgoTrack, agents: AgentTracks, in_single_lane: np.ndarray, cfg: MetricsConfig
) -> tuple[Collision, ...]:
    """Every ego collision (its first step per agent), classified (module docstring), in
    step then agent order; in_single_lane: (N,) bool from `ego_lanes`."""
    a_hit, k_hit = overlap_pairs(ego, agents)
    agents_hit, first = np.unique(a_hit, return_index=True)
    out = []
    for a, k in zip(agents_hit.tolist(), k_hit[first].tolist(), strict=True):
        kind = _kind(ego, agents, a, k, cfg)
        at_fault = kind in (CollisionType.STOPPED_TRACK, CollisionType.ACTIVE_FRONT) or (
            kind is CollisionType.ACTIVE_LATERAL and not bool(in_single_lane[k])
        )
        out.append(Collision(k, a, agent_class(agents.category[a]), kind, at_fault))
    return tuple(sorted(out, key=lambda c: (c.step, c.agent)))


def no_at_fault_collisions(collisions: tuple[Collision, ...], cfg: MetricsConfig) -> float:
    """NC in {0, 0.5, 1} (module docstring)."""
    score = 1.0
    for c in collisions:
        if c.at_fault:
            score = min(score, cfg.object_collision_score if c.agent_class == "object" else 0.0)
    return score
