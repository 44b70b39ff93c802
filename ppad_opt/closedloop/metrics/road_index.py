"""The map as the closed-loop metrics see it: the drivable area, lanes as areas, junctions.

A lane area is its centreline (in the driving direction) buffered by half its width with flat
ends, so consecutive lanes abut; a junction connector is a lane area flagged `is_connector`.
This is nuPlan's `LANE` / `LANE_CONNECTOR` layers (polygon + baseline path + speed limit +
outgoing edges) and its `DRIVABLE_AREA` / `INTERSECTION` layers, which the nuPlan metrics
query through `AbstractMap` (nuplan-devkit `planning/metrics/utils/route_extractor.py`).

`RoadIndex.from_road_map` reads a world `RoadMap`: its lanes and connectors, its intersection
outlines, and the drivable area the world exports (`drivable_area_polygons`: the union of
every road outline and every intersection outline, so junctions are drivable). All
coordinates are map-frame metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from ppad_opt.world.drivable_area import drivable_area_polygons
from ppad_opt.world.road_map import LaneKind, RoadMap

__all__ = ["LaneArea", "RoadIndex"]


@dataclass(frozen=True, eq=False)
class LaneArea:
    """One lane or junction connector.

    polygon: its area [m]; centerline_xy: (P >= 2, 2) [m] in the driving direction;
    speed_limit_mps: [m/s]; is_connector: a junction connector (nuPlan `LaneConnector`);
    successors: indices (into `RoadIndex.lanes`) of the lanes it leads into.
    """

    polygon: Polygon
    centerline_xy: np.ndarray
    speed_limit_mps: float
    is_connector: bool = False
    successors: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        xy = self.centerline_xy
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 2:
            raise ValueError(f"LaneArea.centerline_xy: expected (P >= 2, 2), got {xy.shape}")
        if not self.speed_limit_mps > 0:
            raise ValueError(f"LaneArea.speed_limit_mps: expected > 0, got {self.speed_limit_mps}")

    @staticmethod
    def from_centerline(
        centerline_xy: np.ndarray,
        width_m: float,
        speed_limit_mps: float,
        is_connector: bool = False,
        successors: tuple[int, ...] = (),
    ) -> LaneArea:
        """The lane of a (P, 2) centreline [m] buffered by width_m / 2 with flat ends."""
        xy = np.asarray(centerline_xy, dtype=np.float64)
        polygon = LineString(xy).buffer(width_m / 2.0, cap_style="flat")
        return LaneArea(polygon, xy, float(speed_limit_mps), is_connector, tuple(successors))


@dataclass(frozen=True, eq=False)
class RoadIndex:
    """drivable: the drivable area (Polygon or MultiPolygon) [m], expected to cover every lane;
    lanes: the lane areas (a lane is named by its index here); junctions: intersection
    outlines [m]."""

    drivable: BaseGeometry
    lanes: tuple[LaneArea, ...]
    junctions: tuple[Polygon, ...] = ()
    _tree: shapely.STRtree = field(init=False, repr=False)
    _lines: np.ndarray = field(init=False, repr=False)
    _predecessors: tuple[frozenset[int], ...] = field(init=False, repr=False)
    _junction_union: BaseGeometry = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.lanes)
        preds: list[set[int]] = [set() for _ in range(n)]
        for i, lane in enumerate(self.lanes):
            for j in lane.successors:
                if not 0 <= j < n:
                    raise ValueError(f"RoadIndex: lane {i} has successor {j}, not in [0, {n})")
                preds[j].add(i)
        shapely.prepare(self.drivable)
        lines = np.array([LineString(lane.centerline_xy) for lane in self.lanes], dtype=object)
        junction_union = shapely.unary_union(list(self.junctions))
        shapely.prepare(junction_union)
        object.__setattr__(self, "_tree", shapely.STRtree([lane.polygon for lane in self.lanes]))
        object.__setattr__(self, "_lines", lines)
        object.__setattr__(self, "_predecessors", tuple(frozenset(p) for p in preds))
        object.__setattr__(self, "_junction_union", junction_union)

    @staticmethod
    def from_road_map(road_map: RoadMap) -> RoadIndex:
        """The index of a world map (module docstring): lanes in `road_map.lanes` order."""
        index = {lane.id: k for k, lane in enumerate(road_map.lanes)}
        lanes = tuple(
            LaneArea.from_centerline(
                lane.centerline.xy,
                lane.width_m,
                lane.speed_limit_mps,
                is_connector=lane.kind is LaneKind.CONNECTOR,
                successors=tuple(index[s] for s in lane.successors if s in index),
            )
            for lane in road_map.lanes
        )
        drivable = shapely.unary_union(drivable_area_polygons(road_map))
        junctions = tuple(Polygon(j.polygon).buffer(0) for j in road_map.intersections)
        return RoadIndex(drivable, lanes, junctions)

    @property
    def is_connector(self) -> np.ndarray:
        """(L,) bool: lane k is a junction connector."""
        return np.array([lane.is_connector for lane in self.lanes], dtype=bool)

    def successors(self, lane: int) -> frozenset[int]:
        """The lanes `lane` leads into (nuPlan `outgoing_edges`)."""
        return frozenset(self.lanes[lane].successors)

    def predecessors(self, lane: int) -> frozenset[int]:
        """The lanes that lead into `lane` (nuPlan `incoming_edges`)."""
        return self._predecessors[lane]

    def lane_membership(self, xy: np.ndarray) -> np.ndarray:
        """(M, L) bool: point m lies inside lane l's area; xy (M, 2) [m]."""
        pts = shapely.points(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        out = np.zeros((len(pts), len(self.lanes)), dtype=bool)
        if len(self.lanes) and len(pts):
            point_idx, lane_idx = self._tree.query(pts, predicate="within")
            out[point_idx, lane_idx] = True
        return out

    def outside_distance(self, xy: np.ndarray) -> np.ndarray:
        """(M,) distance [m] of points (M, 2) to the drivable area, 0 inside it."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(xy.shape[0])
        outside = ~shapely.contains_xy(self.drivable, xy[:, 0], xy[:, 1])
        if outside.any():
            out[outside] = shapely.distance(self.drivable, shapely.points(xy[outside]))
        return out

    def lane_distance(self, lane: int, xy: np.ndarray) -> np.ndarray:
        """(M,) distance [m] of points (M, 2) to lane `lane`'s area, 0 inside it."""
        pts = shapely.points(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        return np.asarray(shapely.distance(self.lanes[lane].polygon, pts), dtype=np.float64)

    def in_junction(self, xy: np.ndarray) -> np.ndarray:
        """(M,) bool: points (M, 2) [m] inside an intersection outline."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if not self.junctions:
            return np.zeros(xy.shape[0], dtype=bool)
        return np.asarray(shapely.contains_xy(self._junction_union, xy[:, 0], xy[:, 1]))

    def arc_length(self, lane: int, xy: np.ndarray) -> np.ndarray:
        """(M,) arc length [m] along lane `lane`'s centreline of the projections of (M, 2)
        points (nuPlan `get_distance_of_closest_baseline_point_to_its_start`)."""
        pts = shapely.points(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        return np.asarray(shapely.line_locate_point(self._lines[lane], pts), dtype=np.float64)
