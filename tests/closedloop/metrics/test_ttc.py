"""TTC: constant-velocity projection at 0.1 s steps over nuPlan's horizon, > 0.95 s."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics import MetricsConfig
from ppad_opt.closedloop.metrics.collisions import find_collisions
from ppad_opt.closedloop.metrics.ego_lanes import ego_lanes
from ppad_opt.closedloop.metrics.ttc import time_to_collision
from ppad_opt.closedloop.tracks import AgentTracks, EgoTrack
from tests.closedloop.metrics.scenes import (
    CAR_WLH,
    agent,
    agent_tracks,
    ego_track,
    straight_line,
    straight_two_way_road,
)

CFG = MetricsConfig()
N = 16


def _ttc(ego: EgoTrack, agents: AgentTracks) -> tuple[float, np.ndarray]:
    road = straight_two_way_road()
    lanes = ego_lanes(road, ego.corners(), ego.center_xy)
    collisions = find_collisions(ego, agents, lanes.in_single_lane, CFG)
    junction = road.in_junction(ego.xy)
    return time_to_collision(ego, agents, collisions, lanes.in_single_lane, junction, CFG)


def test_agent_closing_fast_head_on_fails():
    # centres 40 m apart at first, closing at 20 m/s: gap 40 - 2.042 - 2.31 = 35.648 m closes
    # at 1.78 s, the first grid time after it 1.8 s; after 1.5 s the gap is 5.65 m
    ego = ego_track(straight_line(0.0, -1.75, 10.0, N), speed=10.0)
    car_x0 = 1.3 + 40.0
    car = agent("vehicle.car", CAR_WLH, straight_line(car_x0, -1.75, -10.0, N), np.pi, 10.0)
    within, ttc = _ttc(ego, agent_tracks([car], N))
    assert within == 0.0
    assert abs(ttc[0] - 1.8) < 1e-9
    assert ttc[-1] < 0.95


def test_faster_agent_closing_from_behind_is_ignored():
    ego = ego_track(straight_line(20.0, -1.75, 5.0, N), speed=5.0)
    car = agent("vehicle.car", CAR_WLH, straight_line(10.0, -1.75, 12.0, N), 0.0, 12.0)
    within, ttc = _ttc(ego, agent_tracks([car], N))
    assert within == 1.0 and np.isinf(ttc).all()


def test_oncoming_car_in_its_own_lane_is_no_threat():
    ego = ego_track(straight_line(0.0, -1.75, 10.0, N), speed=10.0)
    car = agent("vehicle.car", CAR_WLH, straight_line(30.0, 1.75, -10.0, N), np.pi, 10.0)
    assert _ttc(ego, agent_tracks([car], N))[0] == 1.0


def test_stopped_ego_has_no_time_to_collision():
    ego = ego_track(np.tile([[0.0, -1.75]], (N, 1)), speed=0.0)
    car = agent("vehicle.car", CAR_WLH, straight_line(20.0, -1.75, -10.0, N), np.pi, 10.0)
    within, ttc = _ttc(ego, agent_tracks([car], N))
    assert within == 1.0 and np.isinf(ttc).all()


def test_at_fault_collision_step_has_zero_time_to_collision():
    ego = ego_track(straight_line(0.0, -1.75, 10.0, 40), speed=10.0)
    car = agent("vehicle.car", CAR_WLH, np.array([30.0, -1.75]), 0.0, 0.0)
    within, ttc = _ttc(ego, agent_tracks([car], 40))
    # ego front reaches the car's rear (27.69 m) after 3.342 + k > 27.69 m: step 25
    assert within == 0.0 and ttc[25] == 0.0 and np.isinf(ttc[26:]).all()
