"""NC: collisions found once per agent, classified as nuPlan does, scored as NAVSIM does."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics import MetricsConfig
from ppad_opt.closedloop.metrics.collisions import (
    Collision,
    CollisionType,
    agent_class,
    find_collisions,
    no_at_fault_collisions,
)
from ppad_opt.closedloop.metrics.ego_lanes import ego_lanes
from ppad_opt.closedloop.tracks import AgentTracks, EgoTrack
from tests.closedloop.metrics.scenes import (
    CAR_WLH,
    CONE_WLH,
    agent,
    agent_tracks,
    ego_track,
    straight_line,
    straight_two_way_road,
)

CFG = MetricsConfig()
N = 60


def _collide(ego: EgoTrack, agents: AgentTracks) -> tuple[Collision, ...]:
    lanes = ego_lanes(straight_two_way_road(), ego.corners(), ego.center_xy)
    return find_collisions(ego, agents, lanes.in_single_lane, CFG)


def test_stopped_car_ahead_hit_by_the_ego_front_is_at_fault():
    # ego front at x = 0 + 1.3 + 2.042 + 1.0 k; the car's rear at 40 - 2.31 = 37.69:
    # first overlap when 3.342 + k > 37.69, k = 35
    ego = ego_track(straight_line(0.0, -1.75, 10.0, N), speed=10.0)
    car = agent("vehicle.car", CAR_WLH, np.array([40.0, -1.75]), 0.0, 0.0)
    (c,) = _collide(ego, agent_tracks([car], N))
    assert (c.step, c.agent, c.agent_class) == (35, 0, "vehicle")
    assert c.kind is CollisionType.STOPPED_TRACK and c.at_fault
    assert no_at_fault_collisions((c,), CFG) == 0.0


def test_agent_rear_ending_a_stopped_ego_is_not_at_fault():
    ego = ego_track(np.tile([[20.0, -1.75]], (N, 1)), speed=0.0)
    car = agent("vehicle.car", CAR_WLH, straight_line(0.0, -1.75, 8.0, N), 0.0, 8.0)
    (c,) = _collide(ego, agent_tracks([car], N))
    assert c.kind is CollisionType.STOPPED_EGO and not c.at_fault
    assert no_at_fault_collisions((c,), CFG) == 1.0


def test_faster_agent_rear_ending_a_moving_ego_is_not_at_fault():
    ego = ego_track(straight_line(20.0, -1.75, 5.0, N), speed=5.0)
    car = agent("vehicle.car", CAR_WLH, straight_line(5.0, -1.75, 12.0, N), 0.0, 12.0)
    (c,) = _collide(ego, agent_tracks([car], N))
    assert c.kind is CollisionType.ACTIVE_REAR and not c.at_fault


def test_ego_front_into_a_slower_moving_lead_is_at_fault():
    ego = ego_track(straight_line(0.0, -1.75, 12.0, N), speed=12.0)
    car = agent("vehicle.car", CAR_WLH, straight_line(20.0, -1.75, 4.0, N), 0.0, 4.0)
    (c,) = _collide(ego, agent_tracks([car], N))
    assert c.kind is CollisionType.ACTIVE_FRONT and c.at_fault


def test_traffic_cone_hit_scores_half():
    ego = ego_track(straight_line(0.0, -1.75, 10.0, N), speed=10.0)
    cone = agent("movable_object.trafficcone", CONE_WLH, np.array([30.0, -1.75]), 0.0, 0.0, True)
    collisions = _collide(ego, agent_tracks([cone], N))
    assert [(c.agent_class, c.at_fault) for c in collisions] == [("object", True)]
    assert no_at_fault_collisions(collisions, CFG) == 0.5


def test_car_and_cone_hit_scores_zero_and_each_counts_once():
    ego = ego_track(straight_line(0.0, -1.75, 10.0, N), speed=10.0)
    cone = agent("movable_object.trafficcone", CONE_WLH, np.array([15.0, -1.75]), 0.0, 0.0, True)
    car = agent("vehicle.car", CAR_WLH, np.array([40.0, -1.75]), 0.0, 0.0)
    collisions = _collide(ego, agent_tracks([car, cone], N))
    assert [c.agent for c in collisions] == [1, 0]  # step order: the cone first
    assert no_at_fault_collisions(collisions, CFG) == 0.0


def _side_swipe(ego_y: float) -> Collision:
    """A car keeping pace beside the ego (its centre 1 m behind the ego's), turned 0.3 rad
    towards it and drifting into its left side: its lowest corner is 1.92 m ahead of and
    1.60 m below its centre, so it meets the ego's left edge, not its front edge."""
    ego = ego_track(straight_line(0.0, ego_y, 8.0, N), speed=8.0)
    car_xy = np.stack([ego.center_xy[:, 0] - 1.0, np.linspace(2.8, 0.0, N)], axis=-1)
    car = agent("vehicle.car", CAR_WLH, car_xy, -0.3, 8.0)
    (c,) = _collide(ego, agent_tracks([car], N))
    return c


def test_lateral_collision_is_at_fault_only_when_the_ego_straddles_lanes():
    in_lane = _side_swipe(-1.75)
    assert in_lane.kind is CollisionType.ACTIVE_LATERAL and not in_lane.at_fault
    straddling = _side_swipe(-0.3)  # the ego box spans y in [-1.225, 0.625]: both lanes
    assert straddling.kind is CollisionType.ACTIVE_LATERAL and straddling.at_fault


def test_agent_not_present_is_never_hit():
    ego = ego_track(straight_line(0.0, -1.75, 10.0, N), speed=10.0)
    tracks = agent_tracks([agent("vehicle.car", CAR_WLH, np.array([40.0, -1.75]), 0.0, 0.0)], N)
    tracks.present[:] = False
    assert _collide(ego, tracks) == ()


def test_agent_classes_from_nuscenes_categories():
    expected = {
        "human.pedestrian.adult": "pedestrian",
        "human.pedestrian.wheelchair": "pedestrian",
        "vehicle.bicycle": "cyclist",
        "vehicle.motorcycle": "cyclist",
        "vehicle.car": "vehicle",
        "vehicle.bus.rigid": "vehicle",
        "movable_object.barrier": "object",
        "static_object.bicycle_rack": "object",
        "animal": "object",
    }
    assert {k: agent_class(k) for k in expected} == expected
