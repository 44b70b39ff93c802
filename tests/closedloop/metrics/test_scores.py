"""score_scenario end to end: the nuPlan and PDM scores of named scenes, the CSV row."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ppad_opt.closedloop.metrics import score_scenario
from ppad_opt.closedloop.metrics.scores import nuplan_score, pdm_score
from ppad_opt.closedloop.tracks import AgentTracks
from ppad_opt.kinematics import KINEMATIC_QUANTITIES
from ppad_opt.world.road_map import LaneKind, Turn
from tests.closedloop.metrics.scenes import (
    CAR_WLH,
    CONE_WLH,
    DT,
    agent,
    agent_tracks,
    ego_track,
    straight_line,
    straight_two_way_road,
    tiny_world_road,
    trace,
)

N = 151


def _clean_road_traffic() -> AgentTracks:
    oncoming = agent("vehicle.car", CAR_WLH, straight_line(190.0, 1.75, -8.0, N), np.pi, 8.0)
    cone = agent("movable_object.trafficcone", CONE_WLH, np.array([60.0, 5.0]), 0.0, 0.0, True)
    return agent_tracks([oncoming, cone], N)


def test_expert_identical_track_on_a_clean_road_scores_one():
    ego = ego_track(straight_line(10.0, -1.75, 8.0, N), speed=8.0)
    m = score_scenario(trace(ego, _clean_road_traffic()), straight_two_way_road())
    assert m.score_nuplan == 1.0 and m.score_pdms == 1.0 and m.route_completion == 1.0
    assert m.collisions_at_fault + m.collisions_not_at_fault == 0
    assert abs(m.distance_km - 0.12) < 1e-12 and abs(m.ego_progress_m - 120.0) < 1e-9
    assert m.min_time_to_collision_s == 3.0


def test_constant_velocity_into_a_stopped_car_scores_zero():
    expert = ego_track(np.concatenate([straight_line(10.0, -1.75, 8.0, 40),
                                       np.tile([[41.2, -1.75]], (N - 40, 1))]))  # fmt: skip
    ego = ego_track(straight_line(10.0, -1.75, 8.0, N), speed=8.0)
    car = agent("vehicle.car", CAR_WLH, np.array([50.0, -1.75]), 0.0, 0.0)
    m = score_scenario(trace(ego, agent_tracks([car], N), expert), straight_two_way_road())
    assert (m.collisions_at_fault, m.at_fault_vehicle, m.collisions_vehicle) == (1, 1, 1)
    assert m.no_ego_at_fault_collisions == 0.0 and m.time_to_collision_within_bound == 0.0
    assert m.score_nuplan == 0.0 and m.score_pdms == 0.0
    assert m.ego_progress_along_expert_route == 1.0  # it drove further than the expert


def test_expert_along_lanes_of_the_tiny_world_scores_one():
    road_map, road = tiny_world_road()
    start = next(
        lane
        for lane in road_map.lanes
        if lane.kind is LaneKind.ROAD
        and any(road_map.lanes[s].turn is Turn.STRAIGHT for s in lane.successors)
    )
    conn = next(
        road_map.lanes[s] for s in start.successors if road_map.lanes[s].turn is Turn.STRAIGHT
    )
    after = road_map.lanes[conn.successors[0]]
    path = np.concatenate([start.centerline.xy, conn.centerline.xy, after.centerline.xy])
    seg = np.hypot(*np.diff(path, axis=0).T)
    s_path = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-6])
    s = np.arange(0.0, min(s_path[-1], 5.0 * DT * (N - 1)) - 1e-9, 5.0 * DT)
    xy = np.stack([np.interp(s, s_path[keep], path[keep, i]) for i in (0, 1)], axis=-1)
    d = np.gradient(xy, axis=0)
    ego = ego_track(xy, yaw=np.unwrap(np.arctan2(d[:, 1], d[:, 0])), speed=5.0)
    m = score_scenario(trace(ego), road)
    assert m.drivable_area_compliance == 1.0 and m.driving_direction_compliance == 1.0
    assert m.speed_limit_compliance == 1.0 and m.ego_is_comfortable == 1.0
    assert m.score_nuplan == 1.0 and m.score_pdms == 1.0


def test_scores_combine_their_parts_by_hand():
    assert nuplan_score(1.0, 1.0, 0.5, 1.0, 1.0, 0.5, 1.0, 0.0) == 0.5 * (5 + 2.5 + 4) / 16
    assert pdm_score(0.5, 1.0, 0.0, 1.0, 1.0) == 0.5 * (5 + 2) / 12
    assert nuplan_score(1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0) == 0.0  # not making progress


def test_row_is_flat_with_a_stable_column_order():
    ego = ego_track(straight_line(10.0, -1.75, 8.0, N), speed=8.0)
    m = score_scenario(trace(ego), straight_two_way_road())
    row = m.as_row()
    fields = [f.name for f in dataclasses.fields(m) if f.name != "kinematics"]
    kin = [
        f"kinematic_{q}_{s}"
        for q in KINEMATIC_QUANTITIES
        for s in ("peak", "limit", "violating_steps")
    ]
    assert list(row) == fields + kin
    assert list(row)[:3] == ["name", "score_nuplan", "score_pdms"]
    assert all(isinstance(v, (int, float, str)) for v in row.values())


def test_traces_of_mismatched_lengths_are_refused():
    ego = ego_track(straight_line(10.0, -1.75, 8.0, N))
    expert = ego_track(straight_line(10.0, -1.75, 8.0, N - 1))
    with pytest.raises(ValueError, match="expert has 150 steps, ego 151"):
        score_scenario(trace(ego, expert=expert), straight_two_way_road())
