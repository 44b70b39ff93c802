"""Tests for ppad_opt.geometry: hand-derived cases, devkit agreement, round-trip properties."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from nuscenes.eval.common.utils import quaternion_yaw
from nuscenes.utils.data_classes import Box
from pyquaternion import Quaternion

from ppad_opt import geometry as g

FAST = settings(max_examples=60, deadline=None)
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
angles = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_quaternions(draw: st.DrawFn) -> np.ndarray:
    q = draw(arrays(np.float64, 4, elements=st.floats(-1.0, 1.0)))
    n = float(np.linalg.norm(q))
    if n < 1e-2:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return q / n


@st.composite
def rigid_transforms(draw: st.DrawFn) -> np.ndarray:
    q = draw(unit_quaternions())
    t = draw(arrays(np.float64, 3, elements=finite))
    return g.rigid_transform(q, t)


def angle_close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(math.remainder(a - b, 2 * math.pi)) <= tol


def random_quaternions(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


# --------------------------------------------------------------------------- angles


def test_wrap_angle_hand_values() -> None:
    a = np.array([0.0, math.pi, -math.pi, 1.5 * math.pi, -1.5 * math.pi, 7.0])
    expected = np.array([0.0, -math.pi, -math.pi, -0.5 * math.pi, 0.5 * math.pi, 7.0 - 2 * math.pi])
    np.testing.assert_allclose(g.wrap_angle(a), expected, atol=1e-12)


@FAST
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_is_in_range_and_congruent(a: float) -> None:
    w = float(g.wrap_angle(np.array(a)))
    assert -math.pi <= w < math.pi
    assert angle_close(w, a)


def test_wrap_angle_rounding_never_returns_plus_pi() -> None:
    a = np.nextafter(-math.pi, 0.0) - 2 * math.pi  # (a + pi) % 2pi rounds up to exactly 2pi
    assert -math.pi <= float(g.wrap_angle(np.array(a))) < math.pi


# --------------------------------------------------------------------------- quaternions


def test_yaw_quarter_turn_rotates_x_to_y() -> None:
    q = g.yaw_to_quaternion(np.array(math.pi / 2))
    np.testing.assert_allclose(q, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(g.quaternion_to_matrix(q) @ [1.0, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(
        g.rotate_2d(np.array([[1.0, 0.0]]), math.pi / 2), [[0, 1]], atol=1e-12
    )


def test_lidar_top_rotation_maps_lidar_forward_to_ego_forward() -> None:
    # A nuScenes-like LiDAR_TOP calibration: lidar +y (forward) is ego +x, lidar +x is ego -y.
    q = np.array([0.7071, 0.0, 0.0, -0.7071])
    T_ego_from_lidar = g.rigid_transform(q, np.array([0.94, 0.0, 1.84]))
    pts = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    expected = np.array([[1.94, 0.0, 1.84], [0.94, -1.0, 1.84]])
    np.testing.assert_allclose(g.transform_points(T_ego_from_lidar, pts), expected, atol=1e-4)
    # Heading "forward" is pi/2 in the lidar frame and 0 in the ego frame.
    assert abs(float(g.transform_yaw(T_ego_from_lidar, np.array(math.pi / 2)))) < 1e-4
    assert math.isclose(float(g.quaternion_to_yaw(q)), -math.pi / 2, abs_tol=1e-4)


def test_quaternion_functions_agree_with_pyquaternion_and_devkit() -> None:
    qs = random_quaternions(50)
    R = g.quaternion_to_matrix(qs)
    yaws = g.quaternion_to_yaw(qs)
    for q, r, yaw in zip(qs, R, yaws, strict=True):
        np.testing.assert_allclose(r, Quaternion(q).rotation_matrix, atol=1e-12)
        assert math.isclose(yaw, quaternion_yaw(Quaternion(q)), abs_tol=1e-12)
    # A non-unit quaternion gives the yaw of its normalised version.
    np.testing.assert_allclose(g.quaternion_to_yaw(3.0 * qs), yaws, atol=1e-12)


def test_quaternion_multiply_agrees_with_pyquaternion_and_matrix_product() -> None:
    a, b = random_quaternions(20, seed=1), random_quaternions(20, seed=2)
    ab = g.quaternion_multiply(a, b)
    for qa, qb, qab in zip(a, b, ab, strict=True):
        np.testing.assert_allclose(qab, (Quaternion(qa) * Quaternion(qb)).elements, atol=1e-12)
    np.testing.assert_allclose(
        g.quaternion_to_matrix(ab),
        g.quaternion_to_matrix(a) @ g.quaternion_to_matrix(b),
        atol=1e-12,
    )


@FAST
@given(unit_quaternions())
def test_quaternion_matrix_round_trip_up_to_sign(q: np.ndarray) -> None:
    back = g.matrix_to_quaternion(g.quaternion_to_matrix(q))
    assert back[0] >= 0.0
    assert math.isclose(float(np.linalg.norm(back)), 1.0, abs_tol=1e-12)
    assert math.isclose(abs(float(back @ q)), 1.0, abs_tol=1e-9)


def test_matrix_to_quaternion_half_turns() -> None:
    # w = 0 for half turns: the formula based on the trace alone would divide by zero.
    for axis in np.eye(3):
        q = np.concatenate([[0.0], axis])
        back = g.matrix_to_quaternion(g.quaternion_to_matrix(q))
        assert math.isclose(abs(float(back @ q)), 1.0, abs_tol=1e-12)


@FAST
@given(angles)
def test_yaw_quaternion_round_trip(yaw: float) -> None:
    q = g.yaw_to_quaternion(np.array(yaw))
    assert q[0] >= 0.0
    assert angle_close(float(g.quaternion_to_yaw(q)), yaw)
    ref = Quaternion(axis=[0, 0, 1], angle=yaw).elements
    assert math.isclose(abs(float(q @ ref)), 1.0, abs_tol=1e-12)


# --------------------------------------------------------------------------- SE(3)


@FAST
@given(rigid_transforms())
def test_invert_rigid_is_inverse(T: np.ndarray) -> None:
    np.testing.assert_allclose(g.invert_rigid(T) @ T, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(T @ g.invert_rigid(T), np.eye(4), atol=1e-9)


@FAST
@given(rigid_transforms(), arrays(np.float64, (5, 3), elements=finite))
def test_ego_to_global_to_ego_is_identity(T_global_from_ego: np.ndarray, pts: np.ndarray) -> None:
    in_global = g.transform_points(T_global_from_ego, pts)
    back = g.transform_points(g.invert_rigid(T_global_from_ego), in_global)
    np.testing.assert_allclose(back, pts, atol=1e-8)
    homogeneous = np.concatenate([pts, np.ones((5, 1))], axis=-1) @ T_global_from_ego.T
    np.testing.assert_allclose(in_global, homogeneous[:, :3], atol=1e-9)


@FAST
@given(unit_quaternions(), angles)
def test_transform_yaw_matches_rotated_direction_vector(q: np.ndarray, yaw: float) -> None:
    T = g.rigid_transform(q, np.zeros(3))
    d = g.quaternion_to_matrix(q) @ [math.cos(yaw), math.sin(yaw), 0.0]
    if math.hypot(d[0], d[1]) < 1e-6:
        return  # direction maps onto the z axis: yaw undefined
    assert angle_close(float(g.transform_yaw(T, np.array(yaw))), math.atan2(d[1], d[0]))


def test_transform_yaw_agrees_with_devkit_box_rotate() -> None:
    qs, yaws = random_quaternions(20, seed=3), np.linspace(-3.0, 3.0, 20)
    got = g.transform_yaw(g.rigid_transform(qs, np.zeros(3)), yaws)
    for q, yaw, y in zip(qs, yaws, got, strict=True):
        box = Box([0.0, 0.0, 0.0], [2.0, 4.0, 1.5], Quaternion(axis=[0, 0, 1], angle=yaw))
        box.rotate(Quaternion(q))
        assert angle_close(y, quaternion_yaw(box.orientation))


@FAST
@given(angles, angles)
def test_transform_yaw_adds_planar_rotation(yaw_T: float, yaw: float) -> None:
    T = g.rigid_transform(g.yaw_to_quaternion(np.array(yaw_T)), np.array([1.0, 2.0, 3.0]))
    got = float(g.transform_yaw(T, np.array(yaw)))
    assert -math.pi <= got < math.pi
    assert angle_close(got, yaw_T + yaw)


# --------------------------------------------------------------------------- SE(2)


def test_se2_hand_values() -> None:
    T = g.se2_matrix(np.array(1.0), 2.0, math.pi / 2)
    np.testing.assert_allclose(T, [[0, -1, 1], [1, 0, 2], [0, 0, 1]], atol=1e-12)
    pts = np.array([[1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(g.transform_points_2d(T, pts), [[1, 3], [1, 2]], atol=1e-12)
    np.testing.assert_allclose(
        g.transform_points_2d(g.invert_se2(T), np.array([[1.0, 3.0]])), [[1, 0]], atol=1e-12
    )


@FAST
@given(finite, finite, angles, arrays(np.float64, (4, 2), elements=finite))
def test_se2_agrees_with_planar_se3(x: float, y: float, yaw: float, pts: np.ndarray) -> None:
    T2 = g.se2_matrix(np.array(x), y, yaw)
    T3 = g.rigid_transform(g.yaw_to_quaternion(np.array(yaw)), np.array([x, y, 0.0]))
    pts3 = np.concatenate([pts, np.zeros((4, 1))], axis=-1)
    np.testing.assert_allclose(
        g.transform_points_2d(T2, pts), g.transform_points(T3, pts3)[:, :2], atol=1e-8
    )
    np.testing.assert_allclose(g.invert_se2(T2) @ T2, np.eye(3), atol=1e-9)


# --------------------------------------------------------------------------- boxes, headings


def test_box_corners_2d_hand_values() -> None:
    c0 = g.box_corners_2d(np.zeros(2), 4.0, 2.0, 0.0)
    np.testing.assert_allclose(c0, [[2, -1], [2, 1], [-2, 1], [-2, -1]])
    c90 = g.box_corners_2d(np.array([10.0, 0.0]), 4.0, 2.0, math.pi / 2)
    np.testing.assert_allclose(c90, [[11, 2], [9, 2], [9, -2], [11, -2]], atol=1e-12)


@FAST
@given(arrays(np.float64, 2, elements=finite), st.floats(0.1, 20), st.floats(0.1, 5), angles)
def test_box_corners_2d_counter_clockwise_with_area_lw(
    center: np.ndarray, length: float, width: float, yaw: float
) -> None:
    c = g.box_corners_2d(center, length, width, yaw)
    x, y = c[:, 0], c[:, 1]
    signed_area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    assert math.isclose(signed_area, length * width, rel_tol=1e-6, abs_tol=1e-6)
    np.testing.assert_allclose(c.mean(0), center, atol=1e-9)


def test_box_corners_3d_matches_devkit_box_corners() -> None:
    rng = np.random.default_rng(4)
    center, wlh, yaw = (
        rng.normal(size=(30, 3)) * 50,
        rng.uniform(0.5, 6, (30, 3)),
        rng.uniform(-4, 4, 30),
    )
    ours = g.box_corners_3d(center, wlh, yaw)
    for i in range(30):
        box = Box(center[i], wlh[i], Quaternion(axis=[0, 0, 1], angle=yaw[i]))
        np.testing.assert_allclose(ours[i], box.corners().T, atol=1e-9)


def test_heading_from_xy_hand_values() -> None:
    path = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(g.heading_from_xy(path, np.zeros(2)), [0, 0, math.pi / 2, math.pi])


def test_heading_from_xy_standing_start_is_zero_then_repeats() -> None:
    path = np.array([[0.0, 0.0], [0.0, 0.0005], [0.0, 1.0], [0.0, 1.0002]])
    np.testing.assert_allclose(
        g.heading_from_xy(path, np.zeros(2)), [0, 0, math.pi / 2, math.pi / 2]
    )
    coarse = g.heading_from_xy(path, np.zeros(2), min_step_m=2.0)
    np.testing.assert_allclose(coarse, np.zeros(4))


def test_heading_from_xy_broadcasts_start_over_batch() -> None:
    starts = np.array([[0.0, 0.0], [2.0, 0.0]])
    out = g.heading_from_xy(np.array([[1.0, 0.0]]), starts)
    np.testing.assert_allclose(out, [[0.0], [math.pi]])
    assert g.heading_from_xy(np.zeros((3, 0, 2)), np.zeros(2)).shape == (3, 0)


# --------------------------------------------------------------------------- numpy / torch


def _cases() -> list[tuple[str, Callable[..., Any], tuple[np.ndarray, ...]]]:
    rng = np.random.default_rng(5)
    q, t = random_quaternions(6, seed=6), rng.normal(size=(6, 3))
    T = g.rigid_transform(q, t)
    T2 = g.se2_matrix(rng.normal(size=6), rng.normal(size=6), rng.normal(size=6))
    yaw, pts3, pts2 = rng.uniform(-9, 9, 6), rng.normal(size=(6, 5, 3)), rng.normal(size=(6, 5, 2))
    return [
        ("wrap_angle", g.wrap_angle, (yaw,)),
        ("yaw_to_quaternion", g.yaw_to_quaternion, (yaw,)),
        ("quaternion_to_yaw", g.quaternion_to_yaw, (q,)),
        ("quaternion_to_matrix", g.quaternion_to_matrix, (q,)),
        ("matrix_to_quaternion", g.matrix_to_quaternion, (g.quaternion_to_matrix(q),)),
        ("quaternion_multiply", g.quaternion_multiply, (q, q[::-1].copy())),
        ("rigid_transform", g.rigid_transform, (q, t)),
        ("invert_rigid", g.invert_rigid, (T,)),
        ("transform_points", g.transform_points, (T, pts3)),
        ("transform_yaw", g.transform_yaw, (T, yaw)),
        ("se2_matrix", g.se2_matrix, (t[:, 0], t[:, 1], yaw)),
        ("invert_se2", g.invert_se2, (T2,)),
        ("transform_points_2d", g.transform_points_2d, (T2, pts2)),
        ("rotate_2d", g.rotate_2d, (pts2, yaw)),
        ("box_corners_2d", g.box_corners_2d, (t[:, :2], np.abs(t[:, 0]), np.abs(t[:, 1]), yaw)),
        ("box_corners_3d", g.box_corners_3d, (t, np.abs(t) + 0.1, yaw)),
        ("heading_from_xy", g.heading_from_xy, (np.cumsum(pts2, axis=-2), t[:, :2])),
    ]


@pytest.mark.parametrize("name, fn, args", _cases(), ids=[c[0] for c in _cases()])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_torch_matches_numpy_and_keeps_dtype(
    name: str, fn: Callable[..., Any], args: tuple[np.ndarray, ...], dtype: torch.dtype
) -> None:
    expected = fn(*args)
    got = fn(*(torch.as_tensor(a, dtype=dtype) for a in args))
    assert isinstance(got, torch.Tensor) and got.dtype == dtype
    np_dtype = np.float64 if dtype == torch.float64 else np.float32
    expected32 = fn(*(a.astype(np_dtype) for a in args))
    assert expected32.dtype == np_dtype
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-9 if dtype == torch.float64 else 1e-4)


@pytest.mark.parametrize("name, fn, args", _cases(), ids=[c[0] for c in _cases()])
def test_torch_keeps_device(
    name: str, fn: Callable[..., Any], args: tuple[np.ndarray, ...]
) -> None:
    # The meta device runs shapes only: a stray CPU tensor inside a function would raise.
    got = fn(*(torch.as_tensor(a).to("meta") for a in args))
    assert got.device.type == "meta" and got.shape == fn(*args).shape


def test_mixed_inputs_follow_the_tensor() -> None:
    out = g.box_corners_2d(torch.zeros(2, dtype=torch.float64), 4.0, np.array(2.0), 0.0)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float64
    assert g.wrap_angle(np.array([1, 2])).dtype == np.float64  # ints become floats


def test_batch_dims_broadcast() -> None:
    q, t = random_quaternions(5), np.zeros(3)
    assert g.rigid_transform(q, t).shape == (5, 4, 4)
    T = g.rigid_transform(q.reshape(5, 1, 4), np.zeros((1, 2, 3)))
    assert T.shape == (5, 2, 4, 4)
    assert g.transform_points(T, np.zeros((2, 7, 3))).shape == (5, 2, 7, 3)
    assert g.transform_yaw(T, np.zeros(2)).shape == (5, 2)
    corners = g.box_corners_2d(np.zeros((2, 3, 2)), 4.0, np.ones(3), np.zeros((2, 1)))
    assert corners.shape == (2, 3, 4, 2)
    assert g.box_corners_3d(np.zeros(3), np.ones(3), np.zeros(4)).shape == (4, 8, 3)
    assert g.se2_matrix(np.zeros(3), 0.0, np.zeros((2, 1))).shape == (2, 3, 3, 3)
    assert g.rotate_2d(np.ones((4, 6, 2)), np.zeros(4)).shape == (4, 6, 2)


def test_gradients_flow_through_torch_paths() -> None:
    xy = torch.tensor([[1.0, 0.5], [2.0, 1.5], [2.5, 3.0]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: g.heading_from_xy(p, torch.zeros(2)), (xy,))
    yaw = torch.tensor([0.3, -2.0], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a: g.box_corners_2d(torch.zeros(2), 4.0, 2.0, a), (yaw,))


def test_module_imports_and_runs_without_torch() -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "from ppad_opt import geometry as g\n"
        "assert g.box_corners_2d(np.zeros(2), 4.0, 2.0, 0.0).shape == (4, 2)\n"
        "assert 'torch' not in sys.modules or sys.modules['torch'] is None\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
