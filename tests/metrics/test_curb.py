"""Curb collision: ego footprint vs road-boundary polylines."""

import numpy as np
import shapely

from ppad_opt.geometry import box_corners_2d
from ppad_opt.metrics import MetricsConfig, evaluate_sample
from ppad_opt.metrics.collision import ego_footprints
from ppad_opt.metrics.curb import boundary_segments, curb_crossings, segments_hit_boxes
from tests.metrics.records import empty_road, road_between_curbs, straight_plan

CFG = MetricsConfig()


def test_driving_down_the_lane_is_clear_of_the_curbs():
    m = evaluate_sample(road_between_curbs(), straight_plan(5.0), CFG)
    assert not m.curb.any() and not m.gt_curb.any()


def test_drifting_right_crosses_the_curb_when_the_footprint_reaches_it():
    # curb at x = 3.5; the plan moves (0.5, 2.5) m per step, so every footprint is turned to
    # that heading and centred 0.5 m ahead along it
    plan = np.column_stack([0.5 * np.arange(1, 7), 2.5 * np.arange(1, 7)])
    hits = curb_crossings(boundary_segments(road_between_curbs()), ego_footprints(plan[None], CFG))[
        0
    ]
    heading = np.arctan2(2.5, 0.5)
    centre = plan + 0.5 * np.array([np.cos(heading), np.sin(heading)])
    boxes = box_corners_2d(centre, 4.084, 1.85, np.full(6, heading))
    # the footprint's largest x: 0.5 k + (0.5 + 2.042) cos h + 0.925 sin h = 0.5 k + 1.406
    # (cos h = 0.196, sin h = 0.981) > 3.5 from k = 5 (3.906; k = 4: 3.406)
    assert np.allclose(boxes[..., 0].max(-1), 0.5 * np.arange(1, 7) + 1.4056, atol=1e-3)
    assert hits.tolist() == [False, False, False, False, True, True]


def test_no_boundaries_no_curb():
    plan = straight_plan(5.0, x_m=10.0)[None]
    assert not curb_crossings(boundary_segments(empty_road()), ego_footprints(plan, CFG)).any()


def test_segment_box_test_agrees_with_shapely():
    rng = np.random.default_rng(0)
    boxes = box_corners_2d(
        rng.uniform(-3, 3, (300, 2)),
        rng.uniform(0.5, 5, 300),
        rng.uniform(0.5, 3, 300),
        rng.uniform(-np.pi, np.pi, 300),
    )
    segments = rng.uniform(-5, 5, (300, 2, 2))
    got = segments_hit_boxes(boxes, segments)
    polys = shapely.polygons(boxes)
    lines = shapely.linestrings(segments)
    want = shapely.intersects(polys[:, None], lines[None, :])
    dist = shapely.distance(shapely.boundary(polys)[:, None], lines[None, :])
    clear = dist > 1e-9  # not touching the outline
    assert (got == want)[clear | want].all()
    assert want.sum() > 5000  # both outcomes well represented
