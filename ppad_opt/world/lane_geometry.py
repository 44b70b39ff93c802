"""Per-lane lookup tables for the simulator: poses, curvature speed limits, stop points.

Interpolating precomputed arrays keeps the per-step cost of ~150 agents small, and smooth
headings (interpolated between vertices) give the ego a clean yaw rate for the CAN bus.
"""

import math
from bisect import bisect_left
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

from ppad_opt.world.polyline import interp_scalar
from ppad_opt.world.road_map import LaneKind, RoadMap

CURVE_SPEED_FLOOR_MPS = 3.0
CURVE_GRID_M = 2.0


@dataclass(frozen=True)
class LaneGeom:
    """Arrays along one lane's centreline: s [m], x, y [m], yaw (unwrapped) [rad], kappa [1/m]."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    kappa: np.ndarray
    length: float
    grid_s: np.ndarray  # (G,) every CURVE_GRID_M
    reach_v2: np.ndarray  # (G,) suffix min over k >= g of vc(s_k)^2 + 2 b s_k [m^2/s^2]

    @cached_property
    def _lists(self) -> tuple[list[float], ...]:
        return (self.s.tolist(), self.x.tolist(), self.y.tolist(), self.yaw.tolist(),
                self.grid_s.tolist(), self.reach_v2.tolist())  # fmt: skip

    def pose(self, s: float, d: float = 0.0) -> tuple[float, float, float]:
        """(x, y, yaw) at arc length s with lateral offset d (left positive)."""
        ss, xs, ys, yaws = self._lists[:4]
        x, y, yaw = interp_scalar(s, ss, xs), interp_scalar(s, ss, ys), interp_scalar(s, ss, yaws)
        if d != 0.0:
            x -= d * math.sin(yaw)
            y += d * math.cos(yaw)
        return x, y, yaw

    def reachable_speed2(self, s_from: float, offset_m: float, decel: float) -> float:
        """Max squared speed [m^2/s^2] now, offset_m before this lane's s = 0, that still
        allows braking (at `decel`, the one the table was built with) to every curve speed
        limit on the lane beyond s_from."""
        grid, reach = self._lists[4], self._lists[5]
        g = bisect_left(grid, s_from)
        if g >= len(grid):
            return float("inf")
        return reach[g] + 2.0 * decel * offset_m


@dataclass(frozen=True)
class LaneCrossing:
    """A zebra that a lane traverses between arc lengths s_enter < s_exit."""

    crossing_id: int
    s_enter: float
    s_exit: float


class LaneTables:
    """All lookup tables of a road map, built once per map."""

    def __init__(self, road_map: RoadMap, max_lat_accel: float, decel: float) -> None:
        self.decel = decel
        self.geom: list[LaneGeom] = [
            _lane_geom(lane.centerline.xy, max_lat_accel, decel) for lane in road_map.lanes
        ]
        self.lane_offset: dict[int, float] = {}
        for lane in road_map.lanes:
            if lane.kind is LaneKind.ROAD:
                road = road_map.roads[lane.road_id]
                self.lane_offset[lane.id] = road.lane_offset_m(lane.index, lane.direction)
        self.junction_stop_s: dict[int, float] = {}
        for line in road_map.stop_lines:
            if line.intersection_id >= 0:
                for lid, s in line.s_m.items():
                    self.junction_stop_s[lid] = s
        self.siblings = _sibling_connectors(road_map)
        self.crossings: dict[int, list[LaneCrossing]] = {}
        polys = {c.id: Polygon(c.polygon) for c in road_map.crossings}
        by_road: dict[int, list[int]] = {}
        for c in road_map.crossings:
            by_road.setdefault(c.road_id, []).append(c.id)
        for lane in road_map.lanes:
            if lane.kind is not LaneKind.ROAD:
                continue
            found = []
            line = LineString(lane.centerline.xy)
            for cid in by_road.get(lane.road_id, []):
                part = line.intersection(polys[cid])
                if part.is_empty:
                    continue
                s_vals = [line.project(Point(c)) for g in _parts(part) for c in _ends(g)]
                found.append(LaneCrossing(cid, min(s_vals), max(s_vals)))
            self.crossings[lane.id] = sorted(found, key=lambda c: c.s_enter)


def _parts(geom: BaseGeometry) -> list[BaseGeometry]:
    return list(geom.geoms) if hasattr(geom, "geoms") else [geom]


def _ends(geom: BaseGeometry) -> list[tuple[float, ...]]:
    """First and last vertex of a (clipped) line piece."""
    coords = list(geom.coords)
    return [coords[0], coords[-1]]


def _lane_geom(xy: np.ndarray, max_lat_accel: float, decel: float) -> LaneGeom:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.gradient(xy, s, axis=0)
    yaw = np.unwrap(np.arctan2(t[:, 1], t[:, 0]))
    kappa = np.gradient(yaw, s) if len(s) > 2 else np.zeros_like(s)
    # smooth curvature over ~3 m so that speed limits do not chatter
    k = max(1, round(3.0 / max(float(np.mean(seg)), 1e-3)))
    if len(kappa) > k:
        kappa = np.convolve(kappa, np.ones(k) / k, mode="same")
    grid = np.arange(0.0, s[-1], CURVE_GRID_M)
    k_abs = np.abs(np.interp(grid, s, kappa))
    vc = np.maximum(np.sqrt(max_lat_accel / np.maximum(k_abs, 1e-4)), CURVE_SPEED_FLOOR_MPS)
    g = vc**2 + 2.0 * decel * grid
    reach = np.minimum.accumulate(g[::-1])[::-1]
    return LaneGeom(s, xy[:, 0].copy(), xy[:, 1].copy(), yaw, kappa, float(s[-1]), grid, reach)


SIBLING_CLEAR_M = 2.6  # connectors leaving one lane overlap until their centres are this apart


def _sibling_connectors(road_map: RoadMap) -> dict[int, list[tuple[int, float]]]:
    """connector -> [(sibling, s_sep)]: connectors leaving the same lane, and the arc length
    [m] up to which a vehicle on the sibling still overlaps this one's path."""
    out: dict[int, list[tuple[int, float]]] = {}
    for lane in road_map.lanes:
        conns = [c for c in lane.successors if road_map.lanes[c].kind is LaneKind.CONNECTOR]
        for a in conns:
            line_a = road_map.lanes[a].centerline
            for b in conns:
                if a == b:
                    continue
                line_b = road_map.lanes[b].centerline
                _, d = line_b.project(line_a.xy)
                apart = np.nonzero(np.abs(d) > SIBLING_CLEAR_M)[0]
                s_sep = float(line_a.s[apart[0]]) if len(apart) else line_a.length
                out.setdefault(a, []).append((b, s_sep))
    return out
