"""Vectorised map elements around a keyframe (VAD / MapTR `VectorizedLocalMap` recipe).

In the patch of `map_patch_forward_m` (y) x `map_patch_lateral_m` (x) centred on the LiDAR:
- divider: `road_divider` + `lane_divider` lines clipped to the patch;
- ped_crossing: rings of the union of `ped_crossing` polygons, clipped to the patch enlarged
  by `crossing_expand_m`;
- boundary: rings of the union of `road_segment` and `lane` polygons, clipped to the patch
  shrunk by `boundary_shrink_m`;
exterior rings clockwise, interior rings counter-clockwise, clipped pieces line-merged, each
element resampled to `map_points` points uniformly by arc length and clamped to the patch.

The patch frame is VAD's: the map rotated by the LiDAR's yaw about its position, i.e. the
planning frame projected on the ground plane (roll and pitch ignored). Records come from the
devkit's `NuScenesMap`; their shapely geometry is built once per map (`MapGeometry`) and
queried per keyframe with STRtrees, instead of the devkit's per-record loop over the whole map
in `get_map_geom` (which `tests/data/test_map_vectors.py` compares against).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from nuscenes.map_expansion.map_api import NuScenesMap, NuScenesMapExplorer
from shapely import ops
from shapely.geometry import LinearRing, LineString, Polygon, box
from shapely.geometry.base import BaseGeometry

from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.types import MapClass, MapVectors

__all__ = [
    "DIVIDER_LAYERS",
    "SURFACE_LAYERS",
    "MapGeometry",
    "line_parts",
    "patch_pose",
    "resample_polyline",
    "vectorise",
]

DIVIDER_LAYERS: tuple[str, ...] = ("road_divider", "lane_divider")
SURFACE_LAYERS: tuple[str, ...] = ("road_segment", "lane")


def resample_polyline(coords: np.ndarray, num_points: int) -> np.ndarray:
    """(K, 2) polyline -> (num_points, 2) points uniformly spaced in arc length.

    The first and last points are kept; a closed ring stays closed. A polyline of zero length
    gives its first point repeated.
    """
    pts = np.asarray(coords, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0.0:
        return np.repeat(pts[:1], num_points, axis=0)
    target = np.linspace(0.0, s[-1], num_points)
    return np.stack([np.interp(target, s, pts[:, 0]), np.interp(target, s, pts[:, 1])], axis=-1)


def line_parts(geom: BaseGeometry) -> list[LineString]:
    """The non-empty LineStrings of a (multi-part) geometry; points and polygons are dropped."""
    if geom.is_empty:
        return []
    if isinstance(geom, LineString):
        return [geom] if geom.length > 0 else []
    if hasattr(geom, "geoms"):
        return [part for g in geom.geoms for part in line_parts(g)]
    return []


def _polygons(geoms: Iterable[BaseGeometry]) -> list[Polygon]:
    out: list[Polygon] = []
    for g in geoms:
        if isinstance(g, Polygon) and not g.is_empty:
            out.append(g)
        elif hasattr(g, "geoms"):
            out.extend(_polygons(g.geoms))
    return out


def _ring_lines(polygons: Sequence[BaseGeometry], clip: Polygon, grid_m: float) -> list[LineString]:
    """Rings of the union of `polygons`, oriented as VAD does, clipped and line-merged.

    The union is computed on a `grid_m` grid (GEOS snap rounding): polygons that share an
    edge up to rounding noise (a T-junction vertex 1e-15 m off its neighbour's edge) merge,
    instead of leaving a sliver that splits the boundary depending on float noise.
    """
    union = shapely.unary_union(_polygons(polygons), grid_size=grid_m)
    out: list[LineString] = []
    for poly in _polygons([union]):
        rings = [(poly.exterior, False)] + [(r, True) for r in poly.interiors]
        for ring, want_ccw in rings:
            lr = LinearRing(ring.coords)
            if lr.is_ccw != want_ccw:
                lr = LinearRing(list(lr.coords)[::-1])
            pieces = line_parts(lr.intersection(clip))
            if len(pieces) > 1:  # rejoin the pieces cut at the ring's start vertex
                pieces = line_parts(ops.linemerge(pieces))
            out.extend(pieces)
    return out


def vectorise(
    dividers: Sequence[BaseGeometry],
    crossings: Sequence[BaseGeometry],
    surfaces: Sequence[BaseGeometry],
    cfg: ConvertConfig,
) -> MapVectors:
    """MapVectors from geometry already clipped to the patch and in the patch frame [m].

    dividers: lines; crossings: ped_crossing polygons; surfaces: road_segment and lane
    polygons (any order). Output order: dividers, crossings, boundaries.
    """
    hx, hy = cfg.map_patch_lateral_m / 2.0, cfg.map_patch_forward_m / 2.0
    e, s = cfg.crossing_expand_m, cfg.boundary_shrink_m
    lines: list[tuple[LineString, MapClass]] = []
    lines += [(g, MapClass.DIVIDER) for d in dividers for g in line_parts(d)]
    lines += [
        (g, MapClass.PED_CROSSING)
        for g in _ring_lines(crossings, box(-hx - e, -hy - e, hx + e, hy + e), cfg.map_grid_m)
    ]
    lines += [
        (g, MapClass.BOUNDARY)
        for g in _ring_lines(surfaces, box(-hx + s, -hy + s, hx - s, hy - s), cfg.map_grid_m)
    ]
    points = np.zeros((len(lines), cfg.map_points, 2))
    for i, (line, _) in enumerate(lines):
        points[i] = resample_polyline(np.asarray(line.coords)[:, :2], cfg.map_points)
    points[..., 0] = np.clip(points[..., 0], -hx, hx)
    points[..., 1] = np.clip(points[..., 1], -hy, hy)
    label = np.array([int(c) for _, c in lines], dtype=np.int64)
    return MapVectors(points_m=points, label=label)


def patch_pose(global_from_lidar: np.ndarray) -> tuple[float, float, float]:
    """Patch centre x, y [m] and angle [rad] (yaw of the LiDAR x axis) in the map frame."""
    R = global_from_lidar
    return float(R[0, 3]), float(R[1, 3]), math.atan2(R[1, 0], R[0, 0])


@dataclass(frozen=True)
class _Layer:
    geoms: np.ndarray  # (G,) shapely geometries, in devkit record order
    tree: shapely.STRtree

    @staticmethod
    def of(geoms: list[BaseGeometry]) -> _Layer:
        arr = np.empty(len(geoms), dtype=object)
        arr[:] = geoms
        return _Layer(arr, shapely.STRtree(arr))

    def clip(self, patch: Polygon, to_patch: np.ndarray) -> list[BaseGeometry]:
        """Geometries intersecting `patch`, clipped to it, moved by the (2, 3) affine map."""
        idx = np.sort(self.tree.query(patch, predicate="intersects"))
        if idx.size == 0:
            return []
        clipped = shapely.intersection(self.geoms[idx], patch)
        clipped = clipped[~shapely.is_empty(clipped)]
        A, b = to_patch[:, :2], to_patch[:, 2]
        moved = shapely.transform(clipped, lambda xy: xy @ A.T + b)
        return list(moved)


@dataclass(frozen=True)
class MapGeometry:
    """Shapely geometry of the map layers the vectoriser needs, with one STRtree per class."""

    location: str
    dividers: _Layer
    crossings: _Layer
    surfaces: _Layer

    @staticmethod
    def from_map(nmap: NuScenesMap) -> MapGeometry:
        """Build the geometry of every divider, crossing, road segment and lane once.

        As in the devkit's `get_map_geom`: lines without nodes are skipped, and so are
        invalid polygons.
        """
        explorer = nmap.explorer
        lines: list[BaseGeometry] = []
        for layer in DIVIDER_LAYERS:
            for record in getattr(nmap, layer):
                line = explorer.extract_line(record["line_token"])
                if not line.is_empty:
                    lines.append(line)

        def polygons(layer: str) -> list[BaseGeometry]:
            out = []
            for record in getattr(nmap, layer):
                poly = explorer.extract_polygon(record["polygon_token"])
                if poly.is_valid:
                    out.append(poly)
            return out

        surfaces = [g for layer in SURFACE_LAYERS for g in polygons(layer)]
        return MapGeometry(
            location=nmap.map_name,
            dividers=_Layer.of(lines),
            crossings=_Layer.of(polygons("ped_crossing")),
            surfaces=_Layer.of(surfaces),
        )

    def vectors(self, global_from_lidar: np.ndarray, cfg: ConvertConfig) -> MapVectors:
        """MapVectors around the LiDAR pose `global_from_lidar` (4, 4), in its planning frame."""
        cx, cy, yaw = patch_pose(global_from_lidar)
        c, s = math.cos(yaw), math.sin(yaw)
        patch_box = (cx, cy, cfg.map_patch_forward_m, cfg.map_patch_lateral_m)
        patch = NuScenesMapExplorer.get_patch_coord(patch_box, math.degrees(yaw))
        # patch frame p' = R(-yaw) (p - c)
        to_patch = np.array([[c, s, -(c * cx + s * cy)], [-s, c, s * cx - c * cy]])
        return vectorise(
            self.dividers.clip(patch, to_patch),
            self.crossings.clip(patch, to_patch),
            self.surfaces.clip(patch, to_patch),
            cfg,
        )
