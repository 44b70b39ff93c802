"""Which lanes the ego is in: single lane, straddling, off the lanes, through a junction."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics import RoadIndex
from ppad_opt.closedloop.metrics.ego_lanes import EgoLanes, ego_lanes
from tests.closedloop.metrics.scenes import (
    ego_track,
    road_through_junction,
    straight_line,
    straight_two_way_road,
)


def _lanes(road: RoadIndex, xy: np.ndarray, yaw: float = 0.0) -> EgoLanes:
    ego = ego_track(xy, yaw=yaw)
    return ego_lanes(road, ego.corners(), ego.center_xy)


def test_ego_centred_in_its_lane_is_in_a_single_lane():
    lanes = _lanes(straight_two_way_road(), straight_line(10.0, -1.75, 5.0, 20))
    assert lanes.in_single_lane.all() and lanes.corner_in_lane.all()
    assert set(lanes.center_route) == {(0,)}


def test_ego_straddling_the_centre_line_is_not_in_a_single_lane():
    lanes = _lanes(straight_two_way_road(), straight_line(10.0, 0.0, 5.0, 20))
    assert not lanes.in_single_lane.any()
    assert lanes.corner_in_lane.all()


def test_ego_with_a_corner_off_the_road_is_not_in_a_single_lane():
    # box spans y in [-3.925, -2.075]: the right corners are 0.425 m off the road
    lanes = _lanes(straight_two_way_road(), straight_line(10.0, -3.0, 5.0, 20))
    assert not lanes.in_single_lane.any()
    assert lanes.corner_in_lane[:, [0, 3]].sum() == 0  # front-right, rear-right


def test_driving_through_a_junction_stays_in_connected_lanes():
    # rear axle from x = 30 to 88 along y = -1.75: lane 0, connector 1, lane 2
    lanes = _lanes(road_through_junction(), straight_line(30.0, -1.75, 10.0, 59))
    assert lanes.in_single_lane.all()
    route = [r[0] for r in lanes.center_route]
    assert route == sorted(route) and set(route) == {0, 1, 2}


def test_lanes_heading_against_the_ego_still_count_as_its_lanes():
    lanes = _lanes(straight_two_way_road(), straight_line(50.0, 1.75, -5.0, 20), yaw=float(np.pi))
    assert lanes.in_single_lane.all()
    assert set(lanes.center_route) == {(1,)}
