"""`pdm-closed` in the closed loop on the named scenes of tests/closedloop/named_scenarios.py:
it gets the scenario route ahead in the planning frame (never the expert's future) and drives
without an at-fault collision."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from ppad_opt.closedloop.loop_planners import LOOP_BASELINES, RouteLoopPlanner, make_loop_planner
from ppad_opt.closedloop.metrics import score_scenario
from ppad_opt.closedloop.route import Route
from ppad_opt.closedloop.runner import drive
from ppad_opt.geometry import transform_points
from ppad_opt.planners.pdm_closed import PdmClosedPlanner
from ppad_opt.plans.format import PlanRecord
from ppad_opt.types import SampleRecord
from tests.closedloop import named_scenarios as ns


@dataclass
class RouteSpy:
    """A `uses_route` planner that records what it is given and plans constant velocity."""

    name: str = "route-spy"
    privileged: bool = False
    queue_length: int = 0
    data_config: None = None
    uses_route: bool = True
    routes: list[np.ndarray] = field(default_factory=list)
    records: list[SampleRecord] = field(default_factory=list)

    def plan(
        self,
        frames: Sequence[SampleRecord],
        queue_valid: np.ndarray,
        images: np.ndarray | None,
        route_xy: np.ndarray | None = None,
    ) -> PlanRecord:
        assert route_xy is not None
        self.routes.append(route_xy)
        self.records.append(frames[-1])
        v = frames[-1].ego_state.velocity_mps
        plan = 0.5 * np.arange(1, 7)[:, None] * v[None, :]
        return PlanRecord(frames[-1].sample_token, frames[-1].command, plan)


def test_pdm_closed_stops_behind_the_stopped_car_without_an_at_fault_collision() -> None:
    """stopped_car_ahead: the ego at 8 m/s, a car standing 40 m ahead in its lane; the IDM
    proposals brake behind it (constant-velocity hits it: test_closedloop.py)."""
    run = drive(ns.stopped_car_ahead(), make_loop_planner("pdm-closed"), ns.context())
    metrics = score_scenario(run.trace, ns.road_index())
    assert run.planner_failures == 0
    assert metrics.collisions_at_fault == 0 and metrics.collisions_not_at_fault == 0
    assert metrics.no_ego_at_fault_collisions == 1.0
    assert metrics.drivable_area_compliance == 1.0
    assert run.trace.ego.speed_mps[-1] < 0.5  # standing behind it at the end


def test_the_route_reaches_the_planner_in_the_planning_frame_and_no_future() -> None:
    """empty_road: the route given at each call, moved back into the map frame with the
    record's LiDAR pose, lies on the expert's path (`Route`) and starts at the projection of the
    ego's rear axle, which is 0.94 m behind the LiDAR origin, (0, -0.94) in the planning frame
    (the spy drives at constant velocity, a little off the route); it runs ahead (+y first)
    for 60 m or to the route's end; the record's future is never filled in. The planning frame
    is the LiDAR's, tilted 1.4 deg as nuScenes' mount: a point of its plane z = 0 lies up to
    1.5 m off the ground 60 m ahead, 2 cm off in x, y."""
    scenario = ns.empty_road()
    spy = RouteSpy()
    run = drive(scenario, spy, ns.context())
    assert run.planner_failures == 0 and len(spy.routes) == 10
    path = Route(scenario.reference.ego.xy[: scenario.steps + 1])
    expert = LineString(path.xy)
    for route, record in zip(spy.routes, spy.records, strict=True):
        assert route.ndim == 2 and route.shape[1] == 2 and len(route) >= 2
        lidar_ahead = float(record.lidar_to_ego[0, 3])
        assert route[1, 1] > route[0, 1]
        pts = np.column_stack([route, np.zeros(len(route))])
        world = transform_points(record.ego_to_global @ record.lidar_to_ego, pts)[:, :2]
        assert max(expert.distance(Point(p)) for p in world) < 0.03  # the tilted frame
        rear = record.ego_to_global[:2, 3]
        off_route = expert.distance(Point(rear))
        assert np.hypot(*(world[0] - rear)) == pytest.approx(off_route, abs=0.03)
        assert np.hypot(*(route[0] - [0.0, -lidar_ahead])) == pytest.approx(off_route, abs=0.03)
        assert np.hypot(*np.diff(route, axis=0).T).sum() <= 60.0 + 1e-6
        assert not record.ego_future.valid.any()
    left = path.length_m - float(path.progress_m(spy.records[0].ego_to_global[:2, 3][None])[0])
    length = np.hypot(*np.diff(spy.routes[0], axis=0).T).sum()
    assert length == pytest.approx(min(60.0, left), abs=0.05)


def test_registered_as_a_route_planner_without_the_experts_future() -> None:
    planner = LOOP_BASELINES["pdm-closed"]()
    assert isinstance(planner, RouteLoopPlanner) and isinstance(planner.inner, PdmClosedPlanner)
    assert planner.uses_route and not planner.privileged and planner.name == "pdm-closed"
