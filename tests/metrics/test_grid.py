"""Grid rasterisation: cell mapping, the ego footprint, and agreement with the exact box test."""

import cv2
import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from ppad_opt.boxes import sat_overlap
from ppad_opt.geometry import box_corners_2d
from ppad_opt.metrics import MetricsConfig
from ppad_opt.metrics.grid import (
    footprint_cells,
    grid_hits,
    rasterise_boxes,
    sparse_grid_hits,
    to_cells,
)

CFG = MetricsConfig()
CELL = CFG.grid_cell_m


def test_cell_mapping_is_forward_up_with_the_origin_at_the_centre():
    cells = to_cells(np.array([[0.0, 0.0], [-50.0, 50.0], [49.5, -49.5], [1.0, 2.0]]), CFG)
    # col = (x + 50) / 0.5, row = (50 - y) / 0.5
    assert cells.tolist() == [[100, 100], [0, 0], [199, 199], [102, 96]]
    assert CFG.grid_size == 200


def test_footprint_cells_match_filling_the_same_rectangle():
    rng = np.random.default_rng(0)
    for xy in rng.uniform(-45, 45, (200, 2)):
        r0, r1, c0, c1 = footprint_cells(xy, CFG)
        hw, hl, cy = CFG.ego_width_m / 2, CFG.ego_length_m / 2, xy[1] + CFG.ego_center_ahead_m
        corners = np.array(
            [
                [xy[0] - hw, cy - hl],
                [xy[0] + hw, cy - hl],
                [xy[0] + hw, cy + hl],
                [xy[0] - hw, cy + hl],
            ]
        )
        img = np.zeros((200, 200), np.uint8)
        cv2.fillPoly(img, [to_cells(corners, CFG).astype(np.int32)], 1)
        expect = np.zeros_like(img)
        expect[r0 : r1 + 1, c0 : c1 + 1] = 1
        assert (img == expect).all()


def test_footprint_outside_the_grid_never_hits():
    occ = np.ones((1, 200, 200), np.uint8)
    trajs = np.array([[[0.0, 60.0]], [[-60.0, 0.0]], [[0.0, -56.0]], [[0.0, 0.0]]])
    assert grid_hits(occ, trajs, CFG)[:, 0].tolist() == [False, False, False, True]
    # straddling the top edge: only the inside cells are tested
    assert grid_hits(occ, np.array([[[0.0, 48.5]]]), CFG)[0, 0]


def test_boxes_are_drawn_into_their_own_step():
    corners = box_corners_2d(np.array([[0.0, 10.0], [5.0, 0.0]]), 4.0, 2.0, np.zeros(2))
    occ = rasterise_boxes(corners, np.array([0, 2]), 3, CFG)
    assert occ[0].any() and not occ[1].any() and occ[2].any()
    assert occ[0, 80, 100] == 1 and occ[2, 100, 110] == 1  # (0, 10) and (5, 0)


@settings(max_examples=400, deadline=None)
@given(
    agent=st.tuples(
        st.floats(-6, 6),
        st.floats(-6, 6),
        st.floats(0.3, 6),
        st.floats(0.3, 6),
        st.floats(-np.pi, np.pi),
    ),
    ego=st.tuples(st.floats(-6, 6), st.floats(-6, 6)),
)
def test_grid_agrees_with_the_exact_box_test_within_one_cell(agent, ego):
    """Axis-aligned ego (what `grid` uses): overlap deeper than one cell -> the grid hits;
    separation wider than one cell's diagonal -> the grid is free."""
    x, y, length, width, yaw = agent
    agent_box = box_corners_2d(np.array([x, y]), length, width, yaw)
    ego_xy = np.array(ego)
    ego_box = box_corners_2d(
        ego_xy + np.array([0.0, CFG.ego_center_ahead_m]),
        CFG.ego_length_m,
        CFG.ego_width_m,
        np.pi / 2,
    )
    occ = rasterise_boxes(agent_box[None], np.zeros(1, np.int64), 1, CFG)
    hit = bool(grid_hits(occ, ego_xy[None, None], CFG)[0, 0])
    depth = float(sat_overlap(ego_box, agent_box))  # > 0: penetration depth [m]
    if depth > CELL:
        assert hit
    if depth <= 0:
        gap = shapely.distance(shapely.Polygon(ego_box), shapely.Polygon(agent_box))
        if gap > CELL * np.sqrt(2):
            assert not hit


def test_overlapping_boxes_fill_their_union():
    # one fillPoly call with both would leave their intersection empty (even-odd rule)
    corners = box_corners_2d(np.array([[0.0, 10.0], [1.0, 11.0]]), 4.0, 2.0, np.zeros(2))
    occ = rasterise_boxes(corners, np.zeros(2, np.int64), 1, CFG)
    assert occ[0, 79, 101] == 1  # (0.5, 10.5): inside both
    assert sparse_grid_hits(
        to_cells(corners, CFG), np.zeros(2, np.int64), np.array([[[0.5, 8.0]]]), CFG
    )[0, 0]


def test_sparse_grid_hits_equal_the_full_grid():
    rng = np.random.default_rng(3)
    for _ in range(40):
        n = int(rng.integers(0, 30))
        corners = box_corners_2d(
            rng.uniform(-55, 55, (n, 2)),
            rng.uniform(0.3, 12, n),
            rng.uniform(0.3, 4, n),
            rng.uniform(-np.pi, np.pi, n),
        )
        step = rng.integers(0, 6, n)
        trajs = rng.uniform(-52, 52, (3, 6, 2))
        full = grid_hits(rasterise_boxes(corners, step, 6, CFG), trajs, CFG)
        sparse = sparse_grid_hits(to_cells(corners, CFG), step, trajs, CFG)
        assert (full == sparse).all()
    # dense scenes near the ego, where most steps hit
    for _ in range(40):
        corners = box_corners_2d(
            rng.uniform(-6, 6, (20, 2)),
            rng.uniform(0.3, 5, 20),
            rng.uniform(0.3, 3, 20),
            rng.uniform(-np.pi, np.pi, 20),
        )
        step = rng.integers(0, 6, 20)
        trajs = rng.uniform(-6, 6, (3, 6, 2))
        full = grid_hits(rasterise_boxes(corners, step, 6, CFG), trajs, CFG)
        assert (full == sparse_grid_hits(to_cells(corners, CFG), step, trajs, CFG)).all()
