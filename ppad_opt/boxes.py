"""Oriented rectangles in the plane (numpy, float64): corners and the separating-axis test.

Plain box geometry shared by the metrics' exact `box` collision detector
(`ppad_opt.metrics.collision`), the predicted-agent collisions, the BEV pictures and the refine
layer's checks (`refine/checks.py`, `refine/fcl_check.py`), so the optimisation layer depends
on the core only. Corner order: that of `geometry.box_corners_2d` (front-right, front-left,
rear-left, rear-right); all lengths [m], yaw [rad] CCW from +x.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rect_corners", "sat_overlap", "sat_overlap_centred"]

_SIGN_L = np.array([1.0, 1.0, -1.0, -1.0])  # corner order of geometry.box_corners_2d
_SIGN_W = np.array([-1.0, 1.0, 1.0, -1.0])


def rect_corners(
    center: np.ndarray, length: np.ndarray | float, width: np.ndarray | float, yaw: np.ndarray
) -> np.ndarray:
    """(..., 4, 2) corners [m] of rectangles, the order of `geometry.box_corners_2d`
    (front-right, front-left, rear-left, rear-right); center (..., 2), length/width/yaw (...)."""
    c, s = np.cos(yaw), np.sin(yaw)
    hl, hw = np.multiply(length, 0.5), np.multiply(width, 0.5)
    lx, ly, wx, wy = hl * c, hl * s, -hw * s, hw * c
    out = np.empty((*np.shape(yaw), 4, 2))
    out[..., 0] = center[..., :1] + _SIGN_L * lx[..., None] + _SIGN_W * wx[..., None]
    out[..., 1] = center[..., 1:2] + _SIGN_L * ly[..., None] + _SIGN_W * wy[..., None]
    return out


def sat_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...) signed SAT margin [m] of rectangles a, b (..., 4, 2) (corners in order), broadcast.

    The minimum, over the 2 edge normals of each rectangle, of the overlap of their
    projections: > 0 iff they overlap (then it is the penetration depth), <= 0 iff a
    separating axis exists (then -value is a lower bound of their distance, exact when the
    closest features are parallel edges).
    """
    margin: np.ndarray | None = None
    for box in (a, b):
        for e in (box[..., 1, :] - box[..., 0, :], box[..., 2, :] - box[..., 1, :]):
            n = e / np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-12)
            # a rectangle's edge directions are its edge normals
            pa = (a * n[..., None, :]).sum(-1)  # (..., 4)
            pb = (b * n[..., None, :]).sum(-1)
            ov = np.minimum(pa.max(-1), pb.max(-1)) - np.maximum(pa.min(-1), pb.min(-1))
            margin = ov if margin is None else np.minimum(margin, ov)
    assert margin is not None
    return margin


def sat_overlap_centred(
    center_a: np.ndarray,
    yaw_a: np.ndarray,
    half_a: np.ndarray,
    center_b: np.ndarray,
    yaw_b: np.ndarray,
    half_b: np.ndarray,
) -> np.ndarray:
    """`sat_overlap` of rectangles given by centre (..., 2) [m], yaw (...) [rad] and half
    length / width (..., 2) [m], broadcast, without their corners: the same value.

    On a unit axis n a rectangle projects to [c . n - r, c . n + r], r = hl |n . u| +
    hw |n . w|; two such intervals overlap by min(r_a + r_b - |n . (c_b - c_a)|, 2 r_a,
    2 r_b) (the last two when one contains the other), and the axes are the 4 edge
    directions.
    """
    ca, sa, cb, sb = np.cos(yaw_a), np.sin(yaw_a), np.cos(yaw_b), np.sin(yaw_b)
    dx, dy = center_b[..., 0] - center_a[..., 0], center_b[..., 1] - center_a[..., 1]
    hla, hwa, hlb, hwb = half_a[..., 0], half_a[..., 1], half_b[..., 0], half_b[..., 1]
    cd = np.abs(ca * cb + sa * sb)  # |cos(yaw_b - yaw_a)|
    sd = np.abs(sa * cb - ca * sb)  # |sin(yaw_b - yaw_a)|
    margin: np.ndarray | None = None
    for nx, ny, ra, rb in (
        (ca, sa, hla, hlb * cd + hwb * sd),  # a's length axis
        (-sa, ca, hwa, hlb * sd + hwb * cd),  # a's width axis
        (cb, sb, hla * cd + hwa * sd, hlb),  # b's length axis
        (-sb, cb, hla * sd + hwa * cd, hwb),  # b's width axis
    ):
        ov = np.minimum(ra + rb - np.abs(nx * dx + ny * dy), 2.0 * np.minimum(ra, rb))
        margin = ov if margin is None else np.minimum(margin, ov)
    assert margin is not None
    return margin
