"""The map expansion as the devkit's NuScenesMap reads it, and the map-table mask."""

import json
from pathlib import Path

import numpy as np
import pytest
from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.utils.map_mask import MapMask

from ppad_opt.world.drivable_area import MASK_MARGIN_M, MASK_RESOLUTION_M
from ppad_opt.world.export_map import LAYER_KEYS, map_record_token, write_map
from ppad_opt.world.road_gen import generate_road_map
from ppad_opt.world.road_map import LaneKind
from ppad_opt.world.world_config import RoadMapConfig
from tests.fixtures.named_scenes import (
    LOCATION,
    ego_constant_speed_with_lead_car,
    ego_lane,
    straight_road_map,
)

NS = "map-test"
POLYGON_LAYERS = ("road_segment", "road_block", "lane", "ped_crossing", "walkway", "stop_line")


@pytest.fixture(scope="module")
def map_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("map")
    write_map(root, straight_road_map(), NS, "mask")
    return root


@pytest.fixture(scope="module")
def nmap(map_root: Path) -> NuScenesMap:
    return NuScenesMap(str(map_root), LOCATION)


@pytest.fixture(scope="module")
def ego_xy() -> tuple[float, float]:
    xy = ego_constant_speed_with_lead_car().ego.xy[0]
    return float(xy[0]), float(xy[1])


def _token(lane_id: int) -> str:
    return map_record_token(NS, LOCATION, "lane", lane_id)


def test_every_layer_key_and_version(map_root: Path) -> None:
    obj = json.loads((map_root / "maps" / "expansion" / f"{LOCATION}.json").read_text())
    assert obj["version"] == "1.3"
    assert obj["canvas_edge"] == list(straight_road_map().canvas_edge)
    assert set(LAYER_KEYS) | {"version", "canvas_edge", "arcline_path_3", "connectivity"} == set(
        obj
    )
    assert obj["traffic_light"] == []


def test_patch_around_the_ego_finds_lane_divider_and_segment(
    nmap: NuScenesMap, ego_xy: tuple[float, float]
) -> None:
    x, y = ego_xy
    found = nmap.get_records_in_patch((x - 15, y - 30, x + 15, y + 30))
    assert _token(ego_lane(straight_road_map()).id) in found["lane"]
    assert found["road_divider"] and found["road_segment"] and found["drivable_area"]
    geom = dict(
        nmap.get_map_geom((x, y, 60.0, 30.0), 0.0, ["lane", "road_divider", "road_segment"])
    )
    assert all(len(geom[k]) > 0 for k in ("lane", "road_divider", "road_segment"))
    on = nmap.layers_on_point(x, y)
    assert on["lane"] == _token(ego_lane(straight_road_map()).id) and on["road_segment"]


def test_closest_lane_is_the_ego_lane(nmap: NuScenesMap, ego_xy: tuple[float, float]) -> None:
    assert nmap.get_closest_lane(*ego_xy) == _token(ego_lane(straight_road_map()).id)


def test_discretized_arclines_reproduce_the_centrelines(nmap: NuScenesMap) -> None:
    for lane in straight_road_map().lanes:
        pts = np.asarray(nmap.discretize_lanes([_token(lane.id)], 0.5)[_token(lane.id)])
        _, d = lane.centerline.project(pts[:, :2])
        assert np.abs(d).max() < 0.03, lane.id
        assert np.linalg.norm(pts[0, :2] - lane.centerline.xy[0]) < 1e-3
        assert np.linalg.norm(pts[-1, :2] - lane.centerline.xy[-1]) < 1e-3
        assert (
            abs(
                sum(sum(p["segment_length"]) for p in nmap.arcline_path_3[_token(lane.id)])
                - lane.length
            )
            < 0.05
        )


def test_connectivity_and_lane_kinds(nmap: NuScenesMap) -> None:
    lanes = straight_road_map().lanes
    assert {r["token"] for r in nmap.lane} == {
        _token(la.id) for la in lanes if la.kind is LaneKind.ROAD
    }
    assert {r["token"] for r in nmap.lane_connector} == {
        _token(la.id) for la in lanes if la.kind is LaneKind.CONNECTOR
    }
    for la in lanes:
        assert nmap.get_outgoing_lane_ids(_token(la.id)) == [_token(i) for i in la.successors]
        assert nmap.get_incoming_lane_ids(_token(la.id)) == [_token(i) for i in la.predecessors]
    assert all(r["lane_type"] == "CAR" for r in nmap.lane)


def test_line_nodes_are_dense_and_dividers_painted(nmap: NuScenesMap) -> None:
    for layer in ("road_divider", "lane_divider"):
        for rec in getattr(nmap, layer):
            xy = np.array(
                [[n["x"], n["y"]] for n in map(lambda t: nmap.get("node", t), rec["node_tokens"])]
            )
            assert np.linalg.norm(np.diff(xy, axis=0), axis=1).max() <= 2.0
    for rec in nmap.lane_divider:
        types = [s["segment_type"] for s in rec["lane_divider_segments"]]
        assert types[-1] == "NIL" and set(types[:-1]) == {"DOUBLE_DASHED_WHITE"}
    for lane in nmap.lane:
        assert lane["left_lane_divider_segments"][-1]["segment_type"] == "NIL"
    assert all(r["road_segment_token"] for r in nmap.road_divider)


def test_polygons_are_valid_and_stop_lines_typed(nmap: NuScenesMap) -> None:
    for layer in (*POLYGON_LAYERS, "carpark_area", "lane_connector"):
        for rec in getattr(nmap, layer):
            assert nmap.extract_polygon(rec["polygon_token"]).is_valid, layer
    road_map = straight_road_map()
    assert len(nmap.road_segment) == len(road_map.roads) + len(road_map.intersections)
    assert sum(r["is_intersection"] for r in nmap.road_segment) == len(road_map.intersections)
    for sl, rec in zip(road_map.stop_lines, nmap.stop_line, strict=True):
        assert rec["stop_line_type"] == ("PED_CROSSING" if sl.crossing_id >= 0 else "YIELD")
        assert len(rec["ped_crossing_tokens"]) == (sl.crossing_id >= 0)
        assert rec["road_block_token"] in {b["token"] for b in nmap.road_block}
    assert len(nmap.carpark_area) == 2 * sum(r.parking_width_m > 0 for r in road_map.roads)


def test_mask_matches_the_devkit_pixel_convention(
    map_root: Path, ego_xy: tuple[float, float]
) -> None:
    mask = MapMask(str(map_root / "maps" / "mask.png"), resolution=MASK_RESOLUTION_M)
    road_map = straight_road_map()
    _, _, x_max, y_max = road_map.bounds()
    h, w = mask.mask().shape
    assert (h, w) == (
        int(np.ceil((y_max + MASK_MARGIN_M) / MASK_RESOLUTION_M)),
        int(np.ceil((x_max + MASK_MARGIN_M) / MASK_RESOLUTION_M)),
    )
    assert set(np.unique(mask.mask())) == {0, 255}
    assert mask.is_on_mask(*ego_xy)[0]
    block_centre = np.mean([j.center for j in road_map.intersections], axis=0)
    assert not mask.is_on_mask(*block_centre)[0]


def test_self_intersecting_walkways_are_repaired(tmp_path: Path) -> None:
    road_map = generate_road_map(RoadMapConfig(), LOCATION, np.random.default_rng(2))
    write_map(tmp_path, road_map, NS, "mask")
    nmap = NuScenesMap(str(tmp_path), LOCATION)
    assert len(nmap.walkway) >= len(road_map.sidewalks)
    for layer in ("walkway", "lane", "road_segment", "lane_connector"):
        assert all(nmap.extract_polygon(r["polygon_token"]).is_valid for r in getattr(nmap, layer))
