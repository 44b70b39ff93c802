"""The drivable area of a RoadMap: its outline polygons and the `map` table's mask raster.

`drivable_area_polygons` is the union of every road and junction outline (city blocks are
holes), the `drivable_area` layer of the map expansion; `drivable_mask` rasterises it at the
devkit MapMask's native 0.1 m per pixel. `valid_parts` repairs self-intersecting outlines
(make_valid) and drops slivers, for every area layer of the expansion.
"""

from typing import Any

import cv2
import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from ppad_opt.world.road_map import RoadMap

__all__ = [
    "MASK_MARGIN_M",
    "MASK_RESOLUTION_M",
    "POLYGON_SIMPLIFY_M",
    "drivable_area_polygons",
    "drivable_mask",
    "valid_parts",
]

POLYGON_SIMPLIFY_M = 0.005  # collinear vertices of area layers are dropped within this
MASK_RESOLUTION_M = 0.1  # devkit MapMask native resolution (10 px/m)
MASK_MARGIN_M = 20.0  # mask extent beyond the road map bounds
MIN_PART_AREA_M2 = 0.01  # slivers of a repaired self-intersecting outline are dropped


def valid_parts(geom: Any) -> list[Polygon]:
    """Valid polygons making up `geom` (repaired with make_valid), largest first."""
    if isinstance(geom, Polygon) and geom.is_valid:
        geom = geom.simplify(POLYGON_SIMPLIFY_M, preserve_topology=True)
        return [geom] if geom.area >= MIN_PART_AREA_M2 else []
    if isinstance(geom, Polygon):
        geom = shapely.make_valid(geom)
    parts: list[Polygon] = []
    for g in getattr(geom, "geoms", [geom]):
        if isinstance(g, Polygon) or hasattr(g, "geoms"):
            parts += valid_parts(g)
    return sorted(parts, key=lambda g: -g.area)


def drivable_area_polygons(road_map: RoadMap) -> list[Polygon]:
    """The union of all road and junction outlines, as polygons (city blocks are holes)."""
    parts = [Polygon(road_map.road_polygon(r)) for r in road_map.roads]
    parts += [Polygon(j.polygon) for j in road_map.intersections]
    union = shapely.unary_union([q.buffer(1e-3) for p in parts for q in valid_parts(p)])
    union = union.simplify(POLYGON_SIMPLIFY_M, preserve_topology=True)
    return list(union.geoms) if isinstance(union, MultiPolygon) else [union]


def drivable_mask(road_map: RoadMap, drivable: list[Polygon] | None = None) -> np.ndarray:
    """(H, W) uint8 drivable-area mask, 0 / 255, at MASK_RESOLUTION_M per pixel.

    Pixel (row, col) = (H - y / res, x / res) as in the devkit's MapMask; the mask spans
    x in [0, x_max + margin], y in [0, y_max + margin] of the road map bounds.
    """
    _, _, x_max, y_max = road_map.bounds()
    width = int(np.ceil((x_max + MASK_MARGIN_M) / MASK_RESOLUTION_M))
    height = int(np.ceil((y_max + MASK_MARGIN_M) / MASK_RESOLUTION_M))
    mask = np.zeros((height, width), dtype=np.uint8)
    shift = 4  # sub-pixel vertex precision for cv2.fillPoly

    def px(ring: Any) -> np.ndarray:
        xy = np.asarray(ring.coords)
        pix = np.stack([xy[:, 0] / MASK_RESOLUTION_M, height - xy[:, 1] / MASK_RESOLUTION_M], 1)
        return np.round(pix * (1 << shift)).astype(np.int32)

    for poly in drivable if drivable is not None else drivable_area_polygons(road_map):
        cv2.fillPoly(mask, [px(poly.exterior)], (255,), lineType=cv2.LINE_8, shift=shift)
        for hole in poly.interiors:
            cv2.fillPoly(mask, [px(hole)], (0,), lineType=cv2.LINE_8, shift=shift)
    return mask
