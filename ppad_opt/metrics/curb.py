"""Curb collision: the ego footprint crosses a road-boundary polyline (BEV-Planner's idea).

At step k the ego footprint (oriented and placed exactly as by the `box` detector:
`collision.ego_footprints`) is tested against every segment of every map vector labelled
`MapClass.BOUNDARY` (planning frame, [m]). The step is a curb collision iff some segment and
the footprint share a point (a segment lying inside the footprint counts; this is
`shapely.intersects(polygon, linestring)` up to touching). Separating-axis test with the
footprint's two axes and the segment's normal.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.types import MapClass, SampleRecord

__all__ = [
    "boundary_segments",
    "curb_crossings",
    "segments_hit_boxes",
    "segments_hit_boxes_pairs",
]


def boundary_segments(record: SampleRecord) -> np.ndarray:
    """(S, 2, 2) start/end points [m] of all road-boundary polyline segments."""
    mv = record.map_vectors
    pts = mv.points_m[mv.label == MapClass.BOUNDARY]  # (M, P, 2)
    if pts.shape[0] == 0 or pts.shape[1] < 2:
        return np.zeros((0, 2, 2))
    seg = np.stack([pts[:, :-1], pts[:, 1:]], axis=2)  # (M, P-1, 2, 2)
    return seg.reshape(-1, 2, 2).astype(np.float64)


def segments_hit_boxes(boxes: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(N, S) bool: rectangle n (boxes (N, 4, 2) corners) and segment s ((S, 2, 2)) overlap
    (strictly: touching is not an overlap)."""
    n, s = boxes.shape[0], segments.shape[0]
    b = np.broadcast_to(boxes[:, None], (n, s, 4, 2))
    g = np.broadcast_to(segments[None], (n, s, 2, 2))
    return segments_hit_boxes_pairs(b.reshape(-1, 4, 2), g.reshape(-1, 2, 2)).reshape(n, s)


def segments_hit_boxes_pairs(boxes: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(N,) bool: rectangle boxes[i] (4, 2) and segment segments[i] (2, 2) overlap (strictly).

    Separating axes: the rectangle's two edge directions and the segment's normal.
    """
    ok = np.ones(boxes.shape[0], dtype=bool)
    d = segments[:, 1] - segments[:, 0]
    seg_normal = np.stack([-d[:, 1], d[:, 0]], axis=-1)
    for axis in (boxes[:, 1] - boxes[:, 0], boxes[:, 2] - boxes[:, 1], seg_normal):
        pb = (boxes * axis[:, None, :]).sum(-1)  # (N, 4)
        ps = (segments * axis[:, None, :]).sum(-1)  # (N, 2)
        # open box interval vs closed segment interval (a point on its own normal and on a
        # perpendicular box axis); a zero-length segment has a zero normal and never hits
        ok &= (pb.min(-1) < ps.max(-1)) & (ps.min(-1) < pb.max(-1))
    return ok


def curb_crossings(segments: np.ndarray, footprints: np.ndarray) -> np.ndarray:
    """(B, T) bool: the ego footprints (B, T, 4, 2) [m] (`collision.ego_footprints`) cross a
    road-boundary segment of segments (S, 2, 2) [m] (`boundary_segments`)."""
    bsz, t = footprints.shape[:2]
    if segments.shape[0] == 0:
        return np.zeros((bsz, t), dtype=bool)
    boxes = footprints.reshape(-1, 4, 2)
    # Pre-filter by bounding circles of footprints and segments.
    centres = boxes.mean(1)  # (B*T, 2)
    mid = segments.mean(1)  # (S, 2)
    half = 0.5 * np.linalg.norm(segments[:, 1] - segments[:, 0], axis=-1)
    r_ego = 0.5 * np.linalg.norm(boxes[:, 2] - boxes[:, 0], axis=-1)  # half diagonal
    near = ((centres[:, None] - mid[None]) ** 2).sum(-1) < (r_ego[:, None] + half[None]) ** 2
    bi, si = np.nonzero(near)
    hit = np.zeros(boxes.shape[0], dtype=bool)
    if bi.size:
        pair = segments_hit_boxes_pairs(boxes[bi], segments[si])
        hit[bi[pair]] = True
    return hit.reshape(bsz, t)
