"""speed_limit_compliance (SLC): how much and how long the ego drove above the lane limits.

Source: nuplan-devkit `planning/metrics/evaluation_metrics/common/speed_limit_compliance.py`
with `max_overspeed_value_threshold: 2.23` from `speed_limit_compliance_statistics.yaml`.
Per step in a lane (the centre's route, `ego_lanes`), the overspeed is
max(speed - limit, 0) with limit the largest limit of the route's lanes (nuPlan takes a
connector's limit from its incoming and outgoing lanes; the world gives connectors limits of
their own, which are used); steps in no lane count 0. Then

    SLC = max(0, 1 - sum_k(overspeed_k) * dt / (2.23 m/s * scenario duration)),

duration = (N - 1) dt, and SLC = 1 on a scenario of one step. So 2.23 m/s is not a tolerance:
it is the mean overspeed over the whole scenario that drives the score to 0; any overspeed
lowers it.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics.config import MetricsConfig
from ppad_opt.closedloop.metrics.road_index import RoadIndex

__all__ = ["overspeed", "speed_limit_compliance"]


def overspeed(
    road: RoadIndex, speed_mps: np.ndarray, route: tuple[tuple[int, ...], ...]
) -> np.ndarray:
    """(N,) overspeed [m/s] per step (module docstring)."""
    limit = np.array(
        [max(road.lanes[lane].speed_limit_mps for lane in r) if r else np.inf for r in route]
    )
    return np.maximum(speed_mps - limit, 0.0)


def speed_limit_compliance(
    road: RoadIndex,
    speed_mps: np.ndarray,
    route: tuple[tuple[int, ...], ...],
    dt_s: float,
    cfg: MetricsConfig,
) -> tuple[float, float]:
    """(SLC in [0, 1], the largest overspeed [m/s]) of the ego speed (N,) [m/s] on its route."""
    over = overspeed(road, speed_mps, route)
    peak = float(over.max(initial=0.0))
    duration = (speed_mps.shape[0] - 1) * dt_s
    if duration <= 0:
        return 1.0, peak
    loss = float(over.sum()) * dt_s / (cfg.slc_max_overspeed_mps * duration)
    return max(0.0, 1.0 - loss), peak
