"""The closed loop end to end on named scenes (tests/closedloop/named_scenarios.py) and on the
demo world's val scenes."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from ppad_opt.closedloop.config import ClosedLoopConfig
from ppad_opt.closedloop.context import LoopContext
from ppad_opt.closedloop.loop_planners import make_loop_planner
from ppad_opt.closedloop.metrics import RoadIndex, score_scenario
from ppad_opt.closedloop.route import Route
from ppad_opt.closedloop.runner import ScenarioRun, drive
from ppad_opt.closedloop.scenario import ScenarioWorld
from ppad_opt.world import presets
from tests.closedloop import named_scenarios as ns

SUB_METRICS = (
    "no_ego_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
    "ego_is_making_progress", "time_to_collision_within_bound",
    "ego_progress_along_expert_route", "speed_limit_compliance", "ego_is_comfortable",
)  # fmt: skip


def test_stopped_car_ahead_constant_velocity_hits_it_at_fault_the_expert_stops() -> None:
    """stopped_car_ahead: constant-velocity keeps its speed into the standing car (a front
    collision: at fault, NC 0); the expert brakes behind it and never touches it."""
    scenario = ns.stopped_car_ahead()
    cv = score_scenario(drive(scenario, make_loop_planner("constant-velocity"), ns.context()).trace,
                        ns.road_index())  # fmt: skip
    expert = score_scenario(drive(scenario, make_loop_planner("expert"), ns.context()).trace,
                            ns.road_index())  # fmt: skip
    assert cv.collisions_at_fault >= 1
    assert cv.no_ego_at_fault_collisions == 0.0
    assert cv.score_nuplan == 0.0
    assert expert.collisions_at_fault == 0 and expert.collisions_not_at_fault == 0
    assert expert.no_ego_at_fault_collisions == 1.0


def test_ego_steered_off_the_road_has_drivable_area_compliance_zero() -> None:
    run = drive(ns.empty_road(), ns.SwerveRight(), ns.context())
    metrics = score_scenario(run.trace, ns.road_index())
    assert run.planner_failures == 0
    assert metrics.drivable_area_compliance == 0.0
    assert metrics.score_nuplan == 0.0 and metrics.score_pdms == 0.0
    # the control: the expert on the same road stays on it
    expert = score_scenario(drive(ns.empty_road(), make_loop_planner("expert"), ns.context()).trace,
                            ns.road_index())  # fmt: skip
    assert expert.drivable_area_compliance == 1.0


def test_nan_plans_are_planner_failures_the_ego_keeps_its_last_plan() -> None:
    """Every second call returns NaN: those calls are recorded as failures, the scenario runs
    to its end, and the ego drives on (following the previous valid plan)."""
    scenario = ns.empty_road()
    flaky = ns.Flaky(inner=make_loop_planner("constant-velocity"))
    run = drive(scenario, flaky, ns.context())
    failed = [c for c in run.calls if c.status != "ok"]
    assert len(run.calls) == 10  # 5 s at 0.5 s
    assert run.planner_failures == len(failed) == 5
    assert all("non-finite" in c.status for c in failed)
    assert len(run.trace.ego) == scenario.steps + 1
    assert np.isfinite(run.trace.ego.xy).all()
    clean = drive(scenario, make_loop_planner("constant-velocity"), ns.context())
    travelled = np.linalg.norm(run.trace.ego.xy[-1] - run.trace.ego.xy[0])
    assert travelled == pytest.approx(
        np.linalg.norm(clean.trace.ego.xy[-1] - clean.trace.ego.xy[0]), rel=0.05
    )


def test_a_planner_failing_on_its_first_call_stands_still() -> None:
    scenario = ns.empty_road(steps=10)
    run = drive(
        scenario, ns.Flaky(inner=make_loop_planner("constant-velocity"), every=1), ns.context()
    )
    assert run.planner_failures == len(run.calls) == 2
    assert run.trace.ego.speed_mps[-1] < run.trace.ego.speed_mps[0]  # braking to a stop


@cache
def _demo_expert_runs(reactive: bool) -> tuple[list[ScenarioRun], RoadIndex]:
    cfg = ClosedLoopConfig()
    world = ScenarioWorld(presets.DEMO, 0, cfg.start_keyframe, cfg.duration_s)
    ctx = LoopContext.build(world.road_map, presets.DEMO, cfg)
    planner = make_loop_planner("expert")
    return [drive(s, planner, ctx, reactive=reactive) for s in world], RoadIndex.from_road_map(
        world.road_map
    )


def test_expert_non_reactive_scores_at_least_0_99_on_every_metric() -> None:
    """The recorded expert, tracked by the LQR through the bicycle, against the replayed
    agents: every sub-metric >= 0.99 in every demo val scenario."""
    runs, road = _demo_expert_runs(reactive=False)
    assert len(runs) == 4
    for run in runs:
        m = score_scenario(run.trace, road)
        for name in SUB_METRICS:
            assert getattr(m, name) >= 0.99, (run.trace.name, name, getattr(m, name))
        assert m.score_nuplan >= 0.99 and m.score_pdms >= 0.99
        assert m.route_completion >= 0.97
        assert m.junction_right_of_way_violations == 0  # it enters once the expert was granted


def test_expert_tracked_by_the_lqr_stays_within_the_stated_tracking_error() -> None:
    """Measured on the 4 demo val scenes: at most 0.67 m from the expert's path (lateral) and
    0.93 m from its position at the same time (the along-track lag of replanning every 0.5 s);
    bounds 0.8 m and 1.0 m."""
    runs, _ = _demo_expert_runs(reactive=False)
    for run in runs:
        tr = run.trace
        lateral = np.abs(Route(tr.expert.xy).line.project(tr.ego.xy)[1])
        position = np.hypot(*(tr.ego.xy - tr.expert.xy).T)
        assert lateral.max() <= 0.8, (tr.name, lateral.max())
        assert position.max() <= 1.0, (tr.name, position.max())


def test_expert_reactive_scores_at_least_0_95() -> None:
    runs, road = _demo_expert_runs(reactive=True)
    metrics = [score_scenario(run.trace, road) for run in runs]
    assert np.mean([m.score_nuplan for m in metrics]) >= 0.95
    assert all(m.junction_right_of_way_violations == 0 for m in metrics)
