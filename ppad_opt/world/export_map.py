"""RoadMap -> nuScenes map expansion (JSON version "1.3") and the `map` table's mask PNG
(`drivable_area`).

Layer contents (map frame = nuScenes global frame, metres):
- road_segment: one per road (curb to curb, `is_intersection` False) and per junction (True);
- road_block: per road and traffic direction (road divider to curb, parking strip included);
- lane: road lanes, polygon from the lane edges, lane_type 'CAR'; from/to edge lines across
  its ends; left/right divider segments list the edge nodes with the paint ahead of each node
  (DOUBLE_DASHED_WHITE between same-direction lanes, SINGLE_SOLID_YELLOW at the road divider,
  none at an unpainted kerb) and 'NIL' on the last node;
- lane_connector: junction connectors, polygon = centreline buffered by half the lane width;
- arcline_path_3: every lane and connector as straight pieces ('LSR', radius 999,
  segment_length [0, L, 0]) of at most ARC_PIECE_MAX_M, shorter where the lane bends;
- connectivity: successors / predecessors; drivable_area: one record, union of all segments;
- ped_crossing, walkway (sidewalks + corner walkways), stop_line (PED_CROSSING before a zebra,
  else YIELD), carpark_area (kerb-side parking strips), road_divider, lane_divider; no
  traffic lights.
Line nodes are at most LINE_NODE_SPACING_M apart (the devkit finds lines in a patch by their
nodes). Tokens are UUID-style digests of (namespace, location, layer, world id).
"""

import itertools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from shapely.geometry import LineString, Polygon

from ppad_opt.atomic import atomic_write_bytes, atomic_write_json
from ppad_opt.geometry import wrap_angle
from ppad_opt.world.drivable_area import (
    drivable_area_polygons,
    drivable_mask,
    valid_parts,
)
from ppad_opt.world.polyline import Polyline
from ppad_opt.world.road_map import LaneKind, Road, RoadMap
from ppad_opt.world.tokens import make_uuid_token

__all__ = [
    "MAP_VERSION",
    "build_map_expansion",
    "map_record_token",
    "write_map",
]

MAP_VERSION = "1.3"
LINE_NODE_SPACING_M = 1.0  # max spacing of line and lane-edge nodes
ARC_PIECE_MAX_M = 2.0  # max length of one straight arcline piece
ARC_SAG_TOL_M = 0.01  # max chord-to-curve distance of an arcline piece
ARC_RADIUS_M = 999.0  # radius field of straight pieces (unused by 'S' segments)
_NODE_QUANTUM = 1e-4  # node coordinates are rounded to 0.1 mm; equal ones share a token

LAYER_KEYS: tuple[str, ...] = (
    "node", "line", "polygon", "drivable_area", "road_segment", "road_block", "lane",
    "ped_crossing", "walkway", "stop_line", "carpark_area", "road_divider", "lane_divider",
    "traffic_light", "lane_connector",
)  # fmt: skip


def map_record_token(namespace: str, location: str, layer: str, *key: object) -> str:
    """UUID-style token of a map record; lanes and connectors use layer 'lane' and lane id."""
    return make_uuid_token(namespace, "map", location, layer, *key)


class _MapBuilder:
    """Collects node / line / polygon records, sharing nodes between equal coordinates."""

    def __init__(self, namespace: str, location: str) -> None:
        self.namespace, self.location = namespace, location
        self.layers: dict[str, Any] = {key: [] for key in LAYER_KEYS}
        self._nodes: dict[tuple[int, int], str] = {}

    def token(self, layer: str, *key: object) -> str:
        return map_record_token(self.namespace, self.location, layer, *key)

    def nodes(self, xy: np.ndarray) -> list[str]:
        """Node tokens of (N, 2) points, consecutive repeats dropped."""
        out: list[str] = []
        for x, y in np.asarray(xy, dtype=float):
            key = (round(x / _NODE_QUANTUM), round(y / _NODE_QUANTUM))
            tok = self._nodes.get(key)
            if tok is None:
                tok = self.token("node", *key)
                self._nodes[key] = tok
                self.layers["node"].append(
                    {"token": tok, "x": key[0] * _NODE_QUANTUM, "y": key[1] * _NODE_QUANTUM}
                )
            if not out or out[-1] != tok:
                out.append(tok)
        return out

    def line(self, key: tuple[object, ...], xy: np.ndarray) -> str:
        tok = self.token("line", *key)
        self.layers["line"].append({"token": tok, "node_tokens": self.nodes(xy)})
        return tok

    def polygon(
        self, key: tuple[object, ...], exterior: np.ndarray, holes: Sequence[np.ndarray] = ()
    ) -> str:
        """Polygon record; rings may repeat their first point at the end."""
        tok = self.token("polygon", *key)
        ext = self.nodes(exterior)
        if len(ext) > 1 and ext[0] == ext[-1]:
            ext.pop()
        self.layers["polygon"].append(
            {
                "token": tok,
                "exterior_node_tokens": ext,
                "holes": [{"node_tokens": self.nodes(np.asarray(h)[:-1])} for h in holes],
            }
        )
        return tok

    def area(self, key: tuple[object, ...], xy: Any) -> str:
        """Polygon of an area layer (its largest part if `xy` self-intersects)."""
        return self.areas(key, xy)[0]

    def areas(self, key: tuple[object, ...], xy: Any) -> list[str]:
        """Polygons of an area layer: a self-intersecting outline is split into its valid
        parts (largest first); collinear vertices are dropped within POLYGON_SIMPLIFY_M."""
        parts = valid_parts(Polygon(xy))
        if not parts:
            raise ValueError(f"map record {key}: outline encloses no area")
        return [
            self.polygon(key if k == 0 else (*key, k), np.asarray(p.exterior.coords))
            for k, p in enumerate(parts)
        ]


def _resample(xy: np.ndarray, step_m: float = LINE_NODE_SPACING_M) -> np.ndarray:
    return Polyline.from_points(xy).resample(step_m).xy


def _painted(points: np.ndarray, builder: _MapBuilder, paint: str) -> list[dict[str, str]]:
    """Divider segments over (N, 2) points: `paint` from each node to the next, 'NIL' last."""
    toks = builder.nodes(points)
    return [
        {"node_token": t, "segment_type": paint if i + 1 < len(toks) else "NIL"}
        for i, t in enumerate(toks)
    ]


def arcline_pieces(centerline: Polyline) -> list[dict[str, Any]]:
    """Straight 'LSR' arcline pieces along a centreline, each <= ARC_PIECE_MAX_M long."""
    kappa = float(np.max(np.abs(centerline.curvature(centerline.s))))
    step = ARC_PIECE_MAX_M if kappa < 1e-6 else np.sqrt(8.0 * ARC_SAG_TOL_M / kappa)
    pts = centerline.resample(float(np.clip(step, 0.25, ARC_PIECE_MAX_M))).xy
    pieces = []
    for a, b in itertools.pairwise(pts):
        d = b - a
        yaw = round(float(np.arctan2(d[1], d[0])), 9)
        pieces.append(
            {
                "start_pose": [round(float(a[0]), 6), round(float(a[1]), 6), yaw],
                "end_pose": [round(float(b[0]), 6), round(float(b[1]), 6), yaw],
                "shape": "LSR",
                "radius": ARC_RADIUS_M,
                "segment_length": [0.0, round(float(np.hypot(d[0], d[1])), 6), 0.0],
            }
        )
    return pieces


def _road_block(road: Road, direction: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outline, from-edge and to-edge (curb, centre) of one direction's half of a road."""
    ref = road.reference.slice(road.s_start, road.s_end)
    centre, curb = ref.xy, ref.offset(-direction * road.half_width_m).xy
    if direction < 0:
        centre, curb = centre[::-1], curb[::-1]
    outline = np.concatenate([curb, centre[::-1]])
    return outline, np.stack([curb[0], centre[0]]), np.stack([curb[-1], centre[-1]])


def _roads(road_map: RoadMap, b: _MapBuilder, da_tok: str) -> None:
    """road_segment, road_block, carpark_area, lane, lane_connector records."""
    lay = b.layers
    for road in road_map.roads:
        lay["road_segment"].append(
            {
                "token": b.token("road_segment", "road", road.id),
                "polygon_token": b.area(("road", road.id), road_map.road_polygon(road)),
                "is_intersection": False,
                "drivable_area_token": da_tok,
            }
        )
        for direction in (1, -1):
            outline, edge0, edge1 = _road_block(road, direction)
            lay["road_block"].append(
                {
                    "token": b.token("road_block", road.id, direction),
                    "polygon_token": b.area(("road_block", road.id, direction), outline),
                    "from_edge_line_token": b.line(("rb_from", road.id, direction), edge0),
                    "to_edge_line_token": b.line(("rb_to", road.id, direction), edge1),
                    "road_segment_token": b.token("road_segment", "road", road.id),
                }
            )
        if road.parking_width_m > 0:
            ref = road.reference.slice(road.s_start, road.s_end)
            inner_d = road.lanes_per_direction * road.lane_width_m
            mid = 0.5 * (road.s_start + road.s_end)
            for side, direction in ((-1, 1), (1, -1)):
                inner, outer = (
                    ref.offset(side * inner_d).xy,
                    ref.offset(side * road.half_width_m).xy,
                )
                yaw = float(road.reference.heading(mid)) + (0.0 if direction > 0 else np.pi)
                lay["carpark_area"].append(
                    {
                        "token": b.token("carpark_area", road.id, side),
                        "polygon_token": b.area(
                            ("carpark", road.id, side), np.concatenate([inner, outer[::-1]])
                        ),
                        "orientation": round(float(wrap_angle(np.asarray(yaw))), 9),
                        "road_block_token": b.token("road_block", road.id, direction),
                    }
                )
    for junction in road_map.intersections:
        lay["road_segment"].append(
            {
                "token": b.token("road_segment", "junction", junction.id),
                "polygon_token": b.area(("junction", junction.id), junction.polygon),
                "is_intersection": True,
                "drivable_area_token": da_tok,
            }
        )
    for lane in road_map.lanes:
        tok = b.token("lane", lane.id)
        b.layers["arcline_path_3"][tok] = arcline_pieces(lane.centerline)
        b.layers["connectivity"][tok] = {
            "incoming": [b.token("lane", i) for i in lane.predecessors],
            "outgoing": [b.token("lane", i) for i in lane.successors],
        }
        if lane.kind is LaneKind.CONNECTOR:
            buffered = LineString(lane.centerline.xy).buffer(lane.width_m / 2, cap_style="flat")
            lay["lane_connector"].append(
                {"token": tok, "polygon_token": b.area(("lane", lane.id), buffered.exterior.coords)}
            )
            continue
        left, right = (_resample(e) for e in road_map.lane_edges(lane))
        left_paint = "DOUBLE_DASHED_WHITE" if lane.left_id is not None else "SINGLE_SOLID_YELLOW"
        lay["lane"].append(
            {
                "token": tok,
                "polygon_token": b.polygon(("lane", lane.id), np.concatenate([left, right[::-1]])),
                "lane_type": "CAR",
                "from_edge_line_token": b.line(
                    ("lane_from", lane.id), np.stack([left[0], right[0]])
                ),
                "to_edge_line_token": b.line(("lane_to", lane.id), np.stack([left[-1], right[-1]])),
                "left_lane_divider_segments": _painted(left, b, left_paint),
                "right_lane_divider_segments": (
                    _painted(right, b, "DOUBLE_DASHED_WHITE") if lane.right_id is not None else []
                ),
            }
        )


def _furniture(road_map: RoadMap, b: _MapBuilder) -> None:
    """ped_crossing, walkway, stop_line, road_divider, lane_divider records."""
    lay = b.layers
    for c in road_map.crossings:
        lay["ped_crossing"].append(
            {
                "token": b.token("ped_crossing", c.id),
                "polygon_token": b.area(("ped_crossing", c.id), c.polygon),
                "road_segment_token": b.token("road_segment", "road", c.road_id),
            }
        )
    for k, walkway in enumerate(road_map.sidewalks):
        for j, poly_tok in enumerate(b.areas(("walkway", k), walkway)):
            lay["walkway"].append({"token": b.token("walkway", k, j), "polygon_token": poly_tok})
    for sl in road_map.stop_lines:
        block = ""
        if sl.lane_ids:
            lane = road_map.lanes[sl.lane_ids[0]]
            block = b.token("road_block", lane.road_id, lane.direction)
        ped = sl.crossing_id >= 0
        lay["stop_line"].append(
            {
                "token": b.token("stop_line", sl.id),
                "polygon_token": b.area(("stop_line", sl.id), sl.polygon),
                "stop_line_type": "PED_CROSSING" if ped else "YIELD",
                "ped_crossing_tokens": [b.token("ped_crossing", sl.crossing_id)] if ped else [],
                "traffic_light_tokens": [],
                "road_block_token": block,
            }
        )
    for k, marking in enumerate(road_map.markings):
        pts = _resample(marking.line.xy)
        line_tok = b.line(("marking", k), pts)
        if marking.kind == "road_divider":
            seg = b.token("road_segment", "road", marking.road_id)
            lay["road_divider"].append(
                {
                    "token": b.token("road_divider", k),
                    "line_token": line_tok,
                    "road_segment_token": seg,
                }
            )
        elif marking.kind == "lane_divider":
            lay["lane_divider"].append(
                {
                    "token": b.token("lane_divider", k),
                    "line_token": line_tok,
                    "lane_divider_segments": _painted(pts, b, "DOUBLE_DASHED_WHITE"),
                }
            )
        else:
            raise ValueError(f"marking {k}: unknown kind {marking.kind!r}")


def build_map_expansion(
    road_map: RoadMap, namespace: str, drivable: list[Polygon] | None = None
) -> dict[str, Any]:
    """The map-expansion JSON object of a road map (every layer key present).

    drivable: precomputed `drivable_area_polygons(road_map)`, to share with the mask.
    """
    b = _MapBuilder(namespace, road_map.location)
    b.layers["arcline_path_3"], b.layers["connectivity"] = {}, {}
    da_tok = b.token("drivable_area", 0)
    _roads(road_map, b, da_tok)
    _furniture(road_map, b)
    polys = drivable if drivable is not None else drivable_area_polygons(road_map)
    b.layers["drivable_area"].append(
        {
            "token": da_tok,
            "polygon_tokens": [
                b.polygon(
                    ("drivable", k),
                    np.asarray(p.exterior.coords),
                    [np.asarray(h.coords) for h in p.interiors],
                )
                for k, p in enumerate(polys)
            ],
        }
    )
    head = {"version": MAP_VERSION, "canvas_edge": [float(v) for v in road_map.canvas_edge]}
    return head | b.layers


def write_map(dataroot: Path, road_map: RoadMap, namespace: str, mask_token: str) -> list[Path]:
    """Write maps/expansion/<location>.json and maps/<mask_token>.png (atomically each)."""
    drivable = drivable_area_polygons(road_map)
    expansion = build_map_expansion(road_map, namespace, drivable)
    ok, png = cv2.imencode(".png", drivable_mask(road_map, drivable))
    if not ok:
        raise RuntimeError("cv2.imencode failed to encode the map mask PNG")
    return [
        atomic_write_json(dataroot / "maps" / "expansion" / f"{road_map.location}.json", expansion),
        atomic_write_bytes(dataroot / "maps" / f"{mask_token}.png", png.tobytes()),
    ]
