"""drivable_area_compliance (DAC): no footprint corner ever far outside the drivable area.

Source: nuplan-devkit `planning/metrics/evaluation_metrics/common/drivable_area_compliance.py`.
A corner in no lane and outside the drivable area is *far* when its distance to the drivable
area is >= 0.3 m (`dac_max_violation_m`) and, where the ego's centre is in some lanes, its
distance to those lanes is >= 0.3 m too. DAC = 0 if any corner at any step is far, else 1.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics.config import MetricsConfig
from ppad_opt.closedloop.metrics.ego_lanes import EgoLanes
from ppad_opt.closedloop.metrics.road_index import RoadIndex

__all__ = ["drivable_area_compliance"]


def drivable_area_compliance(
    road: RoadIndex, corners: np.ndarray, lanes: EgoLanes, cfg: MetricsConfig
) -> tuple[float, float]:
    """(DAC in {0, 1}, the largest distance [m] of a corner outside the drivable area) of the
    ego's box corners (N, 4, 2) [m]."""
    n = corners.shape[0]
    dist = road.outside_distance(corners.reshape(-1, 2)).reshape(n, 4)
    max_out = float(dist.max(initial=0.0))
    candidates = np.argwhere(~lanes.corner_in_lane & (dist >= cfg.dac_max_violation_m))
    for k, c in candidates.tolist():
        route = lanes.center_route[k]
        if (
            not route
            or min(float(road.lane_distance(lane, corners[k, c])[0]) for lane in route)
            >= cfg.dac_max_violation_m
        ):
            return 0.0, max_out
    return 1.0, max_out
