"""RoadIndex: lane areas, drivable distance, junctions, projections; and the world's map."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from ppad_opt.closedloop.metrics import LaneArea, RoadIndex
from ppad_opt.world.road_map import LaneKind
from tests.closedloop.metrics.scenes import (
    road_through_junction,
    straight_two_way_road,
    tiny_world_road,
)


def test_lane_membership_of_points_on_a_two_way_road():
    road = straight_two_way_road()
    pts = np.array([[10.0, -1.0], [10.0, 1.0], [10.0, 5.0], [-1.0, -1.0]])
    assert road.lane_membership(pts).tolist() == [
        [True, False],
        [False, True],
        [False, False],
        [False, False],
    ]


def test_outside_distance_is_zero_inside_and_the_gap_outside():
    road = straight_two_way_road()
    d = road.outside_distance(np.array([[10.0, 0.0], [10.0, -4.0], [10.0, 3.7], [-3.0, 7.5]]))
    np.testing.assert_allclose(d, [0.0, 0.5, 0.2, 5.0])


def test_arc_length_runs_in_the_driving_direction():
    road = straight_two_way_road()
    np.testing.assert_allclose(road.arc_length(0, np.array([[30.0, -1.0]])), [30.0])
    np.testing.assert_allclose(road.arc_length(1, np.array([[30.0, 1.0]])), [170.0])


def test_junction_connectivity_and_area():
    road = road_through_junction()
    assert road.successors(0) == {1} and road.predecessors(2) == {1}
    assert road.predecessors(0) == frozenset()
    assert road.is_connector.tolist() == [False, True, False]
    assert road.in_junction(np.array([[60.0, 5.0], [40.0, -1.0]])).tolist() == [True, False]


def test_bad_successor_and_short_centreline_are_refused():
    lane = LaneArea.from_centerline(np.array([[0.0, 0.0], [10.0, 0.0]]), 3.0, 10.0, successors=(3,))
    with pytest.raises(ValueError, match="successor 3"):
        RoadIndex(lane.polygon, (lane,))
    with pytest.raises(ValueError, match="centerline_xy"):
        LaneArea(lane.polygon, np.zeros((1, 2)), 10.0)


def test_from_road_map_of_the_tiny_world():
    road_map, road = tiny_world_road()
    assert len(road.lanes) == len(road_map.lanes)
    kinds = [lane.kind is LaneKind.CONNECTOR for lane in road_map.lanes]
    assert road.is_connector.tolist() == kinds
    for k, lane in enumerate(road_map.lanes):
        ids = [road_map.lanes[j].id for j in road.lanes[k].successors]
        assert sorted(ids) == sorted(lane.successors)
    # the drivable area covers every junction and nearly all lane area (right-turn connector
    # areas reach past the rounded kerbs: 30 m2 of 8279 in this map, up to 1.3 m out)
    for j in road_map.intersections:
        assert road.drivable.contains(Polygon(j.polygon).buffer(-0.05))
        assert road.in_junction(j.center[None, :2])[0]
    lanes = shapely.unary_union([lane.polygon for lane in road.lanes])
    assert lanes.difference(road.drivable).area < 1e-2 * lanes.area
    mid = np.array([lane.centerline.interpolate(lane.length / 2) for lane in road_map.lanes])
    member = road.lane_membership(mid.reshape(-1, 2))
    assert member[np.arange(len(road.lanes)), np.arange(len(road.lanes))].all()
    assert (road.outside_distance(mid.reshape(-1, 2)) == 0.0).all()
