"""The procedural road map: a hand-checkable square block, then properties over a few seeds."""

from collections import deque
from functools import cache

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from ppad_opt.world.junction_gen import STRAIGHT_MAX_DEG
from ppad_opt.world.lane_geometry import LaneTables
from ppad_opt.world.road_features import STOP_GAP_M
from ppad_opt.world.road_gen import generate_road_map
from ppad_opt.world.road_map import Lane, LaneKind, RoadMap, Turn
from ppad_opt.world.world_config import RoadMapConfig

LOCATION = "boston-seaport"
# (grid, seed): two 2 x 2 maps (corners only) and three 3 x 3 maps (T and X junctions, bends)
MAPS = [((2, 2), 0), ((2, 2), 1), ((3, 3), 0), ((3, 3), 1), ((3, 3), 2)]
MAP_IDS = [f"grid{g[0]}x{g[1]}-seed{s}" for g, s in MAPS]


@cache
def road_map(grid: tuple[int, int], seed: int) -> RoadMap:
    return generate_road_map(RoadMapConfig(grid=grid), LOCATION, np.random.default_rng(seed))


@cache
def tables(grid: tuple[int, int], seed: int) -> LaneTables:
    return LaneTables(road_map(grid, seed), max_lat_accel=2.0, decel=2.0)


@pytest.fixture(params=MAPS, ids=MAP_IDS)
def any_map(request: pytest.FixtureRequest) -> RoadMap:
    return road_map(*request.param)


def connectors(m: RoadMap) -> list[Lane]:
    return [ln for ln in m.lanes if ln.kind is LaneKind.CONNECTOR]


def heading_change_deg(lane: Lane) -> float:
    c = lane.centerline
    return float(np.rad2deg(np.angle(np.exp(1j * (c.heading(c.length) - c.heading(0.0))))))


# ---------------------------------------------------------------- a square block, by hand
@cache
def square_block() -> RoadMap:
    """Four straight one-lane roads around one block: every junction is a 90 deg corner with
    no zebra, no parking and no jitter."""
    cfg = RoadMapConfig(
        grid=(2, 2),
        jitter_m=0.0,
        curve_prob=0.0,
        arterial_prob=0.0,
        parking_prob=0.0,
        crossing_prob=0.0,
        midblock_crossing_prob=0.0,
    )
    return generate_road_map(cfg, LOCATION, np.random.default_rng(0))


def test_square_block_has_one_left_and_one_right_connector_per_corner() -> None:
    m = square_block()
    assert len(m.roads) == 4
    assert sum(ln.kind is LaneKind.ROAD for ln in m.lanes) == 8  # 4 roads x 2 directions
    for junction in m.intersections:
        turns = sorted(m.lanes[c].turn for c in junction.connectors)
        assert turns == [Turn.LEFT, Turn.RIGHT]
        # the two turns are a lane width apart (> CONFLICT_DISTANCE_M): no conflict
        assert all(not others for others in junction.conflicts.values())
    assert len(m.stop_lines) == 8  # one per lane end, none before zebras
    assert len(m.sidewalks) == 4 * 2 + 4 * 2  # both sides of each road + two corners each
    assert not m.crossings and not m.parking_spots


def test_square_block_trims_each_road_by_the_other_arms_half_width_plus_corner() -> None:
    """At a 90 deg corner the kerbs of arms k, k+1 meet h_{k+1} along arm k (_curb_meeting with
    sin = 1, cos = 0); the road then starts corner_radius_m + 1 m further out."""
    m, cfg = square_block(), RoadMapConfig()
    for road in m.roads:
        trims = {road.node_start: road.s_start, road.node_end: road.reference.length - road.s_end}
        for node, trim in trims.items():
            other = next(
                r for r in m.roads if r.id != road.id and node in (r.node_start, r.node_end)
            )
            assert trim == pytest.approx(other.half_width_m + cfg.corner_radius_m + 1.0)


# ---------------------------------------------------------------- lane graph
def test_every_road_lane_leads_into_a_connector(any_map: RoadMap) -> None:
    for lane in any_map.lanes:
        if lane.kind is LaneKind.ROAD:
            assert lane.successors, f"road lane {lane.id} is a dead end"
            assert all(any_map.lanes[c].kind is LaneKind.CONNECTOR for c in lane.successors)


def test_connectors_join_one_lane_to_one_lane_end_to_end(any_map: RoadMap) -> None:
    lanes = any_map.lanes
    for conn in connectors(any_map):
        assert len(conn.predecessors) == 1 and len(conn.successors) == 1
        src, dst = lanes[conn.predecessors[0]], lanes[conn.successors[0]]
        assert src.kind is LaneKind.ROAD and dst.kind is LaneKind.ROAD
        assert conn.id in src.successors and conn.id in dst.predecessors
        assert np.linalg.norm(src.centerline.xy[-1] - conn.centerline.xy[0]) < 0.01
        assert np.linalg.norm(conn.centerline.xy[-1] - dst.centerline.xy[0]) < 0.01


def test_connector_turn_labels_match_heading_change(any_map: RoadMap) -> None:
    for conn in connectors(any_map):
        delta = heading_change_deg(conn)
        if abs(delta) < STRAIGHT_MAX_DEG - 1.0:
            assert conn.turn is Turn.STRAIGHT, (conn.id, delta)
        elif abs(delta) > STRAIGHT_MAX_DEG + 1.0:
            assert conn.turn is (Turn.LEFT if delta > 0 else Turn.RIGHT), (conn.id, delta)


def test_conflicts_are_symmetric_and_never_from_the_same_entry_lane(any_map: RoadMap) -> None:
    lanes = any_map.lanes
    for junction in any_map.intersections:
        assert set(junction.conflicts) == set(junction.connectors)
        for a, others in junction.conflicts.items():
            assert a not in others
            for b in others:
                assert a in junction.conflicts[b]
                assert lanes[a].predecessors != lanes[b].predecessors


def test_crossing_or_merging_connectors_are_in_conflict(any_map: RoadMap) -> None:
    lanes = any_map.lanes
    for junction in any_map.intersections:
        lines = {c: LineString(lanes[c].centerline.xy) for c in junction.connectors}
        for a in junction.connectors:
            for b in junction.connectors:
                if a >= b or lanes[a].predecessors == lanes[b].predecessors:
                    continue  # from one entry lane: they share their first point only
                if lines[a].intersects(lines[b]):
                    assert b in junction.conflicts[a], (junction.id, a, b)


# ---------------------------------------------------------------- junction geometry
def test_junction_outline_is_valid_and_holds_its_connectors(any_map: RoadMap) -> None:
    for junction in any_map.intersections:
        outline = Polygon(junction.polygon)
        assert outline.is_valid and outline.area > 0
        loose = outline.buffer(0.5)
        for c in junction.connectors:
            xy = any_map.lanes[c].centerline.xy
            # both ends sit on the mouth edges, which are the road segments' end edges
            for end in (xy[0], xy[-1]):
                assert outline.exterior.distance(Point(end)) < 0.01
            # a right turn at an acute corner may clip the rounded kerb (measured <= 0.43 m)
            assert loose.contains(LineString(xy)), (junction.id, c)


def test_road_outlines_end_on_junction_outline_corners(any_map: RoadMap) -> None:
    """The junction mouth is the road segment's end edge, also on curved roads."""
    for junction in any_map.intersections:
        for road_id, at_end in junction.arms:
            outline = any_map.road_polygon(any_map.roads[road_id])
            half = len(outline) // 2  # right kerb forward, then left kerb backward
            ends = outline[[half - 1, half]] if at_end else outline[[0, -1]]
            for corner in ends:
                assert np.linalg.norm(junction.polygon - corner, axis=1).min() < 1e-6


def test_corner_walkways_are_valid_and_outside_the_junction(any_map: RoadMap) -> None:
    for junction in any_map.intersections:
        outline = Polygon(junction.polygon)
        assert len(junction.corner_walkways) == len(junction.arms)
        for walkway in junction.corner_walkways:
            poly = Polygon(walkway)
            assert poly.is_valid and poly.area > 1.0
            assert poly.intersection(outline).area < 0.01


# ---------------------------------------------------------------- crossings and stop lines
def test_every_crossing_lies_on_its_road(any_map: RoadMap) -> None:
    for crossing in any_map.crossings:
        road = Polygon(any_map.road_polygon(any_map.roads[crossing.road_id]))
        zebra = Polygon(crossing.polygon)
        assert zebra.is_valid
        # straight zebra edges vs the road's curved kerbs: a chord's sagitta (a few cm)
        assert road.buffer(0.1).contains(zebra)
        assert zebra.difference(road).area < 0.01 * zebra.area


def test_stop_lines_lie_just_before_their_crossing_on_each_lane() -> None:
    for grid, seed in MAPS:
        m, tb = road_map(grid, seed), tables(grid, seed)
        for line in m.stop_lines:
            if line.crossing_id < 0:
                continue
            assert line.lane_ids and set(line.s_m) == set(line.lane_ids)
            for lid, s in line.s_m.items():
                zebra = next(c for c in tb.crossings[lid] if c.crossing_id == line.crossing_id)
                assert 0.0 < s < zebra.s_enter
                assert zebra.s_enter - s == pytest.approx(STOP_GAP_M, abs=0.1)


def test_junction_stop_lines_sit_near_the_end_of_their_lanes(any_map: RoadMap) -> None:
    for line in any_map.stop_lines:
        if line.intersection_id < 0:
            continue
        for lid, s in line.s_m.items():
            lane = any_map.lanes[lid]
            assert lane.kind is LaneKind.ROAD
            assert lane.length - 10.0 < s < lane.length  # zebra (4 m) + 2 gaps at most


# ---------------------------------------------------------------- topology and sizes
def test_grid_is_connected_and_has_no_dead_ends(any_map: RoadMap) -> None:
    n = len(any_map.intersections)
    adj: dict[int, set[int]] = {k: set() for k in range(n)}
    for road in any_map.roads:
        adj[road.node_start].add(road.node_end)
        adj[road.node_end].add(road.node_start)
    assert min(len(v) for v in adj.values()) >= 2
    seen, queue = {0}, deque([0])
    while queue:
        for m in adj[queue.popleft()] - seen:
            seen.add(m)
            queue.append(m)
    assert len(seen) == n
    for junction in any_map.intersections:
        assert 2 <= len(junction.arms) <= 4


def test_roads_keep_at_least_25_m_after_trimming(any_map: RoadMap) -> None:
    for road in any_map.roads:
        assert 0.0 < road.s_start < road.s_end < road.reference.length
        assert road.s_end - road.s_start >= 25.0


# ---------------------------------------------------------------- determinism and errors
def _arrays(m: RoadMap) -> list[np.ndarray]:
    out = [ln.centerline.xy for ln in m.lanes] + [j.polygon for j in m.intersections]
    out += [w for j in m.intersections for w in j.corner_walkways]
    out += [c.polygon for c in m.crossings] + [sl.polygon for sl in m.stop_lines]
    out += list(m.sidewalks) + [m.ped_nodes] + [e.path.xy for e in m.ped_edges]
    out += [np.array([p.center[0], p.center[1], p.yaw]) for p in m.parking_spots]
    return out


def test_same_seed_gives_an_identical_map() -> None:
    cfg = RoadMapConfig(grid=(3, 3))
    a = generate_road_map(cfg, LOCATION, np.random.default_rng(7))
    b = generate_road_map(cfg, LOCATION, np.random.default_rng(7))
    arrays_a, arrays_b = _arrays(a), _arrays(b)
    assert len(arrays_a) == len(arrays_b)
    for x, y in zip(arrays_a, arrays_b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert [j.conflicts for j in a.intersections] == [j.conflicts for j in b.intersections]
    c = generate_road_map(cfg, LOCATION, np.random.default_rng(8))
    assert not np.array_equal(a.lanes[0].centerline.xy, c.lanes[0].centerline.xy)


def test_unknown_location_raises_value_error_naming_it() -> None:
    with pytest.raises(ValueError, match="'atlantis'"):
        generate_road_map(RoadMapConfig(grid=(2, 2)), "atlantis", np.random.default_rng(0))
