"""SE(2)/SE(3) transforms, quaternions and box corners for numpy arrays and torch tensors.

Every function dispatches on its inputs: numpy in -> numpy out; if any input is a torch tensor,
all inputs are converted to that tensor's device and the promoted floating dtype, and the result
is a tensor. Integer inputs become float64 (numpy) or torch's default float dtype. torch is
imported lazily, never at module import, so the numpy-only ``refine`` package can use this module.
Leading batch dimensions ``...`` broadcast against each other everywhere.

Conventions:
- Quaternions are ``[w, x, y, z]`` (nuScenes / pyquaternion order) and unit norm; the functions
  that build one return ``w >= 0``.
- Frames: nuScenes global: x east, y north, z up. nuScenes ego: x forward, y left, z up.
  LiDAR_TOP (= our planning frame): x right, y forward, z up. Camera: x right, y down, z forward.
- yaw: radians, counter-clockwise about +z, measured from the +x axis of the frame in question.
- ``T_parent_from_child`` is a (..., 4, 4) matrix mapping child-frame points to parent-frame
  points: nuScenes ``calibrated_sensor`` (rotation, translation) is T_ego_from_sensor and
  ``ego_pose`` is T_global_from_ego. 2D transforms are the (..., 3, 3) analogue. Compose with
  ``@``: ``T_lidar_from_global = invert_rigid(T_global_from_ego @ T_ego_from_lidar)``.
- Boxes: centre, size ``wlh`` = (width, length, height) in metres (nuScenes order), yaw of the
  length axis.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, TypeVar, Union

import numpy as np

if TYPE_CHECKING:
    import torch

ArrayT = TypeVar("ArrayT", np.ndarray, "torch.Tensor")
"""An array: numpy in gives numpy out, torch in gives torch out."""

Operand = Union[np.ndarray, "torch.Tensor", float]
"""A secondary argument: an array of either kind or a Python number (broadcast to the first)."""

__all__ = [
    "box_corners_2d",
    "box_corners_3d",
    "heading_from_xy",
    "invert_rigid",
    "invert_se2",
    "matrix_to_quaternion",
    "quaternion_multiply",
    "quaternion_to_matrix",
    "quaternion_to_yaw",
    "rigid_transform",
    "rotate_2d",
    "se2_matrix",
    "transform_points",
    "transform_points_2d",
    "transform_yaw",
    "wrap_angle",
    "yaw_to_quaternion",
]


# --------------------------------------------------------------------------- dispatch helpers


def _is_torch(x: object) -> bool:
    return type(x).__module__.startswith("torch")


def _prep(*xs: Any) -> tuple[Any, list[Any]]:
    """Namespace (numpy or torch) and the inputs as float arrays of one dtype (and device)."""
    tensors = [x for x in xs if _is_torch(x)]
    if tensors:
        import torch

        dtype = tensors[0].dtype
        for t in tensors[1:]:
            dtype = torch.promote_types(dtype, t.dtype)
        if not dtype.is_floating_point:
            dtype = torch.get_default_dtype()
        device = tensors[0].device
        return torch, [torch.as_tensor(x, dtype=dtype, device=device) for x in xs]
    arrays = [x for x in xs if isinstance(x, np.ndarray | np.generic)]
    np_dtype = np.result_type(*arrays) if arrays else np.dtype(np.float64)
    if not np.issubdtype(np_dtype, np.floating):
        np_dtype = np.dtype(np.float64)
    return np, [np.asarray(x, dtype=np_dtype) for x in xs]


def _broadcast(xp: Any, *xs: Any) -> list[Any]:
    if xp is np:
        return list(np.broadcast_arrays(*xs))
    return list(xp.broadcast_tensors(*xs))


def _matrix(xp: Any, rows: list[list[Any]]) -> Any:
    """Stack a nested list of equally shaped (...) arrays into a (..., R, C) array."""
    return xp.stack([xp.stack(row, axis=-1) for row in rows], axis=-2)


def _rot2(xp: Any, yaw: Any) -> Any:
    """(...) yaw [rad] -> (..., 2, 2) rotation matrix."""
    c, s = xp.cos(yaw), xp.sin(yaw)
    return _matrix(xp, [[c, -s], [s, c]])


# --------------------------------------------------------------------------- angles, quaternions


def wrap_angle(a: ArrayT) -> ArrayT:
    """Wrap angles [rad] of any shape into [-pi, pi)."""
    xp, (a,) = _prep(a)
    out = (a + math.pi) % (2.0 * math.pi) - math.pi
    # Rounding can land exactly on +pi (e.g. for a tiny negative a + pi): fold it to -pi.
    return xp.where(out >= math.pi, out - 2.0 * math.pi, out)


def yaw_to_quaternion(yaw: ArrayT) -> ArrayT:
    """(...) yaw [rad] -> (..., 4) quaternion [w, x, y, z] of the rotation about +z, w >= 0.

    Equals pyquaternion ``Quaternion(axis=[0, 0, 1], angle=yaw)`` up to sign.
    """
    xp, (yaw,) = _prep(yaw)
    half = wrap_angle(yaw) / 2.0
    zero = xp.zeros_like(half)
    return xp.stack([xp.cos(half), zero, zero, xp.sin(half)], axis=-1)


def quaternion_to_yaw(q: ArrayT) -> ArrayT:
    """(..., 4) quaternion [w, x, y, z] -> (...) yaw [rad] in [-pi, pi].

    Yaw of the rotated x axis projected on the xy plane, as nuscenes-devkit ``quaternion_yaw``.
    Scale invariant, so a slightly non-unit quaternion gives the yaw of its normalised version.
    """
    xp, (q,) = _prep(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return xp.arctan2(2.0 * (x * y + w * z), w * w + x * x - y * y - z * z)


def quaternion_to_matrix(q: ArrayT) -> ArrayT:
    """(..., 4) quaternion [w, x, y, z] -> (..., 3, 3) rotation matrix (q is normalised first)."""
    xp, (q,) = _prep(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return _matrix(
        xp,
        [
            [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
        ],
    )


def matrix_to_quaternion(R: ArrayT) -> ArrayT:
    """(..., 3, 3) rotation matrix -> (..., 4) unit quaternion [w, x, y, z] with w >= 0.

    Shepperd's method: of the four algebraically equivalent formulas, each batch element uses
    the one with the largest (best conditioned) denominator.
    """
    xp, (R,) = _prep(R)
    m = [[R[..., i, j] for j in range(3)] for i in range(3)]
    tr = [
        1.0 + m[0][0] + m[1][1] + m[2][2],
        1.0 + m[0][0] - m[1][1] - m[2][2],
        1.0 - m[0][0] + m[1][1] - m[2][2],
        1.0 - m[0][0] - m[1][1] + m[2][2],
    ]
    # Row i equals 4 * q_i * q for a unit q.
    rows = [
        [tr[0], m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]],
        [m[2][1] - m[1][2], tr[1], m[1][0] + m[0][1], m[0][2] + m[2][0]],
        [m[0][2] - m[2][0], m[1][0] + m[0][1], tr[2], m[1][2] + m[2][1]],
        [m[1][0] - m[0][1], m[0][2] + m[2][0], m[1][2] + m[2][1], tr[3]],
    ]
    best = xp.stack(tr, axis=-1).argmax(-1)
    q = xp.stack(rows[0], axis=-1)
    for i in range(1, 4):
        q = xp.where((best == i)[..., None], xp.stack(rows[i], axis=-1), q)
    # |4 q_i q| = 4 |q_i| for a unit q, so normalising the chosen row yields sign(q_i) * q.
    q = q / xp.sqrt((q * q).sum(-1))[..., None]
    return xp.where(q[..., :1] < 0.0, -q, q)


def quaternion_multiply(a: ArrayT, b: ArrayT) -> ArrayT:
    """Hamilton product a * b of (..., 4) quaternions [w, x, y, z] (apply b first, then a)."""
    xp, (a, b) = _prep(a, b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


# --------------------------------------------------------------------------- SE(3)


def rigid_transform(rotation_wxyz: ArrayT, translation: ArrayT) -> ArrayT:
    """(..., 4) quaternion [w, x, y, z] and (..., 3) translation [m] -> (..., 4, 4) matrix.

    With nuScenes ``calibrated_sensor`` fields this is T_ego_from_sensor, with ``ego_pose``
    fields T_global_from_ego.
    """
    xp, (q, t) = _prep(rotation_wxyz, translation)
    R = quaternion_to_matrix(q)
    batch: tuple[int, ...] = xp.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    return _assemble(xp, xp.broadcast_to(R, (*batch, 3, 3)), xp.broadcast_to(t, (*batch, 3)))


def _assemble(xp: Any, R: Any, t: Any) -> Any:
    """(..., d, d) rotation and (..., d) translation -> (..., d+1, d+1) homogeneous matrix."""
    d = R.shape[-1]
    top = xp.concatenate([R, t[..., None]], axis=-1)
    bottom = xp.zeros_like(top[..., :1, :])
    bottom[..., 0, d] = 1.0
    return xp.concatenate([top, bottom], axis=-2)


def invert_rigid(T: ArrayT) -> ArrayT:
    """Inverse of (..., 4, 4) rigid transforms: T_b_from_a -> T_a_from_b, via R^T (no solve)."""
    xp, (T,) = _prep(T)
    Rt = T[..., :3, :3].swapaxes(-1, -2)
    return _assemble(xp, Rt, -(Rt @ T[..., :3, 3:])[..., 0])


def transform_points(T: ArrayT, points: ArrayT) -> ArrayT:
    """Apply (..., 4, 4) T_parent_from_child to (..., N, 3) child-frame points [m].

    Returns (..., N, 3) points in the parent frame.
    """
    _, (T, points) = _prep(T, points)
    return points @ T[..., :3, :3].swapaxes(-1, -2) + T[..., None, :3, 3]


def transform_yaw(T: ArrayT, yaw: Operand) -> ArrayT:
    """Heading [rad] in the parent frame of a child-frame planar heading ``yaw`` (...).

    The unit direction (cos yaw, sin yaw, 0) is rotated by T's (..., 4, 4) rotation and its
    yaw in the parent xy plane is returned in [-pi, pi): this equals wrap(yaw + yaw of T) for a
    rotation about z only, and matches nuscenes-devkit ``Box.rotate`` + ``quaternion_yaw`` for
    any rotation (e.g. a sensor with small roll and pitch).
    """
    xp, (T, yaw) = _prep(T, yaw)
    R = T[..., :3, :3]
    c, s = xp.cos(yaw), xp.sin(yaw)
    dx = R[..., 0, 0] * c + R[..., 0, 1] * s
    dy = R[..., 1, 0] * c + R[..., 1, 1] * s
    return wrap_angle(xp.arctan2(dy, dx))


# --------------------------------------------------------------------------- SE(2)


def se2_matrix(x: ArrayT, y: Operand, yaw: Operand) -> ArrayT:
    """(...) position [m] and yaw [rad] of a child frame in its parent -> (..., 3, 3) matrix."""
    xp, arrays = _prep(x, y, yaw)
    x, y, yaw = _broadcast(xp, *arrays)
    return _assemble(xp, _rot2(xp, yaw), xp.stack([x, y], axis=-1))


def invert_se2(T: ArrayT) -> ArrayT:
    """Inverse of (..., 3, 3) SE(2) transforms, via R^T (no solve)."""
    xp, (T,) = _prep(T)
    Rt = T[..., :2, :2].swapaxes(-1, -2)
    return _assemble(xp, Rt, -(Rt @ T[..., :2, 2:])[..., 0])


def transform_points_2d(T: ArrayT, points: ArrayT) -> ArrayT:
    """Apply (..., 3, 3) T_parent_from_child to (..., N, 2) child-frame points [m]."""
    _, (T, points) = _prep(T, points)
    return points @ T[..., :2, :2].swapaxes(-1, -2) + T[..., None, :2, 2]


def rotate_2d(points: ArrayT, yaw: Operand) -> ArrayT:
    """Rotate (..., N, 2) points counter-clockwise by (...) yaw [rad] about the origin."""
    xp, (points, yaw) = _prep(points, yaw)
    return points @ _rot2(xp, yaw).swapaxes(-1, -2)


# --------------------------------------------------------------------------- boxes, headings

# (x, y, z) signs of the 8 corners in nuscenes-devkit ``Box.corners()`` order.
_CORNER_SIGNS_3D = (
    (1, 1, 1),
    (1, -1, 1),
    (1, -1, -1),
    (1, 1, -1),
    (-1, 1, 1),
    (-1, -1, 1),
    (-1, -1, -1),
    (-1, 1, -1),
)


def box_corners_2d(center: ArrayT, length: Operand, width: Operand, yaw: Operand) -> ArrayT:
    """(..., 4, 2) footprint corners [m] of boxes, counter-clockwise from front-right.

    ``center`` (..., 2) [m], ``length`` along the heading and ``width`` (...) [m], ``yaw`` (...)
    [rad], all in one frame. Box-frame corners (+x = heading) are (+l/2, -w/2), (+l/2, +w/2),
    (-l/2, +w/2), (-l/2, -w/2).
    """
    xp, (center, length, width, yaw) = _prep(center, length, width, yaw)
    hl, hw = length / 2.0, width / 2.0
    hl, hw = _broadcast(xp, hl, hw)
    local = _matrix(xp, [[hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw]])
    return rotate_2d(local, yaw) + center[..., None, :]


def box_corners_3d(center: ArrayT, wlh: ArrayT, yaw: Operand) -> ArrayT:
    """(..., 8, 3) corners [m] of upright boxes, in nuscenes-devkit ``Box.corners()`` order.

    ``center`` (..., 3) [m], ``wlh`` (..., 3) = width, length, height [m], ``yaw`` (...) [rad]
    about +z. The first four corners face forward (+l/2), the last four backward; within each
    four: (+w/2, +h/2), (-w/2, +h/2), (-w/2, -h/2), (+w/2, -h/2) in box-frame (y, z).
    """
    xp, (center, wlh, yaw) = _prep(center, wlh, yaw)
    hw, hl, hh = wlh[..., 0] / 2.0, wlh[..., 1] / 2.0, wlh[..., 2] / 2.0
    local = _matrix(xp, [[sx * hl, sy * hw, sz * hh] for sx, sy, sz in _CORNER_SIGNS_3D])
    xy: Any = rotate_2d(local[..., :2], yaw)
    z = xp.broadcast_to(local[..., 2:], (*xy.shape[:-1], 1))
    return xp.concatenate([xy, z], axis=-1) + center[..., None, :]


def heading_from_xy(xy: ArrayT, start_xy: ArrayT, min_step_m: float = 1e-3) -> ArrayT:
    """(..., T) headings [rad] along a (..., T, 2) path [m] that starts at (..., 2) ``start_xy``.

    Element t is the yaw of the segment p_{t-1} -> p_t (p_{-1} = ``start_xy``), in the path's
    frame. A segment shorter than ``min_step_m`` [m] repeats the previous valid heading; before
    the first valid segment (e.g. a vehicle standing still) the heading is 0, i.e. the frame's
    +x axis.
    """
    xp, (xy, start_xy) = _prep(xy, start_xy)
    batch: tuple[int, ...] = xp.broadcast_shapes(xy.shape[:-2], start_xy.shape[:-1])
    path: Any = xp.broadcast_to(xy, (*batch, *xy.shape[-2:]))
    start: Any = xp.broadcast_to(start_xy[..., None, :], (*batch, 1, 2))
    prev = xp.concatenate([start, path[..., :-1, :]], axis=-2)[..., : path.shape[-2], :]
    d = path - prev
    raw = xp.arctan2(d[..., 1], d[..., 0])
    valid = (d * d).sum(-1) >= min_step_m * min_step_m
    steps = xp.arange(raw.shape[-1]) if xp is np else xp.arange(raw.shape[-1], device=raw.device)
    last = xp.where(valid, steps, -1)  # index of the latest valid segment so far
    if xp is np:
        last = np.maximum.accumulate(last, axis=-1)
        picked = np.take_along_axis(raw, np.maximum(last, 0), axis=-1)
    else:
        last = xp.cummax(last, dim=-1).values
        picked = xp.gather(raw, -1, last.clamp(min=0))
    return xp.where(last >= 0, picked, xp.zeros_like(raw))
