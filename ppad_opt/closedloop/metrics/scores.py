"""One scenario's metrics and the two scores that combine them.

- nuPlan closed-loop score (nuplan-devkit docs/metrics_description.md, the CLS weights of
  `simulation_metric` and `WeightedAverageMetricAggregator` with its multiplier metrics):
  score_nuplan = NC * DAC * DDC * making_progress * (5 TTC + 5 EP + 4 SLC + 2 C) / 16.
- NAVSIM v1 PDM score (NAVSIM docs/metrics.md, `pdm_scorer.py`):
  score_pdms = NC * DAC * (5 TTC + 5 EP + 2 C) / 12, with the expert, not NAVSIM's
  PDM-Closed proposal, as the progress reference (`progress`), and every part as defined
  here (NAVSIM re-implements nuPlan's).

Each part is defined in its module: `collisions` (NC), `drivable` (DAC), `direction` (DDC),
`progress` (EP, making progress, route completion), `ttc`, `speed_limit` (SLC), `comfort`
(C), `right_of_way`, `kinematic`; `ego_lanes` says which lanes the ego is in.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ppad_opt.closedloop.metrics.collisions import (
    AGENT_CLASSES,
    find_collisions,
    no_at_fault_collisions,
)
from ppad_opt.closedloop.metrics.comfort import ego_is_comfortable
from ppad_opt.closedloop.metrics.config import MetricsConfig
from ppad_opt.closedloop.metrics.direction import driving_direction_compliance
from ppad_opt.closedloop.metrics.drivable import drivable_area_compliance
from ppad_opt.closedloop.metrics.ego_lanes import ego_lanes
from ppad_opt.closedloop.metrics.kinematic import KinematicPeak, kinematic_peaks
from ppad_opt.closedloop.metrics.progress import ego_progress, route_completion
from ppad_opt.closedloop.metrics.right_of_way import junction_right_of_way_violations
from ppad_opt.closedloop.metrics.road_index import RoadIndex
from ppad_opt.closedloop.metrics.speed_limit import speed_limit_compliance
from ppad_opt.closedloop.metrics.ttc import time_to_collision
from ppad_opt.closedloop.tracks import ScenarioTrace
from ppad_opt.kinematics import KINEMATIC_QUANTITIES

__all__ = ["ScenarioMetrics", "nuplan_score", "pdm_score", "score_scenario"]


@dataclass(frozen=True)
class ScenarioMetrics:
    """Every metric of one scenario; sub-metrics carry their nuPlan names, scores in [0, 1].

    collisions_at_fault / collisions_not_at_fault: counts of collisions (first steps, per
    agent); at_fault_<class> / collisions_<class>: the at-fault / all collisions by agent
    class (`collisions.AGENT_CLASSES`); distance_km: distance the ego's rear axle drove;
    ego_progress_m / expert_progress_m: progress along the route; min_time_to_collision_s:
    the smallest TTC, `ttc_horizon_s` when none was found; max_against_direction_m: the DDC
    statistic; max_outside_drivable_m: a corner's largest distance outside the drivable area;
    max_overspeed_mps: above the lane limit; kinematics: quantity -> peak, limit, steps.
    """

    name: str
    score_nuplan: float
    score_pdms: float
    no_ego_at_fault_collisions: float
    drivable_area_compliance: float
    driving_direction_compliance: float
    ego_is_making_progress: float
    ego_progress_along_expert_route: float
    time_to_collision_within_bound: float
    speed_limit_compliance: float
    ego_is_comfortable: float
    route_completion: float
    collisions_at_fault: int
    collisions_not_at_fault: int
    at_fault_vehicle: int
    at_fault_pedestrian: int
    at_fault_cyclist: int
    at_fault_object: int
    collisions_vehicle: int
    collisions_pedestrian: int
    collisions_cyclist: int
    collisions_object: int
    junction_right_of_way_violations: int
    distance_km: float
    ego_progress_m: float
    expert_progress_m: float
    min_time_to_collision_s: float
    max_against_direction_m: float
    max_outside_drivable_m: float
    max_overspeed_mps: float
    kinematics: dict[str, KinematicPeak]

    def as_row(self) -> dict[str, float | int | str]:
        """Flat CSV row: the fields in declaration order, then per kinematic quantity
        (`KINEMATIC_QUANTITIES` order) `kinematic_<q>_peak`, `_limit`, `_violating_steps`."""
        row: dict[str, float | int | str] = {
            f.name: getattr(self, f.name) for f in fields(self) if f.name != "kinematics"
        }
        for q in KINEMATIC_QUANTITIES:
            k = self.kinematics[q]
            row[f"kinematic_{q}_peak"] = k.peak
            row[f"kinematic_{q}_limit"] = k.limit
            row[f"kinematic_{q}_violating_steps"] = k.violating_steps
        return row


def nuplan_score(
    nc: float, dac: float, ddc: float, progress: float, ttc: float, ep: float, slc: float, c: float
) -> float:
    """nuPlan's closed-loop score of its parts (module docstring)."""
    return nc * dac * ddc * progress * (5.0 * ttc + 5.0 * ep + 4.0 * slc + 2.0 * c) / 16.0


def pdm_score(nc: float, dac: float, ttc: float, ep: float, c: float) -> float:
    """NAVSIM's PDM score of its parts (module docstring)."""
    return nc * dac * (5.0 * ttc + 5.0 * ep + 2.0 * c) / 12.0


def _check(trace: ScenarioTrace) -> None:
    n = len(trace.ego)
    if n < 1:
        raise ValueError(f"score_scenario: {trace.name}: the ego track is empty")
    if len(trace.expert) != n:
        raise ValueError(
            f"score_scenario: {trace.name}: expert has {len(trace.expert)} steps, ego {n}"
        )
    a = trace.agents
    for name in ("xy", "yaw", "speed_mps", "present"):
        shape = getattr(a, name).shape
        if shape[:2] != (len(a), n):
            expected = f"({len(a)}, {n}, ...)"
            raise ValueError(
                f"score_scenario: {trace.name}: agents.{name} {shape}, expected {expected}"
            )
    for name in ("junction", "granted"):
        shape = np.shape(getattr(trace.junction, name))
        if shape != (n,):
            raise ValueError(
                f"score_scenario: {trace.name}: junction.{name} {shape}, expected ({n},)"
            )


def score_scenario(
    trace: ScenarioTrace,
    road: RoadIndex,
    cfg: MetricsConfig = MetricsConfig(),  # noqa: B008 - frozen, so a shared default is safe
) -> ScenarioMetrics:
    """Every metric of one driven scenario on its map (module docstring; definitions in the
    part modules). Raises ValueError when the trace's arrays disagree in length."""
    _check(trace)
    ego, agents, dt = trace.ego, trace.agents, trace.ego.dt_s
    corners, center = ego.corners(), ego.center_xy
    lanes = ego_lanes(road, corners, center)
    collisions = find_collisions(ego, agents, lanes.in_single_lane, cfg)
    nc = no_at_fault_collisions(collisions, cfg)
    dac, max_out = drivable_area_compliance(road, corners, lanes, cfg)
    ddc, against = driving_direction_compliance(road, center, lanes.center_route, dt, cfg)
    ep, ego_m, expert_m = ego_progress(trace.route_xy, ego.xy, trace.expert.xy, cfg)
    making = float(ep >= cfg.making_progress_min_ratio)
    in_junction = road.in_junction(ego.xy)
    ttc, ttc_s = time_to_collision(ego, agents, collisions, lanes.in_single_lane, in_junction, cfg)
    slc, overspeed = speed_limit_compliance(road, ego.speed_mps, lanes.center_route, dt, cfg)
    comfort, _ = ego_is_comfortable(ego, cfg)
    at_fault = [c for c in collisions if c.at_fault]
    by_class = {k: sum(c.agent_class == k for c in collisions) for k in AGENT_CLASSES}
    fault_class = {k: sum(c.agent_class == k for c in at_fault) for k in AGENT_CLASSES}
    steps = np.diff(ego.xy, axis=0)
    return ScenarioMetrics(
        name=trace.name,
        score_nuplan=nuplan_score(nc, dac, ddc, making, ttc, ep, slc, comfort),
        score_pdms=pdm_score(nc, dac, ttc, ep, comfort),
        no_ego_at_fault_collisions=nc,
        drivable_area_compliance=dac,
        driving_direction_compliance=ddc,
        ego_is_making_progress=making,
        ego_progress_along_expert_route=ep,
        time_to_collision_within_bound=ttc,
        speed_limit_compliance=slc,
        ego_is_comfortable=comfort,
        route_completion=route_completion(trace.route_xy, ego.xy),
        collisions_at_fault=len(at_fault),
        collisions_not_at_fault=len(collisions) - len(at_fault),
        at_fault_vehicle=fault_class["vehicle"],
        at_fault_pedestrian=fault_class["pedestrian"],
        at_fault_cyclist=fault_class["cyclist"],
        at_fault_object=fault_class["object"],
        collisions_vehicle=by_class["vehicle"],
        collisions_pedestrian=by_class["pedestrian"],
        collisions_cyclist=by_class["cyclist"],
        collisions_object=by_class["object"],
        junction_right_of_way_violations=junction_right_of_way_violations(trace.junction),
        distance_km=float(np.hypot(steps[:, 0], steps[:, 1]).sum()) / 1000.0,
        ego_progress_m=ego_m,
        expert_progress_m=expert_m,
        min_time_to_collision_s=float(min(ttc_s.min(initial=np.inf), cfg.ttc_horizon_s)),
        max_against_direction_m=against,
        max_outside_drivable_m=max_out,
        max_overspeed_mps=overspeed,
        kinematics=kinematic_peaks(ego, cfg.kinematic_limits),
    )
