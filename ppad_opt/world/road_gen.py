"""Procedural road network: a jittered grid of junctions joined by straight and curved roads.

The generator decides the topology and the road cross-sections; `junction_gen` builds the
intersections (connectors, outlines, corners) and `road_features` the crossings, stop lines,
sidewalks, pedestrian network, markings and parking spots.
"""

from collections import deque

import numpy as np
from shapely.geometry import Polygon

from ppad_opt.world.junction_gen import Arm, arm_trim_distances, build_junction
from ppad_opt.world.polyline import Polyline, bezier, unit
from ppad_opt.world.road_features import add_road_features
from ppad_opt.world.road_map import Lane, LaneKind, Road, RoadMap
from ppad_opt.world.world_config import RoadMapConfig

# canvas_edge [w, h] of the four nuScenes maps (devkit map expansion, world_facts.md §6)
CANVAS_EDGE: dict[str, tuple[float, float]] = {
    "boston-seaport": (2979.5, 2118.1),
    "singapore-onenorth": (1585.6, 2025.0),
    "singapore-hollandvillage": (2808.3, 2922.9),
    "singapore-queenstown": (3228.6, 3687.1),
}


MIN_ROAD_LENGTH_M = 25.0  # road segment between junction mouths, room for zebras and stops
MAX_ATTEMPTS = 50


MIN_ARM_ANGLE_DEG = 50.0  # roads meeting at a sharper angle overlap before the junction


class _BadLayout(Exception):
    """A drawn layout that cannot be built into clean junctions; draw again."""


def generate_road_map(cfg: RoadMapConfig, location: str, rng: np.random.Generator) -> RoadMap:
    """Generate a complete road map for `location` (a nuScenes map name).

    A layout whose junctions leave a road shorter than MIN_ROAD_LENGTH_M, meet at less than
    MIN_ARM_ANGLE_DEG or give an invalid junction outline is drawn again from the same
    generator (so the result stays a pure function of the rng state).
    """
    if location not in CANVAS_EDGE:
        raise ValueError(f"location: expected one of {sorted(CANVAS_EDGE)}, got {location!r}")
    for _ in range(MAX_ATTEMPTS):
        try:
            return _generate(cfg, location, rng)
        except _BadLayout:
            continue
    raise ValueError(
        f"road_map: no clean layout (roads >= {MIN_ROAD_LENGTH_M} m, arms >= "
        f"{MIN_ARM_ANGLE_DEG} deg apart) in {MAX_ATTEMPTS} attempts; "
        f"increase spacing_m (now {cfg.spacing_m}) or reduce jitter_m/curve_angle_deg"
    )


def _generate(cfg: RoadMapConfig, location: str, rng: np.random.Generator) -> RoadMap:
    nodes = _grid_nodes(cfg, rng)
    edges, lanes_per_edge = _grid_edges(cfg, rng)
    references = [_reference(nodes[a], nodes[b], cfg, rng) for a, b in edges]

    roads: list[Road] = []
    for rid, ((a, b), ref, n_lanes) in enumerate(
        zip(edges, references, lanes_per_edge, strict=True)
    ):
        roads.append(
            Road(
                id=rid,
                reference=ref,
                s_start=0.0,
                s_end=ref.length,
                node_start=a,
                node_end=b,
                lane_width_m=float(rng.uniform(*cfg.lane_width_m)),
                lanes_per_direction=n_lanes,
                parking_width_m=cfg.parking_width_m if rng.random() < cfg.parking_prob else 0.0,
                sidewalk_width_m=cfg.sidewalk_width_m,
            )
        )

    arms_at = _arms_per_node(roads, len(nodes))
    for arms in arms_at.values():
        yaws = np.array([a.outward_yaw for a in arms])
        gaps = np.diff(np.concatenate([yaws, yaws[:1] + 2 * np.pi]))
        if np.rad2deg(gaps.min()) < MIN_ARM_ANGLE_DEG:
            raise _BadLayout
    for arms in arms_at.values():
        for arm, trim in zip(arms, arm_trim_distances(arms, cfg), strict=True):
            road = roads[arm.road_id]
            if arm.at_end:
                road.s_end = road.reference.length - trim
            else:
                road.s_start = trim
    if any(road.s_end - road.s_start < MIN_ROAD_LENGTH_M for road in roads):
        raise _BadLayout

    lanes: list[Lane] = []
    for road in roads:
        speed = float(rng.uniform(*cfg.speed_limit_mps))
        _add_road_lanes(road, lanes, speed)

    intersections = [
        build_junction(node, nodes[node], arms_at[node], roads, lanes, cfg)
        for node in range(len(nodes))
    ]
    if not all(Polygon(j.polygon).is_valid for j in intersections):
        raise _BadLayout
    road_map = RoadMap(
        location=location,
        canvas_edge=CANVAS_EDGE[location],
        roads=roads,
        lanes=lanes,
        intersections=intersections,
    )
    add_road_features(road_map, cfg, rng)
    return road_map


def _grid_nodes(cfg: RoadMapConfig, rng: np.random.Generator) -> np.ndarray:
    """(nx * ny, 2) junction positions; node id = i * ny + j for column i, row j."""
    nx, ny = cfg.grid
    xs = cfg.origin_m[0] + np.concatenate([[0.0], np.cumsum(rng.uniform(*cfg.spacing_m, nx - 1))])
    ys = cfg.origin_m[1] + np.concatenate([[0.0], np.cumsum(rng.uniform(*cfg.spacing_m, ny - 1))])
    grid = np.array([[x, y] for x in xs for y in ys])
    return grid + rng.uniform(-cfg.jitter_m, cfg.jitter_m, grid.shape)


def _grid_edges(
    cfg: RoadMapConfig, rng: np.random.Generator
) -> tuple[list[tuple[int, int]], list[int]]:
    """Grid edges minus a random connected-preserving subset; lanes per direction per edge."""
    nx, ny = cfg.grid
    arterial_col = rng.random(nx) < cfg.arterial_prob
    arterial_row = rng.random(ny) < cfg.arterial_prob
    edges: list[tuple[int, int]] = []
    lanes: list[int] = []
    interior: list[int] = []
    for i in range(nx):
        for j in range(ny):
            if i + 1 < nx:
                edges.append((i * ny + j, (i + 1) * ny + j))
                lanes.append(2 if arterial_row[j] else 1)
                if 0 < j < ny - 1:
                    interior.append(len(edges) - 1)
            if j + 1 < ny:
                edges.append((i * ny + j, i * ny + j + 1))
                lanes.append(2 if arterial_col[i] else 1)
                if 0 < i < nx - 1:
                    interior.append(len(edges) - 1)
    keep = np.ones(len(edges), dtype=bool)
    for e in rng.permutation(interior):
        if rng.random() >= cfg.drop_edge_prob:
            continue
        keep[e] = False
        if not _ok_topology([ed for ed, k in zip(edges, keep, strict=True) if k], nx * ny):
            keep[e] = True
    return (
        [ed for ed, k in zip(edges, keep, strict=True) if k],
        [n for n, k in zip(lanes, keep, strict=True) if k],
    )


def _ok_topology(edges: list[tuple[int, int]], n_nodes: int) -> bool:
    """Connected, and every node keeps at least 2 roads (no dead ends)."""
    adj: dict[int, list[int]] = {n: [] for n in range(n_nodes)}
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    if any(len(v) < 2 for v in adj.values()):
        return False
    seen, queue = {0}, deque([0])
    while queue:
        for m in adj[queue.popleft()]:
            if m not in seen:
                seen.add(m)
                queue.append(m)
    return len(seen) == n_nodes


def _reference(
    a: np.ndarray, b: np.ndarray, cfg: RoadMapConfig, rng: np.random.Generator
) -> Polyline:
    """Road reference line from junction a to b: straight, or a C/S bend, every 0.5 m."""
    chord = b - a
    length = float(np.linalg.norm(chord))
    yaw = float(np.arctan2(chord[1], chord[0]))
    if rng.random() < cfg.curve_prob:
        theta = np.deg2rad(rng.uniform(*cfg.curve_angle_deg)) * rng.choice([-1.0, 1.0])
        end_theta = -theta if rng.random() < 0.6 else theta  # C bend or S bend
        c0 = a + length / 3 * unit(yaw + theta)
        c1 = b - length / 3 * unit(yaw + end_theta)
        pts = bezier(a, c0, c1, b, 400)
    else:
        pts = np.stack([a, b])
    return Polyline.from_points(pts).resample(0.5)


def _arms_per_node(roads: list[Road], n_nodes: int) -> dict[int, list[Arm]]:
    """Arms of every junction sorted counter-clockwise by their outward heading."""
    arms: dict[int, list[Arm]] = {n: [] for n in range(n_nodes)}
    for road in roads:
        ref = road.reference
        h0 = float(ref.heading(0.0))
        h1 = float(ref.heading(ref.length)) + np.pi
        arms[road.node_start].append(Arm(road.id, False, h0, road.half_width_m))
        arms[road.node_end].append(
            Arm(road.id, True, float(np.arctan2(np.sin(h1), np.cos(h1))), road.half_width_m)
        )
    return {n: sorted(v, key=lambda arm: arm.outward_yaw) for n, v in arms.items()}


def _add_road_lanes(road: Road, lanes: list[Lane], speed_limit_mps: float) -> None:
    """Create the road's lanes (curb-side first) in both directions, with neighbours."""
    base = road.reference.slice(road.s_start, road.s_end)
    for direction in (1, -1):
        ids = []
        for index in range(road.lanes_per_direction):
            line = base.offset(road.lane_offset_m(index, direction))
            if direction < 0:
                line = line.reversed()
            lane = Lane(
                id=len(lanes),
                kind=LaneKind.ROAD,
                centerline=line,
                width_m=road.lane_width_m,
                speed_limit_mps=speed_limit_mps,
                road_id=road.id,
                direction=direction,
                index=index,
            )
            lanes.append(lane)
            ids.append(lane.id)
        for k, lid in enumerate(ids):
            lanes[lid].right_id = ids[k - 1] if k > 0 else None
            lanes[lid].left_id = ids[k + 1] if k + 1 < len(ids) else None
        if direction > 0:
            road.lanes_fwd = ids
        else:
            road.lanes_bwd = ids
