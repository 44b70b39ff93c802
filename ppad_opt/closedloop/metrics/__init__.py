"""Closed-loop metrics: nuPlan's closed-loop score and its parts, NAVSIM's PDM score, extras.

`score_scenario(trace, road, cfg)` scores one `ScenarioTrace` on a `RoadIndex`;
`aggregate(metrics)` reduces a set. One module per concept, each with its definition and
source: `road_index`, `ego_lanes`, `collisions`, `drivable`, `direction`, `progress`, `ttc`,
`speed_limit`, `comfort`, `right_of_way`, `kinematic`, `scores`, `aggregate`; thresholds in
`config`. numpy / scipy / shapely only.
"""

from __future__ import annotations

from ppad_opt.closedloop.metrics.aggregate import aggregate
from ppad_opt.closedloop.metrics.config import MetricsConfig
from ppad_opt.closedloop.metrics.kinematic import KinematicPeak
from ppad_opt.closedloop.metrics.road_index import LaneArea, RoadIndex
from ppad_opt.closedloop.metrics.scores import ScenarioMetrics, score_scenario

__all__ = [
    "KinematicPeak",
    "LaneArea",
    "MetricsConfig",
    "RoadIndex",
    "ScenarioMetrics",
    "aggregate",
    "score_scenario",
]
