"""Exact collision and distance checks of a trajectory against agent boxes (python-fcl).

The ego footprint is a `length_m x width_m` rectangle centred `center_ahead_m` ahead of the
planned (LiDAR) point along the ego heading; every box is planar (fcl boxes 1 m high, all at
z = 0). Per 0.1 s knot k:

- `hit[a, k]`: `fcl.collide` of the footprint and agent box a (touching counts as contact);
- `distance_m[a, k]`: `fcl.distance` (0 where they overlap; fcl returns -1 there);
- `swept_hit[a, k]`: contact during the motion from knot k to k + 1 (`fcl.continuousCollide`),
  both bodies moving from their knot-k pose to their knot-(k+1) pose; `time_of_contact_s` is
  the first contact time [s] from t = 0 (NaN where none).

python-fcl 0.7 pitfalls (measured on 400 random box pairs against 1001-step dense sampling,
`tests/refine/test_fcl_check.py` keeps the head-on cases): with `CCDM_TRANS` and conservative
advancement it misses head-on tunnelling between face-aligned boxes (12/400 wrong); with
`CCDM_SCREW` a motion with exactly zero rotation is mis-timed or missed (14/400 wrong). Screw
motion with conservative advancement is right on all 400 once each end pose is turned by
`SCREW_NUDGE_RAD` (1e-7 rad, far below anything that moves a box corner by a nanometre), so
that is what `continuous` uses. `conservative_advancement_toc` is an independent
re-implementation on `fcl.distance` (linear interpolation of position and yaw) for tests.

`sat_hits` is the vectorised separating-axis test (`ppad_opt.boxes.sat_overlap`)
for hot paths; it agrees with `hit` except for exactly touching boxes (fcl: contact, SAT: none).
Positions are in the planning frame (x right, y forward) [m], headings CCW from +x [rad].
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np

from ppad_opt.boxes import rect_corners, sat_overlap

__all__ = [
    "SCREW_NUDGE_RAD",
    "BoxTracks",
    "CollisionReport",
    "EgoFootprint",
    "check_trajectory",
    "conservative_advancement_toc",
    "footprint_poses",
    "sat_hits",
    "trajectory_yaw",
]

SCREW_NUDGE_RAD = 1e-7  # [rad] end-pose turn that keeps fcl's screw motion non-degenerate
_BOX_HEIGHT_M = 1.0  # [m] all boxes share z, so any positive height gives planar results


@dataclass(frozen=True)
class EgoFootprint:
    """The ego rectangle: length_m, width_m [m]; its centre center_ahead_m [m] ahead of the
    planned point along the heading (0.5 m: the LiDAR sits behind the box centre)."""

    length_m: float = 4.084
    width_m: float = 1.85
    center_ahead_m: float = 0.5

    def __post_init__(self) -> None:
        if not (self.length_m > 0 and self.width_m > 0):
            raise ValueError(
                f"EgoFootprint: sizes must be > 0, got {self.length_m}, {self.width_m}"
            )

    @property
    def radius_m(self) -> float:
        """[m] half diagonal (bounding circle about the footprint centre)."""
        return 0.5 * float(np.hypot(self.length_m, self.width_m))


@dataclass(frozen=True)
class BoxTracks:
    """A agent boxes over the K knots of the trajectory they are checked against.

    center: (A, K, 2) [m]; yaw: (A, K) [rad]; length, width: (A,) [m]; valid: (A, K) bool
    (False: the box does not exist at that knot and is never checked there).
    """

    center: np.ndarray
    yaw: np.ndarray
    length: np.ndarray
    width: np.ndarray
    valid: np.ndarray

    def __post_init__(self) -> None:
        a, k = self.center.shape[:2] if self.center.ndim == 3 else (-1, -1)
        if self.center.shape != (a, k, 2) or a < 0:
            raise ValueError(f"BoxTracks.center: expected (A, K, 2), got {self.center.shape}")
        for name, shape in (("yaw", (a, k)), ("valid", (a, k)), ("length", (a,)), ("width", (a,))):
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"BoxTracks.{name}: expected {shape}, got {getattr(self, name).shape}"
                )

    def __len__(self) -> int:
        return int(self.center.shape[0])

    @property
    def num_knots(self) -> int:
        return int(self.center.shape[1])

    @property
    def radius(self) -> np.ndarray:
        """(A,) [m] half diagonals."""
        return 0.5 * np.hypot(self.length, self.width)

    def corners(self) -> np.ndarray:
        """(A, K, 4, 2) [m] box corners at every knot."""
        a, k = self.yaw.shape
        ln = np.broadcast_to(self.length[:, None], (a, k))
        wd = np.broadcast_to(self.width[:, None], (a, k))
        return rect_corners(self.center, ln, wd, self.yaw)


@dataclass(frozen=True)
class CollisionReport:
    """fcl checks of one trajectory (K knots) against A boxes (module docstring).

    hit: (A, K) bool; distance_m: (A, K) [m] (inf where not computed: invalid box, or farther
    than the check's reach); swept_hit: (A, K - 1) bool; time_of_contact_s: (A, K - 1) [s]
    from t = 0, NaN where no contact; dt_s: knot spacing [s].
    """

    hit: np.ndarray
    distance_m: np.ndarray
    swept_hit: np.ndarray
    time_of_contact_s: np.ndarray
    dt_s: float

    @property
    def any_hit(self) -> bool:
        return bool(self.hit.any())

    @property
    def any_swept_hit(self) -> bool:
        return bool(self.swept_hit.any())

    @property
    def min_distance_m(self) -> float:
        """[m] smallest footprint-box distance over all knots (inf without boxes)."""
        return float(self.distance_m.min(initial=np.inf))

    @property
    def first_contact_s(self) -> float:
        """[s] first contact time, discrete or continuous (NaN: collision free)."""
        times = [self.time_of_contact_s[self.swept_hit]]
        times.append(self.dt_s * np.nonzero(self.hit.any(0))[0])
        t = np.concatenate(times)
        return float(t.min()) if t.size else float("nan")


def trajectory_yaw(
    xy: np.ndarray, initial_yaw: float = np.pi / 2, min_step_m: float = 0.02
) -> np.ndarray:
    """(K,) heading [rad] along xy (K, 2) [m]: the direction of the central difference
    p_{k+1} - p_{k-1} (one-sided at the ends), held from the previous knot where that moves
    less than min_step_m, `initial_yaw` (+y, straight ahead) before the first such knot."""
    p = np.asarray(xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"trajectory_yaw: xy must be (K, 2), got {p.shape}")
    k = p.shape[0]
    if k < 2:
        return np.full(k, float(initial_yaw))
    d = np.empty_like(p)
    d[1:-1] = p[2:] - p[:-2]
    d[0], d[-1] = p[1] - p[0], p[-1] - p[-2]
    raw = np.arctan2(d[:, 1], d[:, 0])
    moving = np.hypot(d[:, 0], d[:, 1]) >= min_step_m
    idx = np.maximum.accumulate(np.where(moving, np.arange(k), -1))
    return np.where(idx >= 0, raw[np.maximum(idx, 0)], float(initial_yaw))


def footprint_poses(xy: np.ndarray, yaw: np.ndarray, footprint: EgoFootprint) -> np.ndarray:
    """(K, 3) footprint centre x, y [m] and yaw [rad] for planned points xy (K, 2), yaw (K,)."""
    ahead = footprint.center_ahead_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    return np.concatenate([np.asarray(xy, float) + ahead, np.asarray(yaw, float)[:, None]], -1)


def _tf(x: float, y: float, yaw: float) -> fcl.Transform:
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return fcl.Transform(rot, np.array([x, y, 0.0]))


def _box(length: float, width: float) -> fcl.CollisionObject:
    return fcl.CollisionObject(fcl.Box(float(length), float(width), _BOX_HEIGHT_M), _tf(0, 0, 0))


def _ccd_request() -> fcl.ContinuousCollisionRequest:
    req = fcl.ContinuousCollisionRequest()
    req.ccd_motion_type = fcl.CCDMotionType.CCDM_SCREW
    req.ccd_solver_type = fcl.CCDSolverType.CCDC_CONSERVATIVE_ADVANCEMENT
    req.num_max_iterations = 100
    req.toc_err = 1e-4
    return req


def _segment_min_gap(d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """(...) min over s in [0, 1] of |d0 + s (d1 - d0)| for d0, d1 (..., 2)."""
    e = d1 - d0
    ee = (e * e).sum(-1)
    s = np.clip(-(d0 * e).sum(-1) / np.maximum(ee, 1e-12), 0.0, 1.0)
    m = d0 + s[..., None] * e
    return np.hypot(m[..., 0], m[..., 1])


def check_trajectory(
    ego_xy: np.ndarray,
    boxes: BoxTracks,
    footprint: EgoFootprint | None = None,
    ego_yaw: np.ndarray | None = None,
    dt_s: float = 0.1,
    distance: bool = True,
    continuous: bool = True,
    reach_m: float = np.inf,
) -> CollisionReport:
    """fcl collision, distance and continuous collision of the ego trajectory vs `boxes`.

    ego_xy: (K, 2) planned points [m] at t = 0, dt_s, ...; ego_yaw: (K,) [rad] heading of
    the footprint (default `trajectory_yaw(ego_xy)`); boxes: A tracks over the same K knots.
    Distances are computed for pairs whose centres are closer than reach_m + both half
    diagonals [m] (inf: all valid pairs). Pairs whose bounding circles cannot meet are skipped
    for `collide`/`continuousCollide` (they cannot touch), which only saves time.
    Raises ValueError on shape mismatch or non-finite input.
    """
    fp = footprint if footprint is not None else EgoFootprint()
    xy = np.asarray(ego_xy, dtype=np.float64)
    k = xy.shape[0]
    if xy.shape != (k, 2) or boxes.num_knots != k:
        raise ValueError(
            f"check_trajectory: ego_xy {xy.shape} vs boxes with {boxes.num_knots} knots"
        )
    yaw = trajectory_yaw(xy) if ego_yaw is None else np.asarray(ego_yaw, dtype=np.float64)
    if yaw.shape != (k,) or not (np.isfinite(xy).all() and np.isfinite(yaw).all()):
        raise ValueError("check_trajectory: ego_xy / ego_yaw must be finite, yaw (K,)")
    a = len(boxes)
    pose = footprint_poses(xy, yaw, fp)
    hit = np.zeros((a, k), dtype=bool)
    dist = np.full((a, k), np.inf)
    swept = np.zeros((a, max(k - 1, 0)), dtype=bool)
    toc = np.full((a, max(k - 1, 0)), np.nan)
    if a == 0:
        return CollisionReport(hit, dist, swept, toc, dt_s)
    valid = boxes.valid & np.isfinite(boxes.center).all(-1) & np.isfinite(boxes.yaw)
    gap = np.hypot(*(boxes.center - pose[None, :, :2]).transpose(2, 0, 1))  # (A, K)
    touch = fp.radius_m + boxes.radius[:, None]
    ego = _box(fp.length_m, fp.width_m)
    creq, dreq = fcl.CollisionRequest(), fcl.DistanceRequest()
    reach = touch + (reach_m if distance else 0.0)  # (A,)
    for ai in range(a):
        other = _box(boxes.length[ai], boxes.width[ai])
        for ki in np.nonzero(valid[ai] & (gap[ai] < reach[ai]))[0]:
            ego.setTransform(_tf(pose[ki, 0], pose[ki, 1], pose[ki, 2]))
            other.setTransform(
                _tf(boxes.center[ai, ki, 0], boxes.center[ai, ki, 1], boxes.yaw[ai, ki])
            )
            if gap[ai, ki] < touch[ai]:
                hit[ai, ki] = fcl.collide(ego, other, creq, fcl.CollisionResult()) > 0
            if distance:
                d = 0.0 if hit[ai, ki] else fcl.distance(ego, other, dreq, fcl.DistanceResult())
                dist[ai, ki] = max(d, 0.0)
    if continuous and k > 1:
        _continuous(pose, boxes, valid, hit, fp, dt_s, swept, toc)
    return CollisionReport(hit, dist, swept, toc, dt_s)


def _continuous(
    pose: np.ndarray,
    boxes: BoxTracks,
    valid: np.ndarray,
    hit: np.ndarray,
    fp: EgoFootprint,
    dt_s: float,
    swept: np.ndarray,
    toc: np.ndarray,
) -> None:
    """Fill swept (A, K-1) and toc (A, K-1) in place (`check_trajectory`)."""
    both = valid[:, :-1] & valid[:, 1:]
    d = boxes.center - pose[None, :, :2]  # (A, K, 2) agent relative to ego centre
    close = _segment_min_gap(d[:, :-1], d[:, 1:]) < fp.radius_m + boxes.radius[:, None]
    ego = _box(fp.length_m, fp.width_m)
    req = _ccd_request()
    for ai, ki in zip(*np.nonzero(both & close), strict=True):
        if hit[ai, ki]:
            swept[ai, ki], toc[ai, ki] = True, dt_s * ki
            continue
        other = _box(boxes.length[ai], boxes.width[ai])
        ego.setTransform(_tf(pose[ki, 0], pose[ki, 1], pose[ki, 2]))
        other.setTransform(_tf(boxes.center[ai, ki, 0], boxes.center[ai, ki, 1], boxes.yaw[ai, ki]))
        e1 = _tf(pose[ki + 1, 0], pose[ki + 1, 1], pose[ki + 1, 2] + SCREW_NUDGE_RAD)
        c1 = boxes.center[ai, ki + 1]
        o1 = _tf(c1[0], c1[1], boxes.yaw[ai, ki + 1] + SCREW_NUDGE_RAD)
        res = fcl.ContinuousCollisionResult()
        fcl.continuousCollide(ego, e1, other, o1, req, res)
        if res.is_collide or hit[ai, ki + 1]:
            swept[ai, ki] = True
            frac = float(res.time_of_contact) if res.is_collide else 1.0
            toc[ai, ki] = dt_s * (ki + frac)


def conservative_advancement_toc(
    ego0: np.ndarray,
    ego1: np.ndarray,
    box0: np.ndarray,
    box1: np.ndarray,
    ego_size: tuple[float, float],
    box_size: tuple[float, float],
    tol_m: float = 1e-3,
    max_steps: int = 1000,
) -> float:
    """First contact fraction s in [0, 1] of two rectangles moving from pose 0 to pose 1
    (x, y, yaw each (3,), position and yaw linearly interpolated), or NaN if they never come
    within tol_m [m]. Conservative advancement on `fcl.distance`: s += d / (upper bound of
    the relative speed of any point), so no contact is ever stepped over (reference for tests).
    """
    p0, p1, q0, q1 = (np.asarray(v, dtype=np.float64) for v in (ego0, ego1, box0, box1))
    ego, other = _box(*ego_size), _box(*box_size)
    re, ra = 0.5 * float(np.hypot(*ego_size)), 0.5 * float(np.hypot(*box_size))
    bound = float(
        np.hypot(*(p1 - p0)[:2]) + abs(p1[2] - p0[2]) * re
        + np.hypot(*(q1 - q0)[:2]) + abs(q1[2] - q0[2]) * ra
    )  # fmt: skip
    s, req = 0.0, fcl.DistanceRequest()
    for _ in range(max_steps):
        p, q = (1 - s) * p0 + s * p1, (1 - s) * q0 + s * q1
        ego.setTransform(_tf(p[0], p[1], p[2]))
        other.setTransform(_tf(q[0], q[1], q[2]))
        d = fcl.distance(ego, other, req, fcl.DistanceResult())
        if d <= tol_m:
            return s
        if bound <= 0.0:
            return float("nan")
        s += d / bound
        if s > 1.0:
            return float("nan")
    return s


def sat_hits(
    ego_xy: np.ndarray,
    boxes: BoxTracks,
    footprint: EgoFootprint | None = None,
    ego_yaw: np.ndarray | None = None,
) -> np.ndarray:
    """(A, K) bool strict overlap of the footprint along ego_xy (K, 2) [m] (heading ego_yaw
    (K,) or `trajectory_yaw`) with each valid box, by the vectorised separating-axis test."""
    fp = footprint if footprint is not None else EgoFootprint()
    xy = np.asarray(ego_xy, dtype=np.float64)
    yaw = trajectory_yaw(xy) if ego_yaw is None else np.asarray(ego_yaw, dtype=np.float64)
    pose = footprint_poses(xy, yaw, fp)
    ego_c = rect_corners(pose[:, :2], fp.length_m, fp.width_m, pose[:, 2])  # (K, 4, 2)
    if len(boxes) == 0:
        return np.zeros((0, xy.shape[0]), dtype=bool)
    over = sat_overlap(ego_c[None], boxes.corners()) > 0
    return over & boxes.valid
