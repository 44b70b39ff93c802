"""`ppad_opt.boxes`: rectangle corners and the SAT overlap, against python-fcl and by hand."""

import fcl
import numpy as np
import pytest

from ppad_opt.boxes import rect_corners, sat_overlap
from ppad_opt.geometry import box_corners_2d


def _fcl_box(center: np.ndarray, length: float, width: float, yaw: float) -> fcl.CollisionObject:
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return fcl.CollisionObject(
        fcl.Box(length, width, 1.0), fcl.Transform(rot, np.array([*center, 0.0]))
    )


def test_box_overlap_agrees_with_python_fcl_on_random_oriented_boxes():
    rng = np.random.default_rng(0)
    n, compared, hits = 1000, 0, 0
    centers = rng.uniform(-4, 4, (n, 2, 2))
    sizes = rng.uniform(0.3, 5.0, (n, 2, 2))
    yaws = rng.uniform(-np.pi, np.pi, (n, 2))
    a = box_corners_2d(centers[:, 0], sizes[:, 0, 0], sizes[:, 0, 1], yaws[:, 0])
    b = box_corners_2d(centers[:, 1], sizes[:, 1, 0], sizes[:, 1, 1], yaws[:, 1])
    margin = sat_overlap(a, b)
    for i in range(n):
        oa = _fcl_box(centers[i, 0], *sizes[i, 0], yaws[i, 0])
        ob = _fcl_box(centers[i, 1], *sizes[i, 1], yaws[i, 1])
        dist = fcl.distance(oa, ob, fcl.DistanceRequest(), fcl.DistanceResult())
        if abs(margin[i]) < 1e-6 or abs(dist) < 1e-6:
            continue  # touching: either answer is right
        collide = fcl.collide(oa, ob, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
        assert collide == (margin[i] > 0), (i, margin[i], dist)
        if not collide:  # the SAT gap is a lower bound of the true distance
            assert -margin[i] <= dist + 1e-9
        compared += 1
        hits += collide
    assert compared >= 990 and 200 < hits < compared - 200  # both outcomes well represented


@pytest.mark.parametrize("yaw", [0.0, 0.3, np.pi / 2, 2.0])
def test_sat_margin_is_the_penetration_depth_for_aligned_boxes(yaw: float):
    a = box_corners_2d(np.zeros(2), 4.0, 2.0, yaw)
    offset = 3.5 * np.array([np.cos(yaw), np.sin(yaw)])  # along the length axis: 0.5 deep
    b = box_corners_2d(offset, 4.0, 2.0, yaw)
    assert np.isclose(sat_overlap(a, b), 0.5)
    assert np.isclose(sat_overlap(a, box_corners_2d(2 * offset, 4.0, 2.0, yaw)), -3.0)


def test_rect_corners_match_geometry_box_corners():
    rng = np.random.default_rng(1)
    c, lw, yaw = rng.normal(size=(50, 2)), rng.uniform(0.1, 5, (50, 2)), rng.normal(size=50)
    assert np.allclose(
        rect_corners(c, lw[:, 0], lw[:, 1], yaw), box_corners_2d(c, lw[:, 0], lw[:, 1], yaw)
    )
