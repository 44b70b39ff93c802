"""`pdm-closed` on named scenes built by hand (planning frame: x right, y forward [m]; the ego
LiDAR at the origin heading +y, box 4.084 x 1.85 m centred 0.5 m ahead of it, so its front is
at y = 2.542 m and its sides at x = +-0.925 m).

Lateral offsets are left positive along the route: on a route heading +y, offset +1 m is
x = -1 m. A 1.9 m wide car needs the ego centre 1.875 m beside it to pass, so the +-1 m
offsets cannot pass a car centred in the lane.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ppad_opt.boxes import rect_corners, sat_overlap
from ppad_opt.closedloop.metrics.comfort import comfort_values
from ppad_opt.closedloop.tracks import EgoTrack
from ppad_opt.planners import BASELINES, make_planner
from ppad_opt.planners.pdm_closed import (
    PdmClosedConfig,
    PdmClosedPlanner,
    PdmDecision,
    comfort_values_batch,
    route_from_future,
)
from ppad_opt.types import SampleRecord, Trajectory
from tests.metrics.records import CAR_LENGTH, CAR_WIDTH, Agent, make_record

PLANNER = PdmClosedPlanner()
STRAIGHT_ROUTE = np.array([[0.0, 0.0], [0.0, 60.0]])
EGO_FRONT_M = 0.5 + 4.084 / 2  # [m] ego front ahead of the LiDAR origin


def kerbs(left_x: float = -3.5, right_x: float = 3.5) -> list[np.ndarray]:
    ys = np.linspace(-20.0, 80.0, 30)
    return [np.column_stack([np.full_like(ys, x), ys]) for x in (left_x, right_x)]


def straight_road_no_agents() -> SampleRecord:
    """A 7 m road (kerbs at x = +-3.5 m), nothing on it, the ego at 5 m/s."""
    return make_record("straight_road_no_agents", boundaries=kerbs(), velocity_mps=(0.0, 5.0))


def stopped_car_30m_ahead() -> SampleRecord:
    """A car standing in the ego's lane, centre 30 m ahead (rear at 27.75 m); ego at 8 m/s."""
    return make_record("stopped_car_30m_ahead", boundaries=kerbs(), velocity_mps=(0.0, 8.0),
                       agents=[Agent(xy=(0.0, 30.0))])  # fmt: skip


def car_half_in_lane_30m_ahead() -> SampleRecord:
    """The car 1.5 m to the right (x in [0.55, 2.45]): the centreline corridor (x in
    [-0.925, 0.925]) is blocked, the left offset (x in [-1.925, -0.075]) is clear and inside
    the kerbs."""
    return make_record("car_half_in_lane_30m_ahead", boundaries=kerbs(),
                       velocity_mps=(0.0, 8.0), agents=[Agent(xy=(1.5, 30.0))])  # fmt: skip


def kerb_close_on_the_left() -> SampleRecord:
    """As `car_half_in_lane_30m_ahead` with the left kerb at x = -1.3 m: the left offset would
    put the ego's left side at x = -1.925 m, 0.625 m over it (more than the 0.3 m tolerance);
    the centreline keeps it 0.375 m inside."""
    return make_record("kerb_close_on_the_left", boundaries=kerbs(left_x=-1.3),
                       velocity_mps=(0.0, 8.0), agents=[Agent(xy=(1.5, 30.0))])  # fmt: skip


SCENES = (straight_road_no_agents, stopped_car_30m_ahead, car_half_in_lane_30m_ahead,
          kerb_close_on_the_left)  # fmt: skip


def decide(record: SampleRecord, route: np.ndarray = STRAIGHT_ROUTE) -> PdmDecision:
    return PLANNER.propose(record, route)


def max_overlap_with_car(decision: PdmDecision, car_xy: tuple[float, float]) -> float:
    """Largest SAT margin [m] of the chosen proposal's ego box and the (standing) car over the
    whole horizon (> 0: they overlap)."""
    p = decision.proposals
    yaw = p.yaw_rad[decision.best]
    heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    ego = rect_corners(p.xy_m[decision.best] + 0.5 * heading, 4.084, 1.85, yaw)
    car = rect_corners(np.asarray(car_xy), CAR_LENGTH, CAR_WIDTH, np.array(np.pi / 2))
    return float(sat_overlap(ego, car[None]).max())


def test_empty_straight_road_accelerates_along_the_centreline_towards_the_target_speed() -> None:
    """IDM free road from 5 m/s: a = 1.5 (1 - (v / 11.2)^4) lies in [0.72, 1.5] m/s^2 while v
    stays below 9.5 m/s, so y(3 s) is in [15 + 0.5 * 0.72 * 9, 15 + 0.5 * 1.5 * 9] m. The full
    target speed on the centreline wins (the most progress, nothing else differs)."""
    d = decide(straight_road_no_agents())
    np.testing.assert_allclose(d.plan_xy[:, 0], 0.0, atol=1e-9)
    steps = np.diff(np.concatenate([[0.0], d.plan_xy[:, 1]]))
    assert np.all(np.diff(steps) > 0)  # accelerating
    assert 18.2 <= d.plan_xy[-1, 1] <= 21.75
    assert d.proposals.lateral_offset_m[d.best] == 0.0
    assert d.proposals.target_speed_mps[d.best] == pytest.approx(11.2)
    speed = d.proposals.speed_mps[d.best]
    assert np.all(np.diff(speed) > 0) and speed[-1] < 11.2
    assert d.scores.score[d.best] == pytest.approx(1.0)


def test_stopped_car_in_the_lane_the_plan_stops_behind_it() -> None:
    """The +-1 m offsets cannot pass the car, so the plan brakes along the centreline behind it
    and never touches it over the 4 s horizon."""
    d = decide(stopped_car_30m_ahead())
    assert d.scores.no_ego_at_fault_collisions[d.best] == 1.0
    assert max_overlap_with_car(d, (0.0, 30.0)) < 0.0
    assert d.plan_xy[-1, 1] + EGO_FRONT_M < 30.0 - CAR_LENGTH / 2
    np.testing.assert_allclose(d.plan_xy[:, 0], 0.0, atol=1e-9)
    speed = d.proposals.speed_mps[d.best]
    assert np.all(np.diff(speed) <= 0) and speed[-1] < 3.0  # braking all along


def test_car_half_in_the_lane_the_plan_steers_around_it_on_the_clear_offset() -> None:
    d = decide(car_half_in_lane_30m_ahead())
    assert d.proposals.lateral_offset_m[d.best] == 1.0  # left: x = -1 m
    assert d.plan_xy[-1, 0] < -0.5
    assert max_overlap_with_car(d, (1.5, 30.0)) < 0.0
    assert d.scores.drivable_area_compliance[d.best] == 1.0
    assert d.scores.no_ego_at_fault_collisions[d.best] == 1.0
    blocked = d.proposals.lateral_offset_m == 0.0
    assert d.scores.progress_m[d.best] > d.scores.progress_m[blocked].max()


def test_a_proposal_over_the_kerb_is_not_chosen_the_plan_stops_behind_the_car() -> None:
    """The ego's left side is 0.3 m over the kerb once d > 1.3 + 0.3 - 0.925 = 0.675 m. The
    slowest left proposal (2.24 m/s, reached at the 4 m/s^2 IDM clip) covers about 13 m of its
    28 m transition in 4 s (d about 0.44 m) and stays on the road; the faster ones cross it."""
    d = decide(kerb_close_on_the_left())
    left = d.proposals.lateral_offset_m == 1.0
    reach = d.proposals.d_m.max(axis=1)
    over_kerb, short = left & (reach > 0.75), left & (reach < 0.6)
    assert over_kerb.sum() == 4 and short.sum() == 1
    assert np.all(d.scores.drivable_area_compliance[over_kerb] == 0.0)
    assert np.all(d.scores.drivable_area_compliance[short] == 1.0)
    assert np.all(d.scores.score[over_kerb] == 0.0)
    assert d.scores.drivable_area_compliance[d.best] == 1.0
    assert max_overlap_with_car(d, (1.5, 30.0)) < 0.0
    assert d.plan_xy[-1, 1] + EGO_FRONT_M < 30.0 - CAR_LENGTH / 2


@pytest.mark.parametrize("scene", SCENES, ids=lambda s: s.__name__)
def test_on_road_proposals_beat_off_road_ones_and_the_plan_is_six_finite_waypoints(
    scene: object,
) -> None:
    record = scene()  # type: ignore[operator]
    d = decide(record)
    if np.any(d.scores.drivable_area_compliance == 1.0):
        assert d.scores.drivable_area_compliance[d.best] == 1.0
    assert d.scores.score[d.best] == d.scores.score.max()
    assert d.plan_xy.shape == (6, 2) and np.isfinite(d.plan_xy).all()
    plan = PLANNER.plan_route(record, STRAIGHT_ROUTE)
    assert plan.sample_token == record.sample_token
    np.testing.assert_array_equal(plan.ego_plan, d.plan_xy)


def test_degenerate_inputs_still_give_six_finite_waypoints() -> None:
    """No route, a route of NaN, a single point; NaN velocities of the ego and an agent."""
    record = stopped_car_30m_ahead()
    agents = dataclasses.replace(record.agents, velocity_mps=np.full((1, 2), np.nan))
    state = dataclasses.replace(record.ego_state, velocity_mps=np.array([np.nan, np.nan]))
    nan_record = dataclasses.replace(record, agents=agents, ego_state=state)
    for route in (np.zeros((0, 2)), np.full((3, 2), np.nan), np.array([[0.0, 5.0]])):
        for r in (record, nan_record):
            plan = PLANNER.plan_route(r, route).ego_plan
            assert plan.shape == (6, 2) and np.isfinite(plan).all()
            assert np.all(np.abs(plan[:, 0]) < 1e-6)  # straight ahead: +y


def test_on_a_curve_the_speed_stays_below_the_lateral_acceleration_cap() -> None:
    """A left arc of radius 20 m from the ego: v <= sqrt(2 m/s^2 * 20 m) = 6.32 m/s on it,
    and the centreline proposal keeps 20 m from the arc's centre (-20, 0)."""
    ang = np.linspace(0.0, 2.0, 200)
    arc = np.column_stack([-20.0 + 20.0 * np.cos(ang), 20.0 * np.sin(ang)])
    d = decide(make_record("arc", velocity_mps=(0.0, 5.0)), arc)
    p = d.proposals
    assert p.lateral_offset_m[d.best] == 0.0
    assert p.speed_mps[d.best].max() <= np.sqrt(2.0 * 20.0) + 0.05
    radius = np.hypot(p.xy_m[d.best, :, 0] + 20.0, p.xy_m[d.best, :, 1])
    np.testing.assert_allclose(radius, 20.0, atol=0.05)


def test_the_batched_comfort_is_the_closed_loops_comfort_track_by_track() -> None:
    ang = np.linspace(0.0, 2.0, 200)
    arc = np.column_stack([-20.0 + 20.0 * np.cos(ang), 20.0 * np.sin(ang)])
    p = decide(car_half_in_lane_30m_ahead(), arc).proposals
    batch = comfort_values_batch(p, 0.1)
    for i in range(len(p)):
        track = EgoTrack(p.xy_m[i], p.yaw_rad[i], p.speed_mps[i], p.accel_mps2[i],
                         np.zeros(p.t_s.size), 0.1, 4.084, 1.85, 0.5)  # fmt: skip
        for name, values in comfort_values(track).items():
            np.testing.assert_allclose(batch[name][i], values, rtol=1e-9, atol=1e-9)


def test_open_loop_route_is_the_gt_future_extended_straight_to_60m() -> None:
    record = straight_road_no_agents()  # GT future: (0, 2.5 k), k = 1..6
    route = route_from_future(record, 60.0)
    np.testing.assert_allclose(route[:-1, 1], 2.5 * np.arange(7))
    np.testing.assert_allclose(route[-1], [0.0, 60.0])
    bent = np.column_stack([0.5 * np.arange(1, 7), 2.5 * np.arange(1, 7)])
    turned = dataclasses.replace(record, ego_future=Trajectory(bent, np.ones(6, dtype=bool)))
    end = route_from_future(turned, 60.0)
    assert np.hypot(*np.diff(end, axis=0).T).sum() == pytest.approx(60.0)
    np.testing.assert_allclose(end[-1] / np.hypot(*end[-1]), bent[-1] / np.hypot(*bent[-1]))
    none = dataclasses.replace(record, ego_future=Trajectory(bent, np.zeros(6, dtype=bool)))
    np.testing.assert_allclose(route_from_future(none, 60.0), [[0, 0], [0, 1], [0, 60]])
    np.testing.assert_array_equal(PLANNER.plan(record).ego_plan, decide(record, route).plan_xy)


def test_registered_as_a_privileged_baseline_with_its_own_config_hash() -> None:
    planner = make_planner("pdm-closed")
    assert isinstance(planner, PdmClosedPlanner) and BASELINES["pdm-closed"] is PdmClosedPlanner
    assert planner.flags.command_source == "none" and planner.flags.ego_status_in_planner
    assert "privileged" in (PdmClosedPlanner.__doc__ or "").lower()
    other = PdmClosedPlanner(config=PdmClosedConfig(target_speed_mps=13.9))
    assert planner.producer().config_hash != other.producer().config_hash
    with pytest.raises(ValueError, match="proposal grid"):
        PdmClosedPlanner(steps=10)  # 5 s > the 4 s horizon
    with pytest.raises(ValueError, match="speed_fractions"):
        PdmClosedConfig(speed_fractions=())
