"""Collisions of a plan with the producer's own predicted agents, per step.

The refine layer keeps plans clear of the agents the network predicts; this is the scorecard,
computed apart from the refiner's checks. At each step t the ego footprint (`box` detector
rule: `collision.ego_footprints`) is tested against the box of every forecast (agent, mode)
whose weight P(detection) x P(mode) is at least `MetricsConfig.predicted_min_prob` (the
refiner's `agent_score_threshold` rule; P(detection) = 1 when the plans carry no detection
score), at the same step: the forecast's (length, width), centred on the mode's position,
heading along the mode's path (segment from the previous position, the box's current yaw
before the first segment of `heading_min_step_m` or longer). A step collides when any of them
overlaps the footprint (SAT margin > 0). Forecasts with NaN positions are ignored.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.boxes import rect_corners, sat_overlap
from ppad_opt.metrics.collision import ego_footprints
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.plans.format import AgentForecasts

__all__ = ["mode_headings", "predicted_collisions"]


def mode_headings(start_xy: np.ndarray, start_yaw: np.ndarray, modes_xy: np.ndarray,
                  min_step_m: float) -> np.ndarray:  # fmt: skip
    """(A, M, T) heading [rad] of each forecast step: modes_xy (A, M, T, 2) [m] from
    start_xy (A, 2) [m], held below min_step_m, start_yaw (A,) [rad] before any segment."""
    prev = np.concatenate(
        [np.broadcast_to(start_xy[:, None, None], (*modes_xy.shape[:2], 1, 2)), modes_xy], axis=2
    )
    d = np.diff(prev, axis=2)
    raw = np.arctan2(d[..., 1], d[..., 0])
    short = ~((d * d).sum(-1) >= min_step_m * min_step_m)  # NaN counts as short
    out = np.empty(raw.shape)
    held = np.broadcast_to(start_yaw[:, None], raw.shape[:2]).astype(np.float64)
    for k in range(raw.shape[2]):
        held = np.where(short[..., k], held, raw[..., k])
        out[..., k] = held
    return out


def predicted_collisions(
    plan_xy: np.ndarray, forecasts: AgentForecasts | None, cfg: MetricsConfig
) -> np.ndarray:
    """(T,) bool: step t of plan_xy (T, 2) [m] overlaps a considered predicted box (module
    docstring); all False without forecasts or agents."""
    plan = np.asarray(plan_xy, dtype=np.float64)
    t = plan.shape[0]
    if forecasts is None or len(forecasts.center_m) == 0:
        return np.zeros(t, dtype=bool)
    fc = forecasts
    modes = np.asarray(fc.modes_xy, dtype=np.float64)[:, :, :t]
    weight = np.asarray(fc.scores, dtype=np.float64)
    if fc.detection_score is not None:
        weight = weight * np.asarray(fc.detection_score, dtype=np.float64)[:, None]
    considered = weight >= cfg.predicted_min_prob  # (A, M)
    if not considered.any():
        return np.zeros(t, dtype=bool)
    yaw = mode_headings(fc.center_m[:, :2], fc.yaw_rad, modes, cfg.heading_min_step_m)
    length = np.asarray(fc.size_wlh_m)[:, 1][:, None, None]
    width = np.asarray(fc.size_wlh_m)[:, 0][:, None, None]
    boxes = rect_corners(modes, length, width, yaw)  # (A, M, T, 4, 2)
    ego = ego_footprints(plan, cfg)  # (T, 4, 2)
    margin = sat_overlap(ego[None, None], boxes)  # (A, M, T)
    hit = (margin > 0) & np.isfinite(modes).all(-1) & considered[..., None]
    return np.asarray(hit.any(axis=(0, 1)))
