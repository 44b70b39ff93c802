"""time_to_collision_within_bound (TTC): the projected time to collision stays above 0.95 s.

Source: nuplan-devkit
`planning/metrics/evaluation_metrics/common/time_to_collision_within_bound.py`.
Per step, the ego box and the boxes of the agents it may run into are moved at constant
velocity (speed along the current heading) to t = 0.1, 0.2, ... s, `np.arange(0.1, 3.0, 0.1)`
(up to 2.9 s); the TTC is the first t at which the ego box overlaps one of them, inf if none.

- Agents considered: present, not collided with the ego at or before this step (nuPlan drops a
  track from the step of its first collision on), and either ahead (ego heading to agent
  centre within 30 deg, from the rear axle) or, while the ego is not in a single lane or its
  rear axle is in a junction, not behind (beyond 150 deg).
- No TTC (inf) while the ego speed is <= 5e-3 m/s or no agent is considered.
- TTC = 0 at the step of an at-fault collision.
- TTC within bound = 1 if every step's TTC > 0.95 s, else 0.

nuPlan first keeps only agents whose swept box over the horizon overlaps the ego's swept box;
that cannot change the result and is replaced here by a bound that cannot either: agents whose
centres, moving at constant velocity, never come within both half-diagonals of the ego's are
skipped.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.boxes import rect_corners, sat_overlap
from ppad_opt.closedloop.metrics.collisions import Collision, relative_angle
from ppad_opt.closedloop.metrics.config import MetricsConfig
from ppad_opt.closedloop.tracks import AgentTracks, EgoTrack

__all__ = ["time_to_collision"]


def _considered(
    ego: EgoTrack,
    agents: AgentTracks,
    collisions: tuple[Collision, ...],
    loose: np.ndarray,
    cfg: MetricsConfig,
) -> np.ndarray:
    """(A, N) bool: the agents TTC looks at per step (module docstring)."""
    n = len(ego)
    collided_from = np.full(len(agents), n)
    for c in collisions:
        collided_from[c.agent] = min(collided_from[c.agent], c.step)
    steps = np.arange(n)
    angle = relative_angle(ego.xy[None], ego.yaw[None], agents.xy)  # (A, N)
    ahead = angle < np.deg2rad(cfg.agent_ahead_deg)
    not_behind = angle <= np.deg2rad(cfg.agent_behind_deg)
    mask = agents.present & (steps[None] < collided_from[:, None])
    return mask & (ahead | (loose[None] & not_behind))


def _closest_approach(rel: np.ndarray, rel_v: np.ndarray, horizon_s: float) -> np.ndarray:
    """(...) smallest centre distance [m] over [0, horizon_s] of two points moving at constant
    velocity, from their offset rel (..., 2) [m] and relative velocity rel_v (..., 2) [m/s]."""
    speed2 = (rel_v**2).sum(-1)
    t = np.clip(-(rel * rel_v).sum(-1) / np.maximum(speed2, 1e-12), 0.0, horizon_s)
    gap = rel + rel_v * t[..., None]
    return np.asarray(np.hypot(gap[..., 0], gap[..., 1]))


def _first_overlap(
    ego: EgoTrack,
    ego_v: np.ndarray,
    agents: AgentTracks,
    a_idx: np.ndarray,
    k_idx: np.ndarray,
    times: np.ndarray,
) -> np.ndarray:
    """(P,) first time [s] of `times` (J,) at which agent a_idx[p] moved from step k_idx[p]
    overlaps the ego moved at ego_v (N, 2) [m/s], inf if never."""
    shape = (a_idx.size, times.size)
    ego_c = ego.center_xy[k_idx, None] + ego_v[k_idx, None] * times[None, :, None]
    agent_c = (
        agents.xy[a_idx, k_idx, None]
        + agents.velocity_mps[a_idx, k_idx, None] * times[None, :, None]
    )
    ego_yaw = np.broadcast_to(ego.yaw[k_idx, None], shape)
    size = agents.size_wlh_m[a_idx]
    length, width = np.broadcast_to(size[:, 1:2], shape), np.broadcast_to(size[:, 0:1], shape)
    agent_yaw = np.broadcast_to(agents.yaw[a_idx, k_idx, None], shape)
    hit = (
        sat_overlap(
            rect_corners(ego_c, ego.length_m, ego.width_m, ego_yaw),
            rect_corners(agent_c, length, width, agent_yaw),
        )
        > 0
    )
    return np.where(hit.any(axis=1), times[np.argmax(hit, axis=1)], np.inf)


def time_to_collision(
    ego: EgoTrack,
    agents: AgentTracks,
    collisions: tuple[Collision, ...],
    in_single_lane: np.ndarray,
    rear_axle_in_junction: np.ndarray,
    cfg: MetricsConfig,
) -> tuple[float, np.ndarray]:
    """(TTC within bound in {0, 1}, (N,) TTC [s] per step, inf where none) (module docstring).

    in_single_lane, rear_axle_in_junction: (N,) bool per step (`ego_lanes`, `RoadIndex`).
    """
    ttc = np.full(len(ego), np.inf)
    times = np.arange(cfg.ttc_step_s, cfg.ttc_horizon_s, cfg.ttc_step_s)  # nuPlan's grid
    if len(agents) and times.size:
        loose = ~in_single_lane | rear_axle_in_junction
        moving = ego.speed_mps > cfg.ttc_stopped_speed_mps
        mask = _considered(ego, agents, collisions, loose, cfg) & moving[None]
        heading = np.stack([np.cos(ego.yaw), np.sin(ego.yaw)], -1)
        ego_v = ego.speed_mps[:, None] * heading  # (N, 2) the box centre's, along the heading
        size = agents.size_wlh_m
        radius = 0.5 * np.hypot(ego.length_m, ego.width_m) + 0.5 * np.hypot(size[:, 1], size[:, 0])
        rel, rel_v = agents.xy - ego.center_xy[None], agents.velocity_mps - ego_v[None]
        mask &= _closest_approach(rel, rel_v, times[-1]) <= radius[:, None]
        a_idx, k_idx = np.nonzero(mask)
        if a_idx.size:
            np.minimum.at(ttc, k_idx, _first_overlap(ego, ego_v, agents, a_idx, k_idx, times))
    for c in collisions:
        if c.at_fault:
            ttc[c.step] = 0.0
    return float(np.all(ttc > cfg.ttc_least_min_s)), ttc
