"""The three collision detectors: `grid` (VAD/ST-P3), `grid_uniad` (UniAD) and exact `box`.

For an ego trajectory of T planned LiDAR positions (planning frame, x right, y forward, [m]),
each detector returns a (T,) bool "the ego footprint hits an agent at step k":

- `grid` (VAD `metric_stp3.py` / ST-P3 compatible): occupancy per future step t = the agents
  of the CURRENT keyframe (category name starting with "vehicle." or "human.", one of the 10
  detection classes (VAD's name filter), num_lidar_pts >= `min_lidar_pts`, centre inside the
  perception range |x| <= 15 m, |y| <= 30 m at t0) moved along their GT futures
  (`agent_futures` xy/yaw where valid), filled as oriented boxes into the 200 x 200 grid;
  ego footprint axis-aligned, rasterised (`grid.py`).
- `grid_uniad` (UniAD `occflow_label.py` with only_vehicle=True): the same test against the
  actual GT boxes of each future keyframe (`future_boxes` with that step), the 7 vehicle
  classes only (no pedestrians), no perception-range or lidar-point filter (the +-50 m grid).
- `box`: exact oriented box-vs-box overlap (separating axis test) of the ego footprint, rotated
  by the heading of each planned segment (BEV-Planner: atan2 of p_k - p_{k-1}, p_0 = (0, 0),
  held when the step is shorter than `heading_min_step_m`, +y before the first such
  segment) and centred `ego_center_ahead_m` ahead along that heading, against the GT boxes of
  that future keyframe (`future_boxes`, categories "vehicle." / "human."). Touching boxes do not
  overlap (strict inequality); agrees with python-fcl (tests).

`detector_boxes(record)` selects what a record gives the detectors (`DetectorBoxes`,
independent of the plan), so it is done once for all plans evaluated on the record;
`detect_collisions` then tests only boxes within reach of each planned point (the result is
identical to the full-grid / all-pairs reference, which a test checks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ppad_opt.boxes import rect_corners, sat_overlap
from ppad_opt.metrics.grid import clipped_footprints, rasterise_boxes, sparse_grid_hits, to_cells
from ppad_opt.metrics.metrics_config import DETECTORS, MetricsConfig
from ppad_opt.types import DetectionClass, SampleRecord

__all__ = [
    "DetectorBoxes",
    "StepBoxes",
    "detect_collisions",
    "detector_boxes",
    "ego_footprints",
    "ego_headings",
    "occupancy",
    "record_collisions",
    "select_by_prefix",
]


def ego_headings(trajs: np.ndarray, min_step_m: float) -> np.ndarray:
    """(..., T) heading [rad, CCW from +x] of each planned segment of trajs (..., T, 2) [m]
    (segment k from p_{k-1} to p_k, p_{-1} = origin), held when shorter than `min_step_m`;
    pi/2 (+y, the current heading) before the first long-enough segment."""
    d = trajs.copy()
    d[..., 1:, :] -= trajs[..., :-1, :]
    raw = np.arctan2(d[..., 1], d[..., 0])
    short = (d * d).sum(-1) < min_step_m * min_step_m
    if not short.any():
        return raw
    out = raw.copy()
    out[..., 0] = np.where(short[..., 0], np.pi / 2, raw[..., 0])
    for k in range(1, trajs.shape[-2]):  # T is small: hold the previous heading
        out[..., k] = np.where(short[..., k], out[..., k - 1], raw[..., k])
    return out


def ego_footprints(trajs: np.ndarray, cfg: MetricsConfig) -> np.ndarray:
    """(..., T, 4, 2) oriented ego footprint corners [m] at trajs (..., T, 2) (`box` rule)."""
    yaw = ego_headings(trajs, cfg.heading_min_step_m)
    ahead = cfg.ego_center_ahead_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    return rect_corners(trajs + ahead, cfg.ego_length_m, cfg.ego_width_m, yaw)


_PREFIX_CACHE: dict[tuple[str, ...], dict[str, bool]] = {}


def select_by_prefix(categories: tuple[str, ...], prefixes: tuple[str, ...]) -> np.ndarray:
    """(N,) bool: category name starts with one of `prefixes`."""
    known = _PREFIX_CACHE.setdefault(tuple(prefixes), {})
    for c in set(categories).difference(known):
        known[c] = c.startswith(tuple(prefixes))
    return np.array([known[c] for c in categories], dtype=bool).reshape(len(categories))


@dataclass(frozen=True)
class StepBoxes:
    """K agent boxes, each at one future step, that one detector tests against.

    center: (K, 2) [m, planning frame]; length, width: (K,) [m]; yaw: (K,) [rad, CCW from +x];
    step: (K,) int 0-based step (index k = time (k + 1) * 0.5 s).
    """

    center: np.ndarray
    length: np.ndarray
    width: np.ndarray
    yaw: np.ndarray
    step: np.ndarray

    def __len__(self) -> int:
        return int(self.step.shape[0])

    @property
    def radius(self) -> np.ndarray:
        """(K,) [m] half diagonals (bounding circles)."""
        return 0.5 * np.hypot(self.length, self.width)

    def corners(self, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        """(K', 4, 2) [m] corners of boxes `idx`."""
        return rect_corners(self.center[idx], self.length[idx], self.width[idx], self.yaw[idx])

    def near(self, ego_centers: np.ndarray, reach_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(b, k) index pairs of ego centres (B, T, 2) and boxes at the same step whose
        centres are closer than reach_m + the box's half diagonal [m]."""
        t = ego_centers.shape[1]
        keep = np.nonzero((self.step >= 0) & (self.step < t))[0]
        if keep.size == 0:
            return keep, keep
        d2 = ((ego_centers[:, self.step[keep]] - self.center[keep]) ** 2).sum(-1)  # (B, K)
        bi, kj = np.nonzero(d2 < (reach_m + self.radius[keep]) ** 2)
        return bi, keep[kj]


@dataclass(frozen=True)
class DetectorBoxes:
    """What one record gives the detectors: `grid`, the current agents along their futures;
    `future`, the annotated boxes of the future keyframes in the horizon that `grid_uniad`
    (mask `uniad`, (K,) bool) or `box` (mask `box`) test against."""

    grid: StepBoxes
    future: StepBoxes
    uniad: np.ndarray
    box: np.ndarray

    def of(self, detector: str) -> StepBoxes:
        """The boxes one detector (`DETECTORS`) tests against."""
        if detector == "grid":
            return self.grid
        if detector not in DETECTORS:
            raise ValueError(f"unknown detector {detector!r}, expected one of {DETECTORS}")
        f, sel = self.future, (self.uniad if detector == "grid_uniad" else self.box)
        return StepBoxes(f.center[sel], f.length[sel], f.width[sel], f.yaw[sel], f.step[sel])


def detector_boxes(record: SampleRecord, cfg: MetricsConfig) -> DetectorBoxes:
    """The boxes each detector tests against (module docstring), in the planning frame."""
    t = cfg.num_steps
    # grid: current agents moved along their GT futures
    a, fut = record.agents, record.agent_futures
    sel = select_by_prefix(a.category, cfg.grid_category_prefixes)
    if cfg.grid_detection_classes_only:  # VAD CustomObjectNameFilter
        sel &= a.label >= 0
    sel &= a.num_lidar_pts >= cfg.min_lidar_pts
    px, py = cfg.perception_range_m
    sel &= (np.abs(a.center_m[:, 0]) <= px) & (np.abs(a.center_m[:, 1]) <= py)
    steps = min(t, fut.xy.shape[1])
    agent, step = np.nonzero(fut.valid[:, :steps] & sel[:, None])
    grid = StepBoxes(
        center=fut.xy[agent, step],
        length=a.size_wlh_m[agent, 1],
        width=a.size_wlh_m[agent, 0],
        yaw=fut.yaw_rad[agent, step],
        step=step,
    )
    # grid_uniad / box: the boxes annotated at each future keyframe
    fb = record.future_boxes
    b = fb.boxes
    vehicles = [DetectionClass[name.upper()].value for name in cfg.uniad_vehicle_classes]
    table = np.zeros(len(DetectionClass) + 1, dtype=bool)  # last slot: label -1
    table[vehicles] = True
    uniad = table[b.label]
    box = select_by_prefix(b.category, cfg.box_category_prefixes)
    keep = np.nonzero((fb.step >= 1) & (fb.step <= t) & (uniad | box))[0]
    future = StepBoxes(
        center=b.center_m[keep, :2],
        length=b.size_wlh_m[keep, 1],
        width=b.size_wlh_m[keep, 0],
        yaw=b.yaw_rad[keep],
        step=fb.step[keep] - 1,
    )
    return DetectorBoxes(grid=grid, future=future, uniad=uniad[keep], box=box[keep])


def occupancy(boxes: StepBoxes, cfg: MetricsConfig) -> np.ndarray:
    """(T, S, S) uint8 occupancy grid of a detector's boxes (reference / plots)."""
    return rasterise_boxes(boxes.corners(), boxes.step, cfg.num_steps, cfg)


def _reach_m(cfg: MetricsConfig) -> float:
    """[m] how far from a planned point a box centre (plus its half diagonal) can be and still
    touch a footprint: half the ego diagonal, the 0.5 m offset of its centre, and 3 cells for
    the grid (rounding and outline filling move a box's cells by at most one cell and the
    footprint's by half a cell per axis)."""
    half_diag = 0.5 * np.hypot(cfg.ego_length_m, cfg.ego_width_m)
    return float(half_diag + abs(cfg.ego_center_ahead_m) + 3.0 * cfg.grid_cell_m)


def detect_collisions(
    boxes: DetectorBoxes, trajs: np.ndarray, footprints: np.ndarray, cfg: MetricsConfig
) -> dict[str, np.ndarray]:
    """Detector -> (B, T) bool hits of ego trajectories trajs (B, T, 2) [m], whose oriented
    footprints (`ego_footprints`) are footprints (B, T, 4, 2).

    Boxes farther than `_reach_m` from the planned point are skipped, the others go through the
    grid test (`grid.sparse_grid_hits`) or the exact test (`sat_overlap`).
    """
    bsz, t = trajs.shape[:2]
    reach = _reach_m(cfg)
    ranges = clipped_footprints(trajs, cfg)
    g = boxes.grid
    _, k = g.near(trajs, reach)
    k = np.unique(k)
    cells = to_cells(g.corners(k), cfg)
    out = {"grid": sparse_grid_hits(cells, g.step[k], trajs, cfg, ranges)}
    f = boxes.future
    bi, ki = f.near(trajs, reach)
    cand = np.unique(ki)  # sorted
    corners = f.corners(cand)
    uniad = boxes.uniad[cand]
    cells = to_cells(corners[uniad], cfg)
    out["grid_uniad"] = sparse_grid_hits(cells, f.step[cand[uniad]], trajs, cfg, ranges)
    hits = np.zeros((bsz, t), dtype=bool)
    pair = boxes.box[ki]
    bi, ki = bi[pair], ki[pair]
    step = f.step[ki]
    # bounding circles of the oriented footprint and the box must meet
    d2 = ((footprints[bi, step].mean(-2) - f.center[ki]) ** 2).sum(-1)
    r = 0.5 * np.hypot(cfg.ego_length_m, cfg.ego_width_m) + f.radius[ki]
    close = d2 < r * r
    bi, ki, step = bi[close], ki[close], step[close]
    if bi.size:
        hit = sat_overlap(footprints[bi, step], corners[np.searchsorted(cand, ki)]) > 0
        hits[bi[hit], step[hit]] = True
    out["box"] = hits
    assert tuple(out) == DETECTORS
    return out


def record_collisions(
    record: SampleRecord, trajs: np.ndarray, cfg: MetricsConfig
) -> dict[str, np.ndarray]:
    """Detector -> (B, T) bool hits of ego trajectories trajs (B, T, 2) [m] on `record`."""
    return detect_collisions(detector_boxes(record, cfg), trajs, ego_footprints(trajs, cfg), cfg)
