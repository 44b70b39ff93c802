"""Shaded 3D cuboids for the camera renderer: per-class quad templates and their rasterisation.

Every box becomes a list of planar quads in the map frame: a contact shadow on the ground, the
five visible-from-above faces (front, back, left, right, top; the bottom is never seen) and
class details on them (vehicle windows, wheels, head/tail lights; pedestrian head, hair and
legs; cone and barrier bands). Quads are shaded once per frame (Lambert against `SUN_DIR`);
per camera they are back-face culled, clipped against the near plane and filled far-to-near by
box distance (painter's algorithm; the faces of one convex box never overlap).
"""

from dataclasses import dataclass

import cv2
import numpy as np

from ppad_opt.geometry import box_corners_3d
from ppad_opt.world.box_classes import class_color, detection_class_of, instance_brightness
from ppad_opt.world.sensor_rig import BoxSet

NEAR_M = 0.1  # near clipping plane, camera z [m]
SUN_DIR = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])  # map frame
AMBIENT, DIFFUSE = 0.5, 0.5
EDGE_DARKEN = 0.35
SHADOW_BGR = (38, 38, 40)
_SHIFT = 4  # fixed-point bits of OpenCV polygon coordinates
_ONE = 1 << _SHIFT

GLASS = (58, 46, 40)
TYRE = (26, 26, 26)
HEADLIGHT = (205, 235, 245)
TAILLIGHT = (40, 40, 190)
SKIN = (135, 170, 220)
HAIR = (30, 38, 55)
WHITE = (225, 228, 230)

# unit-box faces: origin, u axis, v axis, outward normal. Unit box: x forward (length),
# y left (width), z up (height), each in [-0.5, 0.5]. Side faces run u = 0 at the front.
_FACES: dict[str, tuple[tuple[float, ...], ...]] = {
    "front": ((0.5, -0.5, -0.5), (0, 1, 0), (0, 0, 1), (1, 0, 0)),
    "back": ((-0.5, -0.5, -0.5), (0, 1, 0), (0, 0, 1), (-1, 0, 0)),
    "left": ((0.5, 0.5, -0.5), (-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    "right": ((0.5, -0.5, -0.5), (-1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "top": ((-0.5, -0.5, 0.5), (1, 0, 0), (0, 1, 0), (0, 0, 1)),
}
_SIDES = ("left", "right")
_VERTICAL = ("front", "back", "left", "right")

# a detail: (face, u0, u1, v0, v1, body weight, fixed BGR); colour = w * body + fixed
Detail = tuple[str, float, float, float, float, float, tuple[int, int, int]]
_BLACK = (0, 0, 0)
_TYRE_ENDS = ((0.03, 0.18), (0.82, 0.97))


def _glass(face: str, u0: float, u1: float, v0: float, v1: float) -> Detail:
    return (face, u0, u1, v0, v1, 0.15, GLASS)


def _wheels(spans: tuple[tuple[float, float], ...], v1: float, ends: bool = True) -> list[Detail]:
    """Tyres on both sides at front-relative spans, and (ends) at the bottom corners of the
    front and back faces."""
    out = [(side, a, b, 0.0, v1, 0.0, TYRE) for side in _SIDES for a, b in spans]
    if ends:
        out += [
            (f, a, b, 0.0, v1 * 0.7, 0.0, TYRE) for f in ("front", "back") for a, b in _TYRE_ENDS
        ]
    return out


def _lights(v0: float, v1: float) -> list[Detail]:
    out: list[Detail] = []
    for u0, u1 in ((0.05, 0.22), (0.78, 0.95)):
        out += [("front", u0, u1, v0, v1, 0.0, HEADLIGHT), ("back", u0, u1, v0, v1, 0.0, TAILLIGHT)]
    return out


_DETAILS: dict[str | None, list[Detail]] = {
    "car": [_glass("front", 0.08, 0.92, 0.58, 0.9), _glass("back", 0.1, 0.9, 0.65, 0.9)]
    + [_glass(s, 0.22, 0.8, 0.62, 0.9) for s in _SIDES]
    + _wheels(((0.12, 0.3), (0.7, 0.88)), 0.32)
    + _lights(0.33, 0.45),
    "truck": [_glass("front", 0.06, 0.94, 0.6, 0.9)]
    + [_glass(s, 0.03, 0.2, 0.62, 0.9) for s in _SIDES]
    + _wheels(((0.08, 0.2), (0.62, 0.74), (0.8, 0.92)), 0.25)
    + _lights(0.18, 0.28),
    "bus": [_glass("front", 0.05, 0.95, 0.42, 0.9), _glass("back", 0.1, 0.9, 0.6, 0.88)]
    + [_glass(s, 0.05, 0.95, 0.5, 0.86) for s in _SIDES]
    + _wheels(((0.1, 0.2), (0.75, 0.86)), 0.2)
    + _lights(0.12, 0.2),
    "trailer": _wheels(((0.68, 0.79), (0.82, 0.93)), 0.25),
    "construction_vehicle": [_glass("front", 0.1, 0.9, 0.55, 0.9)]
    + [_glass(s, 0.05, 0.4, 0.55, 0.9) for s in _SIDES]
    + _wheels(((0.04, 0.3), (0.66, 0.92)), 0.4),
    "motorcycle": _wheels(((0.0, 0.32), (0.68, 1.0)), 0.45, ends=False),
    "bicycle": _wheels(((0.0, 0.34), (0.66, 1.0)), 0.5, ends=False),
    "pedestrian": [(f, 0.0, 1.0, 0.0, 0.42, 0.5, _BLACK) for f in _VERTICAL]
    + [(f, 0.22, 0.78, 0.85, 1.0, 0.0, SKIN) for f in _VERTICAL]
    + [("top", 0.2, 0.8, 0.2, 0.8, 0.0, HAIR)],
    "traffic_cone": [(f, 0.0, 1.0, 0.45, 0.62, 0.0, WHITE) for f in _VERTICAL],
    "barrier": [(s, 0.0, 1.0, 0.55, 0.75, 0.0, WHITE) for s in _SIDES],
    None: [],
}


@dataclass(frozen=True)
class _Template:
    """Quads of one class in unit-box coordinates (Q = 1 shadow + 5 faces + details)."""

    points: np.ndarray  # (Q, 4, 3)
    normals: np.ndarray  # (Q, 3)
    body_weight: np.ndarray  # (Q,)
    fixed: np.ndarray  # (Q, 3) BGR
    lit: np.ndarray  # (Q,) bool: sun-shaded (the shadow is not)
    is_face: np.ndarray  # (Q,) bool: gets a dark outline


def _quad(face: str, u0: float, u1: float, v0: float, v1: float) -> np.ndarray:
    o, eu, ev, _ = (np.asarray(a, dtype=np.float64) for a in _FACES[face])
    return np.stack([o + u * eu + v * ev for u, v in ((u0, v0), (u1, v0), (u1, v1), (u0, v1))])


def _build_template(cls: str | None) -> _Template:
    s = 0.55  # shadow half extent (unit box), slightly larger than the footprint
    shadow = np.array([[s, -s, -0.499], [s, s, -0.499], [-s, s, -0.499], [-s, -s, -0.499]])
    rows: list[Detail] = [(f, 0.0, 1.0, 0.0, 1.0, 1.0, _BLACK) for f in _FACES]
    rows += _DETAILS[cls]
    pts = [shadow] + [_quad(f, u0, u1, v0, v1) for f, u0, u1, v0, v1, _, _ in rows]
    normals = [(0.0, 0.0, 1.0)] + [_FACES[row[0]][3] for row in rows]
    n_faces = len(_FACES)
    return _Template(
        points=np.asarray(pts),
        normals=np.asarray(normals, dtype=np.float64),
        body_weight=np.asarray([0.0] + [row[5] for row in rows]),
        fixed=np.asarray([SHADOW_BGR] + [row[6] for row in rows], dtype=np.float64),
        lit=np.asarray([False] + [True] * len(rows)),
        is_face=np.asarray([False] + [k < n_faces for k in range(len(rows))]),
    )


_TEMPLATES: dict[str | None, _Template] = {c: _build_template(c) for c in _DETAILS}


@dataclass(frozen=True)
class QuadSet:
    """All quads of a BoxSet in the map frame, built once per frame and drawn per camera.

    points: (M, 4, 3) [m]; normals: (M, 3); colors: (M, 3) uint8 BGR (shaded); box: (M,)
    index into the BoxSet; is_face: (M,); corners: (A, 8, 3) [m] box corners for culling;
    centers: (A, 3) [m]; edge_colors: (A, 3) uint8 BGR.
    """

    points: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    box: np.ndarray
    is_face: np.ndarray
    corners: np.ndarray
    centers: np.ndarray
    edge_colors: np.ndarray


def build_quads(boxes: BoxSet) -> QuadSet:
    """Shaded map-frame quads of every box (bottom at centre_z - h/2)."""
    n = len(boxes)
    center = np.asarray(boxes.center, dtype=np.float64).reshape(n, 3)
    wlh = np.asarray(boxes.size_wlh, dtype=np.float64).reshape(n, 3)
    yaw = np.asarray(boxes.yaw, dtype=np.float64).reshape(n)
    body = (
        np.stack([class_color(c) for c in boxes.category]).astype(np.float64)
        if n
        else np.zeros((0, 3))
    )
    body *= instance_brightness(boxes.instance_id)[:, None] if n else 1.0
    classes = [detection_class_of(c) for c in boxes.category]
    cos, sin = np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros(n), np.ones(n)
    rot = np.stack([cos, -sin, zero, sin, cos, zero, zero, zero, one], -1).reshape(n, 3, 3)
    lwh = wlh[:, [1, 0, 2]]
    parts: list[tuple[np.ndarray, ...]] = []
    for cls in dict.fromkeys(classes):  # first-appearance order: deterministic
        idx = np.array([a for a, c in enumerate(classes) if c == cls])
        tpl = _TEMPLATES[cls]
        r = rot[idx]
        pts = np.einsum("qkj,gj,gij->gqki", tpl.points, lwh[idx], r) + center[idx, None, None]
        nrm = np.einsum("qj,gij->gqi", tpl.normals, r)
        shade = np.where(tpl.lit, AMBIENT + DIFFUSE * np.maximum(nrm @ SUN_DIR, 0.0), 1.0)
        col = (tpl.body_weight[:, None] * body[idx, None] + tpl.fixed) * shade[..., None]
        q = len(tpl.points)
        parts.append(
            (
                pts.reshape(-1, 4, 3),
                nrm.reshape(-1, 3),
                col.reshape(-1, 3),
                np.repeat(idx, q),
                np.tile(tpl.is_face, len(idx)),
            )
        )
    if parts:
        points, normals, colors, box, is_face = (
            np.concatenate(p) for p in zip(*parts, strict=True)
        )
    else:
        points, normals, colors = np.zeros((0, 4, 3)), np.zeros((0, 3)), np.zeros((0, 3))
        box, is_face = np.zeros(0, np.int64), np.zeros(0, bool)
    corners = box_corners_3d(center, wlh, yaw) if n else np.zeros((0, 8, 3))
    return QuadSet(
        points=points,
        normals=normals,
        colors=np.clip(np.rint(colors), 0, 255).astype(np.uint8),
        box=box.astype(np.int64),
        is_face=is_face.astype(bool),
        corners=corners,
        centers=center,
        edge_colors=np.clip(body * EDGE_DARKEN, 0, 255).astype(np.uint8),
    )


def visible_boxes(
    quads: QuadSet, cam_from_map: np.ndarray, k: np.ndarray, w: int, h: int
) -> np.ndarray:
    """(A,) bool: boxes not entirely behind the near plane or outside one frustum side plane."""
    if len(quads.centers) == 0:
        return np.zeros(0, dtype=bool)
    c = quads.corners @ cam_from_map[:3, :3].T + cam_from_map[:3, 3]
    x, y, z = c[..., 0], c[..., 1], c[..., 2]
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    outside = (
        (z < NEAR_M).all(1)
        | (fx * x + cx * z < 0).all(1)
        | (fx * x + (cx - w) * z > 0).all(1)
        | (fy * y + cy * z < 0).all(1)
        | (fy * y + (cy - h) * z > 0).all(1)
    )
    return ~outside


def draw_quads(img: np.ndarray, quads: QuadSet, cam_from_map: np.ndarray, k: np.ndarray) -> None:
    """Paint the boxes into one camera image (H, W, 3) uint8 BGR, in place.

    cam_from_map: (4, 4) camera-from-map transform; k: (3, 3) intrinsics of img's size.
    """
    h, w = img.shape[:2]
    keep = visible_boxes(quads, cam_from_map, k, w, h)
    if not keep.any():
        return
    rot, trans = cam_from_map[:3, :3], cam_from_map[:3, 3]
    dist = np.linalg.norm(quads.centers @ rot.T + trans, axis=1)
    rank = np.empty(len(dist), dtype=np.int64)
    rank[np.argsort(-dist, kind="stable")] = np.arange(len(dist))
    sel = np.flatnonzero(keep[quads.box])
    pts = quads.points[sel] @ rot.T + trans  # (m, 4, 3) camera frame
    nrm = quads.normals[sel] @ rot.T
    facing = np.einsum("mj,mj->m", nrm, pts[:, 0]) < 0.0
    sel, pts = sel[facing], pts[facing]
    order = np.lexsort((sel, rank[quads.box[sel]]))
    sel, pts = sel[order], pts[order]
    in_front = (pts[..., 2] > NEAR_M).all(axis=1)
    uvw = pts @ k.T
    uv = uvw[..., :2] / np.where(in_front[:, None, None], uvw[..., 2:], 1.0)
    fixed = np.rint(uv * _ONE).clip(-(2**26), 2**26).astype(np.int32)
    colors = quads.colors[sel].tolist()
    boxes_of = quads.box[sel].tolist()
    faces_of = quads.is_face[sel].tolist()
    outlines: list[np.ndarray] = []
    for i, a in enumerate(boxes_of):
        poly = fixed[i] if in_front[i] else _clip_project(pts[i], k)
        if poly is not None:
            cv2.fillConvexPoly(img, poly, colors[i], cv2.LINE_AA, _SHIFT)
            if faces_of[i]:
                outlines.append(poly)
        if outlines and (i + 1 == len(boxes_of) or boxes_of[i + 1] != a):
            cv2.polylines(
                img, outlines, True, quads.edge_colors[a].tolist(), 1, cv2.LINE_AA, _SHIFT
            )
            outlines = []


def _clip_project(poly_cam: np.ndarray, k: np.ndarray) -> np.ndarray | None:
    """Clip a (4, 3) camera-frame polygon to z >= NEAR_M, project -> (P, 2) int32 fixed point."""
    out: list[np.ndarray] = []
    n = len(poly_cam)
    for j in range(n):
        a, b = poly_cam[j], poly_cam[(j + 1) % n]
        a_in, b_in = a[2] >= NEAR_M, b[2] >= NEAR_M
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    if len(out) < 3:
        return None
    p = np.asarray(out) @ k.T
    uv = p[:, :2] / p[:, 2:]
    return np.rint(uv * _ONE).clip(-(2**26), 2**26).astype(np.int32)
