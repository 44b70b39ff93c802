"""driving_direction_compliance (DDC): how far the ego drove against its lane's direction.

Source: nuplan-devkit
`planning/metrics/evaluation_metrics/common/driving_direction_compliance.py`.
Per step, the progress of the ego's box centre along the centreline of the first lane of its
route (`ego_lanes`: road lane or junction connector alike, as nuPlan treats lanes and lane
connectors the same) is the change of its projection's arc length since the previous step in
that lane. It is 0 on steps in no lane, on the first step, and on the two steps entering
another lane (where nuPlan resets its reference arc length). Summed over the
trailing window of int(1 s / dt) + 1 steps (as nuPlan indexes it), the most negative sum m
gives DDC = 1 if |m| < 2 m, 0.5 if |m| < 6 m, else 0.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics.config import MetricsConfig
from ppad_opt.closedloop.metrics.road_index import RoadIndex

__all__ = ["driving_direction_compliance", "lane_progress"]


def lane_progress(
    road: RoadIndex, center_xy: np.ndarray, route: tuple[tuple[int, ...], ...]
) -> np.ndarray:
    """(N,) per-step progress [m] along the lane directions (module docstring)."""
    n = center_xy.shape[0]
    lane = np.array([r[0] if r else -1 for r in route], dtype=np.int64)
    s = np.zeros(n)
    for lane_id in np.unique(lane[lane >= 0]).tolist():
        mask = lane == lane_id
        s[mask] = road.arc_length(lane_id, center_xy[mask])
    progress = np.zeros(n)
    prev_lane, prev_s = int(lane[0]) if n else -1, None  # nuPlan starts in the first lane
    for k in range(n):
        if lane[k] < 0:
            continue
        if lane[k] == prev_lane:
            if prev_s is not None:
                progress[k] = s[k] - prev_s
            prev_s = float(s[k])
        else:
            prev_lane, prev_s = int(lane[k]), None
    return progress


def driving_direction_compliance(
    road: RoadIndex,
    center_xy: np.ndarray,
    route: tuple[tuple[int, ...], ...],
    dt_s: float,
    cfg: MetricsConfig,
) -> tuple[float, float]:
    """(DDC in {0, 0.5, 1}, the largest distance [m] driven against the lane in a window) of
    the box centre (N, 2) [m] on its route (`EgoLanes.center_route`)."""
    progress = lane_progress(road, center_xy, route)
    window = round(cfg.ddc_window_s / dt_s)
    csum = np.concatenate([[0.0], np.cumsum(progress)])
    idx = np.arange(progress.shape[0])
    windowed = csum[idx + 1] - csum[np.maximum(idx - window, 0)]
    against = max(-float(windowed.min(initial=0.0)), 0.0)
    if against < cfg.ddc_compliance_m:
        return 1.0, against
    if against < cfg.ddc_violation_m:
        return 0.5, against
    return 0.0, against
