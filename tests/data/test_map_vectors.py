"""Map vectorisation: arc-length resampling, VAD's ring rules, and the STRtree path against
the devkit's `NuScenesMap.get_map_geom` on the same patch."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from nuscenes.map_expansion.map_api import NuScenesMap
from shapely.geometry import LineString, Polygon

from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.data.map_vectors import (
    DIVIDER_LAYERS,
    SURFACE_LAYERS,
    MapGeometry,
    patch_pose,
    resample_polyline,
    vectorise,
)
from ppad_opt.geometry import rigid_transform, yaw_to_quaternion
from ppad_opt.types import MapClass, MapVectors
from tests.data.tiny_dataroot import LOCATION

CFG = ConvertConfig()


def test_resample_l_shaped_line_uniformly_by_arc_length() -> None:
    line = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])  # 3 m then 4 m: 7 m
    pts = resample_polyline(line, 20)
    s = np.arange(20) * 7.0 / 19.0
    want = np.where(s[:, None] <= 3.0, np.stack([s, 0 * s], -1), np.stack([3 + 0 * s, s - 3], -1))
    np.testing.assert_allclose(pts, want, atol=1e-12)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    straight = np.abs(s[1:] - 3.0) >= 7.0 / 19.0  # segments not cut by the corner
    steps_on_corner = steps[~straight[: len(steps)]]
    np.testing.assert_allclose(steps[straight[: len(steps)]], 7.0 / 19.0, atol=1e-12)
    assert (steps_on_corner < 7.0 / 19.0).all()  # the chord across the corner is shorter


def test_resample_keeps_ends_and_handles_zero_length() -> None:
    pts = resample_polyline(np.array([[1.0, 2.0], [1.0, 2.0]]), 5)
    np.testing.assert_array_equal(pts, np.tile([1.0, 2.0], (5, 1)))
    pts = resample_polyline(np.array([[0.0, 0.0], [0.0, 10.0]]), 3)
    np.testing.assert_allclose(pts, [[0, 0], [0, 5], [0, 10]])


def test_boundary_rings_are_clockwise_holes_counter_clockwise_and_closed() -> None:
    outer = [(-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)]  # counter-clockwise input
    hole = [(-1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (1.0, -1.0)]  # clockwise input
    vec = vectorise([], [], [Polygon(outer, [hole])], CFG)
    np.testing.assert_array_equal(vec.label, [MapClass.BOUNDARY, MapClass.BOUNDARY])
    for points, want_ccw in zip(vec.points_m, (False, True), strict=True):
        np.testing.assert_allclose(points[0], points[-1])  # closed ring
        x, y = points[:, 0], points[:, 1]
        signed_area = 0.5 * np.sum(x[:-1] * y[1:] - x[1:] * y[:-1])
        assert (signed_area > 0) == want_ccw


def test_boundary_crossing_the_patch_edge_is_clipped_shrunk_and_merged() -> None:
    # A road 10 m wide along y, longer than the patch: its two kerbs, clipped 0.2 m inside.
    road = Polygon([(-5, -100), (5, -100), (5, 100), (-5, 100)])
    lane = Polygon([(0, -100), (5, -100), (5, 100), (0, 100)])  # unioned away
    vec = vectorise([], [], [road, lane], CFG)
    assert len(vec) == 2
    ends = np.sort(np.abs(vec.points_m[:, [0, -1], 1]), axis=None)
    np.testing.assert_allclose(ends, 29.8)
    np.testing.assert_allclose(np.sort(vec.points_m[:, 0, 0]), [-5.0, 5.0])


def test_divider_lines_are_split_into_parts_and_clamped() -> None:
    line = LineString([(0.0, -40.0), (0.0, 40.0)])
    vec = vectorise([line], [], [], CFG)
    np.testing.assert_array_equal(vec.label, [MapClass.DIVIDER])
    np.testing.assert_allclose(vec.points_m[0, [0, -1]], [[0, -30], [0, 30]])


def devkit_vectors(nmap: NuScenesMap, global_from_lidar: np.ndarray) -> MapVectors:
    """The same vectors through the devkit's own patch query (`get_map_geom`)."""
    cx, cy, yaw = patch_pose(global_from_lidar)
    box = (cx, cy, CFG.map_patch_forward_m, CFG.map_patch_lateral_m)
    layers = [*DIVIDER_LAYERS, "ped_crossing", *SURFACE_LAYERS]
    geom = dict(nmap.get_map_geom(box, math.degrees(yaw), layers))
    return vectorise(
        [g for layer in DIVIDER_LAYERS for g in geom[layer]],
        geom["ped_crossing"],
        [g for layer in SURFACE_LAYERS for g in geom[layer]],
        CFG,
    )


def assert_same_vectors(ours: MapVectors, ref: MapVectors) -> None:
    np.testing.assert_array_equal(ours.label, ref.label)
    np.testing.assert_allclose(ours.points_m, ref.points_m, atol=1e-5)


def random_poses(rng: np.random.Generator, n: int, lo: np.ndarray, hi: np.ndarray) -> list:
    out = []
    for _ in range(n):
        xy = rng.uniform(lo, hi)
        q = yaw_to_quaternion(np.float64(rng.uniform(-np.pi, np.pi)))
        out.append(np.asarray(rigid_transform(q, np.array([xy[0], xy[1], 0.0]))))
    return out


def test_strtree_vectors_match_get_map_geom_on_the_tiny_map(tiny_root: Path) -> None:
    nmap = NuScenesMap(dataroot=str(tiny_root), map_name=LOCATION)
    geometry = MapGeometry.from_map(nmap)
    rng = np.random.default_rng(0)
    poses = random_poses(rng, 25, np.array([120.0, 185.0]), np.array([230.0, 230.0]))
    total = 0
    for pose in poses:
        ref = devkit_vectors(nmap, pose)
        assert_same_vectors(geometry.vectors(pose, CFG), ref)
        total += len(ref)
    assert total > 50  # the poses do see the road


def test_strtree_vectors_match_get_map_geom_on_a_world_map(tmp_path: Path) -> None:
    pytest.importorskip("ppad_opt.world.export_map")
    from tests.data.named_dataroots import world_dataroot

    root, location = world_dataroot(tmp_path)
    nmap = NuScenesMap(dataroot=str(root), map_name=location)
    geometry = MapGeometry.from_map(nmap)
    rng = np.random.default_rng(1)
    total = 0
    for node in rng.choice(np.array(nmap.node, dtype=object), 12):  # poses on the map's nodes
        xy = np.array([node["x"], node["y"]])
        (pose,) = random_poses(rng, 1, xy, xy)
        ref = devkit_vectors(nmap, pose)
        assert_same_vectors(geometry.vectors(pose, CFG), ref)
        total += len(ref)
    assert total > 50
