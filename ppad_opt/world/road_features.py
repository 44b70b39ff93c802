"""Road furniture added after the lanes and junctions exist: zebra crossings, stop lines,
sidewalks and the pedestrian network, painted dividers and kerb-side parking spots."""

import numpy as np
from shapely.geometry import LineString

from ppad_opt.world.polyline import Polyline
from ppad_opt.world.road_map import (
    Crossing,
    Marking,
    ParkingSpot,
    PedEdge,
    Road,
    RoadMap,
    StopLine,
)
from ppad_opt.world.world_config import RoadMapConfig

STOP_GAP_M = 1.0  # stop line to zebra / junction mouth
STOP_DEPTH_M = 0.4  # painted stop bar depth
PARKING_PITCH_M = 6.5
PARKING_CLEARANCE_M = 7.0  # no parking this close to a crossing centre


def add_road_features(road_map: RoadMap, cfg: RoadMapConfig, rng: np.random.Generator) -> None:
    """Fill crossings, stop lines, sidewalks, pedestrian network, markings, parking spots."""
    _crossings(road_map, cfg, rng)
    _stop_lines(road_map, cfg)
    for road in road_map.roads:
        ref = road.reference.slice(road.s_start, road.s_end)
        h, sw = road.half_width_m, road.sidewalk_width_m
        for side in (1, -1):
            inner, outer = ref.offset(side * h).xy, ref.offset(side * (h + sw)).xy
            road_map.sidewalks.append(np.concatenate([inner, outer[::-1]]))
        road_map.markings.append(Marking("road_divider", ref, road.id))
        for k in range(1, road.lanes_per_direction):
            for side in (1, -1):
                road_map.markings.append(
                    Marking("lane_divider", ref.offset(side * k * road.lane_width_m), road.id)
                )
    for junction in road_map.intersections:
        road_map.sidewalks.extend(junction.corner_walkways)
    _pedestrian_network(road_map)
    _parking(road_map)


def _cross_section(road: Road, s: float, d0: float, d1: float, depth: float) -> np.ndarray:
    """(4, 2) quad on a road: arc lengths s +- depth/2, lateral offsets d0..d1."""
    ref = road.reference
    pts = []
    for ss, dd in (
        (s - depth / 2, d0),
        (s + depth / 2, d0),
        (s + depth / 2, d1),
        (s - depth / 2, d1),
    ):
        pts.append(ref.interpolate(ss) + dd * ref.normal(ss))
    return np.asarray(pts)


def _crossings(road_map: RoadMap, cfg: RoadMapConfig, rng: np.random.Generator) -> None:
    cw = cfg.crossing_width_m
    for junction in road_map.intersections:
        p = cfg.crossing_prob if len(junction.arms) > 2 else cfg.crossing_prob / 3
        for road_id, at_end in junction.arms:
            if rng.random() >= p:
                continue
            road = road_map.roads[road_id]
            s = road.s_end - 0.5 - cw / 2 if at_end else road.s_start + 0.5 + cw / 2
            _add_crossing(road_map, road, s, cw, junction.id)
    for road in road_map.roads:
        if road.s_end - road.s_start > 80.0 and rng.random() < cfg.midblock_crossing_prob:
            _add_crossing(road_map, road, 0.5 * (road.s_start + road.s_end), cw, -1)


def _add_crossing(road_map: RoadMap, road: Road, s: float, cw: float, junction_id: int) -> None:
    h = road.half_width_m
    road_map.crossings.append(
        Crossing(
            id=len(road_map.crossings),
            road_id=road.id,
            s_m=s,
            width_m=cw,
            polygon=_cross_section(road, s, -h, h, cw),
            intersection_id=junction_id,
        )
    )


def _stop_lines(road_map: RoadMap, cfg: RoadMapConfig) -> None:
    """A stop bar before every zebra (both directions mid-block) and at every junction mouth."""
    by_arm = {
        (c.road_id, c.intersection_id): c for c in road_map.crossings if c.intersection_id >= 0
    }
    for junction in road_map.intersections:
        for road_id, at_end in junction.arms:
            road = road_map.roads[road_id]
            crossing = by_arm.get((road_id, junction.id))
            if crossing is not None:
                s = crossing.s_m - (crossing.width_m / 2 + STOP_GAP_M) * (1 if at_end else -1)
            else:
                s = road.s_end - STOP_GAP_M if at_end else road.s_start + STOP_GAP_M
            direction = 1 if at_end else -1
            _add_stop_line(
                road_map, road, s, direction, crossing.id if crossing else -1, junction.id
            )
    for crossing in road_map.crossings:
        if crossing.intersection_id < 0:
            road = road_map.roads[crossing.road_id]
            for direction in (1, -1):
                s = crossing.s_m - direction * (crossing.width_m / 2 + STOP_GAP_M)
                _add_stop_line(road_map, road, s, direction, crossing.id, -1)


def _add_stop_line(
    road_map: RoadMap, road: Road, s: float, direction: int, crossing_id: int, junction_id: int
) -> None:
    lane_ids = road.lanes_fwd if direction > 0 else road.lanes_bwd
    half = road.lanes_per_direction * road.lane_width_m
    polygon = _cross_section(road, s, 0.0, -direction * half, STOP_DEPTH_M)
    s_by_lane: dict[int, float] = {}
    for lid in lane_ids:
        lane = road_map.lanes[lid]
        d = road.lane_offset_m(lane.index, direction)
        point = road.reference.interpolate(s) + d * road.reference.normal(s)
        s_by_lane[lid] = float(lane.centerline.project(point[None])[0][0])
    road_map.stop_lines.append(
        StopLine(
            len(road_map.stop_lines), polygon, list(lane_ids), s_by_lane, crossing_id, junction_id
        )
    )


def _pedestrian_network(road_map: RoadMap) -> None:
    """Sidewalk stretches between crossings, zebra edges across roads, corner edges."""
    nodes: list[np.ndarray] = []
    key_to_node: dict[tuple[int, int, str], int] = {}
    edges: list[PedEdge] = []

    def add_edge(
        path: np.ndarray,
        a: int,
        b: int,
        crossing_id: int = -1,
        road_id: int = -1,
        side: int = 0,
        s_range: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        line = Polyline.from_points(path)
        edges.append(PedEdge(len(edges), line, a, b, crossing_id, road_id, side, s_range))

    for road in road_map.roads:
        ref = road.reference
        d_mid = road.half_width_m + road.sidewalk_width_m / 2
        stops = [(road.s_start, "start")]
        stops += sorted((c.s_m, f"x{c.id}") for c in road_map.crossings if c.road_id == road.id)
        stops.append((road.s_end, "end"))
        for side in (1, -1):
            ids = []
            for s, tag in stops:
                key_to_node[(road.id, side, tag)] = len(nodes)
                ids.append(len(nodes))
                nodes.append(ref.interpolate(s) + side * d_mid * ref.normal(s))
            for (s0, _), (s1, _), a, b in zip(
                stops[:-1], stops[1:], ids[:-1], ids[1:], strict=True
            ):
                path = ref.slice(s0, s1).offset(side * d_mid).xy
                add_edge(path, a, b, road_id=road.id, side=side, s_range=(s0, s1))
        for c in (c for c in road_map.crossings if c.road_id == road.id):
            a, b = key_to_node[(road.id, 1, f"x{c.id}")], key_to_node[(road.id, -1, f"x{c.id}")]
            add_edge(np.stack([nodes[a], nodes[b]]), a, b, c.id, road_id=road.id)
    for junction in road_map.intersections:
        arms = junction.arms
        for k, kerb in enumerate(junction.corner_kerbs):
            (ra, ea), (rb, eb) = arms[k], arms[(k + 1) % len(arms)]
            a = key_to_node[(ra, -1 if ea else 1, "end" if ea else "start")]
            b = key_to_node[(rb, 1 if eb else -1, "end" if eb else "start")]
            sw = road_map.roads[ra].sidewalk_width_m
            mid = LineString(kerb).offset_curve(-sw / 2, join_style="round")
            pts = np.asarray(mid.coords) if mid.geom_type == "LineString" else kerb
            add_edge(np.concatenate([[nodes[a]], pts[1:-1], [nodes[b]]]), a, b)
    road_map.ped_nodes = np.asarray(nodes)
    road_map.ped_edges = edges


def _parking(road_map: RoadMap) -> None:
    crossing_s: dict[int, list[float]] = {}
    for c in road_map.crossings:
        crossing_s.setdefault(c.road_id, []).append(c.s_m)
    for road in road_map.roads:
        if road.parking_width_m <= 0:
            continue
        d = road.lanes_per_direction * road.lane_width_m + road.parking_width_m / 2
        for s in np.arange(road.s_start + 4.0, road.s_end - 4.0, PARKING_PITCH_M):
            if any(abs(s - cs) < PARKING_CLEARANCE_M for cs in crossing_s.get(road.id, [])):
                continue
            yaw = float(road.reference.heading(s))
            for side in (1, -1):
                center = road.reference.interpolate(s) + side * d * road.reference.normal(s)
                heading = yaw if side < 0 else float(np.angle(np.exp(1j * (yaw + np.pi))))
                road_map.parking_spots.append(ParkingSpot(center, heading, road.id))
