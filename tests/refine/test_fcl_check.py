"""python-fcl checks (refine/fcl_check.py): agreement with SAT, distances, continuous collision.

Frames: planning frame (x right, y forward) [m]; the ego footprint is 4.084 x 1.85 m centred
0.5 m ahead of the planned point unless a test says otherwise.
"""

from __future__ import annotations

import numpy as np
import pytest

from refine.fcl_check import (
    BoxTracks,
    EgoFootprint,
    check_trajectory,
    conservative_advancement_toc,
    footprint_poses,
    sat_hits,
    trajectory_yaw,
)

FP = EgoFootprint()
CENTRED = EgoFootprint(4.084, 1.85, 0.0)  # footprint centre on the planned point
CAR_LW = (4.5, 2.0)


def _tracks(center: np.ndarray, yaw: np.ndarray, lw: tuple[float, float] = CAR_LW) -> BoxTracks:
    """One box track: center (K, 2) [m], yaw (K,) [rad], valid everywhere."""
    k = center.shape[0]
    return BoxTracks(np.asarray(center, float)[None], np.asarray(yaw, float)[None],
                     np.array([lw[0]]), np.array([lw[1]]), np.ones((1, k), bool))  # fmt: skip


def test_fcl_hit_agrees_with_sat_on_random_pairs_except_touching():
    """600 random ego / box poses in a 12 m square: fcl.collide == SAT overlap wherever the
    pair is not touching (|fcl distance| > 1 mm), and both find a fair number of hits."""
    rng = np.random.default_rng(0)
    k = 600
    ego_xy = rng.uniform(-6, 6, (k, 2))
    ego_yaw = rng.uniform(-np.pi, np.pi, k)
    lw = rng.uniform(0.5, 6.0, 2)
    boxes = BoxTracks(rng.uniform(-6, 6, (1, k, 2)), rng.uniform(-np.pi, np.pi, (1, k)),
                      lw[:1], lw[1:], np.ones((1, k), bool))  # fmt: skip
    rep = check_trajectory(ego_xy, boxes, FP, ego_yaw, continuous=False)
    sat = sat_hits(ego_xy, boxes, FP, ego_yaw)
    touching = np.abs(rep.distance_m) < 1e-3
    assert np.array_equal(rep.hit[~touching], sat[~touching])
    assert 50 < rep.hit.sum() < k - 50


def test_touching_boxes_are_a_contact_for_fcl_but_not_an_overlap_for_sat():
    """A 4 x 2 m footprint facing +x (centre (0.5, 0)) and a 2 x 2 m box whose right face
    lies exactly on the footprint's left side y = 1 (binary-exact numbers, no rotation)."""
    fp = EgoFootprint(4.0, 2.0, 0.5)
    ego_xy, ego_yaw = np.zeros((1, 2)), np.zeros(1)
    boxes = _tracks(np.array([[0.5, 2.0]]), np.zeros(1), (2.0, 2.0))
    rep = check_trajectory(ego_xy, boxes, fp, ego_yaw, continuous=False)
    assert rep.hit[0, 0] and rep.distance_m[0, 0] == 0.0
    assert not sat_hits(ego_xy, boxes, fp, ego_yaw)[0, 0]


def test_distance_between_face_aligned_boxes_and_to_a_corner():
    """Ego at the origin facing +y (footprint centre (0, 0.5)); knot 0: a 2 x 2 m box whose
    near face is 1.5 m right of the footprint; knot 1: a box diagonal to the footprint's
    front-right corner, so the distance is the corner-to-corner distance (3, 4) -> 5 m;
    knot 2: overlapping -> 0."""
    hl, hw = 0.5 * FP.length_m, 0.5 * FP.width_m
    front_right = np.array([hw, FP.center_ahead_m + hl])
    diagonal = front_right + np.array([3.0 + 1.0, 4.0 + 1.0])  # box centre past its corner
    centres = np.array([[hw + 1.5 + 1.0, 0.5], diagonal, [0.5, 1.0]])
    boxes = _tracks(centres, np.zeros(3), (2.0, 2.0))
    rep = check_trajectory(np.zeros((3, 2)), boxes, FP, np.full(3, np.pi / 2), continuous=False)
    np.testing.assert_allclose(rep.distance_m[0], [1.5, 5.0, 0.0], atol=1e-6)
    assert rep.hit[0].tolist() == [False, False, True]
    assert rep.min_distance_m == 0.0


def test_distance_reach_and_invalid_boxes_leave_inf():
    """Pairs farther than reach_m + both half diagonals and invalid knots get no distance."""
    boxes = BoxTracks(np.array([[[0.0, 40.0], [0.0, 4.0]]]), np.zeros((1, 2)), np.array([2.0]),
                      np.array([2.0]), np.array([[True, False]]))  # fmt: skip
    rep = check_trajectory(np.zeros((2, 2)), boxes, FP, np.full(2, np.pi / 2), reach_m=5.0)
    assert np.isinf(rep.distance_m).all() and not rep.hit.any() and not rep.swept_hit.any()
    assert np.isnan(rep.first_contact_s)


def _head_on(k: int = 3) -> tuple[np.ndarray, BoxTracks]:
    """Ego at 50 m/s along +y, a car at 50 m/s along -y in the same lane, knots 0.1 s apart:
    the centre gap goes 5 m -> -5 m -> -15 m, so they are apart at every knot (touching needs
    <= (4.084 + 4.5) / 2 = 4.292 m) but pass through each other between knots 0 and 1."""
    ego = np.stack([np.zeros(k), 5.0 * np.arange(k)], axis=-1)
    car = np.stack([np.zeros(k), FP.center_ahead_m + 5.0 - 5.0 * np.arange(k)], axis=-1)
    return ego, _tracks(car, np.full(k, -np.pi / 2))


def test_continuous_collision_catches_head_on_tunnelling_that_knots_miss():
    ego, boxes = _head_on()
    rep = check_trajectory(ego, boxes, FP, np.full(3, np.pi / 2), dt_s=0.1)
    assert not rep.any_hit and not sat_hits(ego, boxes, FP, np.full(3, np.pi / 2)).any()
    assert rep.swept_hit[0].tolist() == [True, False]
    # contact when the 10 m/0.1 s closing gap has shrunk from 5 m to 4.292 m
    expected_s = 0.1 * (5.0 - 0.5 * (FP.length_m + CAR_LW[0])) / 10.0
    assert rep.time_of_contact_s[0, 0] == pytest.approx(expected_s, abs=1e-4)
    assert rep.first_contact_s == pytest.approx(expected_s, abs=1e-4)
    pose = footprint_poses(ego, np.full(3, np.pi / 2), FP)
    box0 = np.r_[boxes.center[0, 0], boxes.yaw[0, 0]]
    box1 = np.r_[boxes.center[0, 1], boxes.yaw[0, 1]]
    frac = conservative_advancement_toc(pose[0], pose[1], box0, box1,
                                        (FP.length_m, FP.width_m), CAR_LW)  # fmt: skip
    assert 0.1 * frac == pytest.approx(expected_s, abs=1e-4)


def test_continuous_off_reports_no_swept_contacts():
    ego, boxes = _head_on()
    rep = check_trajectory(ego, boxes, FP, np.full(3, np.pi / 2), continuous=False)
    assert not rep.any_swept_hit and np.isnan(rep.time_of_contact_s).all()


def test_continuous_collision_matches_conservative_advancement_on_translations():
    """40 random pure translations (any fixed headings, face-aligned ones included) that start
    apart: contact / no contact and the contact fraction agree with the independent
    conservative-advancement reference (to 1e-3 of the interval)."""
    rng = np.random.default_rng(1)
    agree, contacts = 0, 0
    for _ in range(40):
        e0 = np.r_[rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)]
        b0 = np.r_[rng.uniform(-8, 8, 2), rng.choice([0.0, np.pi / 2, rng.uniform(-np.pi, np.pi)])]
        e1 = e0 + np.r_[rng.uniform(-6, 6, 2), 0.0]
        b1 = b0 + np.r_[rng.uniform(-6, 6, 2), 0.0]
        boxes = _tracks(np.stack([b0[:2], b1[:2]]), np.array([b0[2], b1[2]]))
        rep = check_trajectory(np.stack([e0[:2], e1[:2]]), boxes, CENTRED, np.array([e0[2], e1[2]]),
                               dt_s=1.0, distance=False)  # fmt: skip
        if rep.hit[0, 0]:
            continue  # already in contact at the start: nothing to time
        ref = conservative_advancement_toc(e0, e1, b0, b1, (CENTRED.length_m, CENTRED.width_m),
                                           CAR_LW)  # fmt: skip
        got = rep.time_of_contact_s[0, 0]
        assert np.isnan(ref) == np.isnan(got), (e0, e1, b0, b1)
        if not np.isnan(ref):
            assert got == pytest.approx(ref, abs=1e-3)
            contacts += 1
        agree += 1
    assert agree >= 30 and contacts >= 3


def test_trajectory_yaw_along_lines_and_while_stopped():
    t = np.arange(5.0)
    np.testing.assert_allclose(trajectory_yaw(np.stack([t, 0 * t], -1)), 0.0)  # along +x
    np.testing.assert_allclose(trajectory_yaw(np.stack([0 * t, -t], -1)), -np.pi / 2)  # -y
    np.testing.assert_allclose(trajectory_yaw(np.zeros((5, 2))), np.pi / 2)  # never moves
    np.testing.assert_allclose(trajectory_yaw(np.zeros((4, 2)), initial_yaw=1.0), 1.0)
    # moves along +x, then stops: the last heading is held
    stop = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(trajectory_yaw(stop), 0.0)
    # waits, then drives along +x: +y (initial) until the first knot that moves
    start = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(trajectory_yaw(start), [np.pi / 2, np.pi / 2, 0.0, 0.0, 0.0])


def test_trajectory_yaw_follows_a_circle():
    """Points on a unit-speed circle of radius 10 m: the central difference is the tangent."""
    th = np.linspace(0.0, 1.0, 11)
    xy = 10.0 * np.stack([np.cos(th), np.sin(th)], -1)
    yaw = trajectory_yaw(xy)
    np.testing.assert_allclose(yaw[1:-1], th[1:-1] + np.pi / 2, atol=1e-12)
    assert trajectory_yaw(xy[:1]).tolist() == [np.pi / 2]


def test_shape_errors_name_the_problem():
    with pytest.raises(ValueError, match="trajectory_yaw"):
        trajectory_yaw(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"BoxTracks\.yaw"):
        BoxTracks(np.zeros((1, 3, 2)), np.zeros((1, 2)), np.ones(1), np.ones(1),
                  np.ones((1, 3), bool))  # fmt: skip
    with pytest.raises(ValueError, match="check_trajectory"):
        check_trajectory(np.zeros((4, 2)), _tracks(np.zeros((3, 2)), np.zeros(3)))
    with pytest.raises(ValueError, match="finite"):
        check_trajectory(np.full((3, 2), np.nan), _tracks(np.zeros((3, 2)), np.zeros(3)))
    with pytest.raises(ValueError, match="EgoFootprint"):
        EgoFootprint(0.0, 1.0)
