"""Independent checks of a trajectory at the QP knots: kinematics, agent overlap, boundaries.

Used for `RefineResult.violations_before/after` and the "solved inaccurate" post-check; they
never look at OSQP's residuals. Planning frame (x right, y forward) [m]; K knots every
knot_dt_s; the ego footprint (cfg.ego_length_m x cfg.ego_width_m) is centred
cfg.ego_center_ahead_m ahead of the LiDAR position along the trajectory heading (its velocity
direction, held below 0.5 m/s, +y before the first moving knot, as `ppad_opt.kinematics`).

The agent and boundary tests are separating-axis tests behind bounding-circle and
bounding-box prefilters; their loops over knots, agents, modes and segments run in numba
kernels, which `refine.unavoidable` also runs batched over its escapes. NaN propagates through
the bounds as in numpy's minimum / maximum: a NaN box or segment meets nothing, and a NaN
footprint voids the bounding-box prefilter it is part of.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ppad_opt.kinematics import DenseTrajectory, check_kinematics
from refine.agents import AgentKnots
from refine.boundary_rows import Segments
from refine.config import RefineConfig
from refine.result import ViolationReport

__all__ = [
    "agent_overlap",
    "boundary_crossing_knots",
    "ego_footprints",
    "footprint_centres",
    "violation_report",
]


@numba.njit(cache=True)
def _minimum(a: float, b: float) -> float:
    """np.minimum of two floats: NaN if either is."""
    return a if a < b or a != a else b


@numba.njit(cache=True)
def _maximum(a: float, b: float) -> float:
    """np.maximum of two floats: NaN if either is."""
    return a if a > b or a != a else b


@numba.njit(cache=True)
def _sat_depth(
    dx: float, dy: float, ca: float, sa: float, hla: float, hwa: float, cb: float, sb: float,
    hlb: float, hwb: float,
) -> float:  # fmt: skip
    """SAT margin [m] of rectangles a and b, `ppad_opt.boxes.sat_overlap_centred`: centre
    offset b - a (dx, dy) [m], cos / sin of the yaws, half lengths / widths [m]; > 0 (the
    penetration depth) iff they overlap."""
    cd = abs(ca * cb + sa * sb)  # |cos(yaw_b - yaw_a)|
    sd = abs(sa * cb - ca * sb)  # |sin(yaw_b - yaw_a)|
    margin = math.inf
    for nx, ny, ra, rb in (
        (ca, sa, hla, hlb * cd + hwb * sd),  # a's length axis
        (-sa, ca, hwa, hlb * sd + hwb * cd),  # a's width axis
        (cb, sb, hla * cd + hwa * sd, hlb),  # b's length axis
        (-sb, cb, hla * sd + hwa * cd, hwb),  # b's width axis
    ):
        ov = _minimum(ra + rb - abs(nx * dx + ny * dy), 2.0 * _minimum(ra, rb))
        margin = _minimum(margin, ov)
    return margin


@numba.njit(cache=True)
def _overlaps(
    centre: np.ndarray,
    heading: np.ndarray,
    a_centre: np.ndarray,
    a_yaw: np.ndarray,
    a_half: np.ndarray,
    a_radius: np.ndarray,
    checked: np.ndarray,
    ego: tuple[float, float, float],
    first_knot: int,
    knots: np.ndarray,
    depth: np.ndarray,
    pairs: np.ndarray,
) -> None:
    """Agent overlap of E footprints (`agent_overlap`) at knots first_knot..K-1.

    centre (E, K, 2) [m], heading (E, K) [rad]: the footprints; a_centre (A, M, K, 2) [m],
    a_yaw (A, M, K) [rad], a_half (A, 2) [m] half length / width, a_radius (A,) [m], checked
    (A, M, K) bool: the agent boxes; ego: footprint half length, half width, bounding radius
    [m]. A box is SAT-tested where its bounding circle touches a footprint's, after a test
    against the knot's bounding box of all E centres. Writes (E,) knots overlapped, (E,) the
    largest depth there [m] and (A, M) the pairs overlapped into zeroed knots, depth, pairs.
    """
    hl, hw, ego_radius = ego
    n_e, n_k = heading.shape
    lo, hi = np.full((n_k, 2), math.inf), np.full((n_k, 2), -math.inf)
    for k in range(n_k):
        for e in range(n_e):
            for i in range(2):
                lo[k, i] = _minimum(lo[k, i], centre[e, k, i])
                hi[k, i] = _maximum(hi[k, i], centre[e, k, i])
    hit = np.zeros((n_e, n_k), np.bool_)
    for a in range(checked.shape[0]):
        reach = a_radius[a] + ego_radius
        reach2 = reach * reach
        for m in range(checked.shape[1]):
            for k in range(first_knot, n_k):
                if not checked[a, m, k]:
                    continue
                px, py = a_centre[a, m, k, 0], a_centre[a, m, k, 1]
                ox = _maximum(lo[k, 0] - px, 0.0) + _maximum(px - hi[k, 0], 0.0)
                oy = _maximum(lo[k, 1] - py, 0.0) + _maximum(py - hi[k, 1], 0.0)
                if not ox * ox + oy * oy < reach2:
                    continue
                for e in range(n_e):
                    dx, dy = px - centre[e, k, 0], py - centre[e, k, 1]
                    if not dx * dx + dy * dy < reach2:
                        continue
                    ca, sa = math.cos(heading[e, k]), math.sin(heading[e, k])
                    cb, sb = math.cos(a_yaw[a, m, k]), math.sin(a_yaw[a, m, k])
                    d = _sat_depth(dx, dy, ca, sa, hl, hw, cb, sb, a_half[a, 0], a_half[a, 1])
                    if d > 0:
                        knots[e] += not hit[e, k]
                        hit[e, k] = pairs[a, m] = True
                        depth[e] = max(depth[e], d)


def _overlap_batch(
    centre: np.ndarray, heading: np.ndarray, agents: AgentKnots, cfg: RefineConfig, first_knot: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_overlaps` of footprints with centres (E, K, 2) [m] and headings (E, K) [rad] against
    `agents`, at knots first_knot..K-1 (as a slice's start): (E,) knots, (E,) depth [m],
    (A, M) pairs."""
    e, k = heading.shape
    knots, depth = np.zeros(e, np.int64), np.zeros(e)
    pairs = np.zeros(agents.valid.shape[:2], dtype=bool)
    ego = (0.5 * cfg.ego_length_m, 0.5 * cfg.ego_width_m, cfg.ego_half_diagonal_m)
    _overlaps(centre, heading, agents.center, agents.yaw, agents.half_lw, agents.radius,
              agents.checked, ego, len(range(k)[:first_knot]), knots, depth, pairs)  # fmt: skip
    return knots, depth, pairs


@numba.njit(cache=True)
def _first_overlaps(
    centre: np.ndarray,
    heading: np.ndarray,
    a_centre: np.ndarray,
    a_yaw: np.ndarray,
    a_half: np.ndarray,
    a_radius: np.ndarray,
    checked: np.ndarray,
    ego: tuple[float, float, float],
    first: np.ndarray,
) -> None:
    """Writes first (E,) int: the first knot 0..K-1 at which each of E footprint sequences
    (as `_overlaps`) overlaps a checked box, K where none does; each is tested knot by knot
    up to that knot (the escapes: most are hit within a few knots)."""
    hl, hw, ego_radius = ego
    n_e, n_k = heading.shape
    for e in range(n_e):
        first[e] = n_k
        for k in range(n_k):
            cx, cy = centre[e, k, 0], centre[e, k, 1]
            ca, sa = math.cos(heading[e, k]), math.sin(heading[e, k])
            for a in range(checked.shape[0]):
                reach = a_radius[a] + ego_radius
                for m in range(checked.shape[1]):
                    if not checked[a, m, k]:
                        continue
                    dx, dy = a_centre[a, m, k, 0] - cx, a_centre[a, m, k, 1] - cy
                    if not dx * dx + dy * dy < reach * reach:
                        continue
                    cb, sb = math.cos(a_yaw[a, m, k]), math.sin(a_yaw[a, m, k])
                    if _sat_depth(dx, dy, ca, sa, hl, hw, cb, sb, a_half[a, 0], a_half[a, 1]) > 0:
                        first[e] = k
                        break
                if first[e] < n_k:
                    break
            if first[e] < n_k:
                break


def first_overlaps(
    centre: np.ndarray, heading: np.ndarray, agents: AgentKnots, cfg: RefineConfig
) -> np.ndarray:
    """(E,) int the first knot at which footprints with centres (E, K, 2) [m] and headings
    (E, K) [rad] overlap a considered, valid box of `agents` (`agent_overlap` with
    first_knot 0), K where they never do."""
    first = np.zeros(heading.shape[0], dtype=np.int64)
    ego = (0.5 * cfg.ego_length_m, 0.5 * cfg.ego_width_m, cfg.ego_half_diagonal_m)
    _first_overlaps(centre, heading, agents.center, agents.yaw, agents.half_lw, agents.radius,
                    agents.checked, ego, first)  # fmt: skip
    return first


@numba.njit(cache=True)
def _meets(box: np.ndarray, ax: float, ay: float, bx: float, by: float) -> bool:
    """Whether the rectangle box (4, 2) [m] (corners in order) meets the segment (ax, ay) ->
    (bx, by) [m]: no separating axis among its two edges and the segment normal (touching
    meets)."""
    for ux, uy in (
        (box[1, 0] - box[0, 0], box[1, 1] - box[0, 1]),
        (box[2, 0] - box[1, 0], box[2, 1] - box[1, 1]),
        (ay - by, bx - ax),  # the segment normal
    ):
        p_lo, p_hi = math.inf, -math.inf
        for j in range(4):
            p = box[j, 0] * ux + box[j, 1] * uy
            p_lo, p_hi = _minimum(p_lo, p), _maximum(p_hi, p)
        s0, s1 = ax * ux + ay * uy, bx * ux + by * uy
        if p_hi < _minimum(s0, s1) or p_lo > _maximum(s0, s1):
            return False
    return True


@numba.njit(cache=True, error_model="numpy")
def _crossings(fp: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> int:
    """`boundary_crossing_knots` of footprints fp (K, 4, 2) [m] and segments q0 -> q1 (G, 2)
    [m]. The segments tested are those whose bounding box meets that of the footprints at
    knots 1..K-1 (`refine.boundary_rows.near_segments`, reach 0), then at each knot those
    within its circumscribed circle (1e-9 relative and 1e-12 m^2 of slack)."""
    n_k, n_g = fp.shape[0], q0.shape[0]
    lo, hi = np.full(2, math.inf), np.full(2, -math.inf)
    for k in range(1, n_k):
        for j in range(4):
            for i in range(2):
                lo[i], hi[i] = _minimum(lo[i], fp[k, j, i]), _maximum(hi[i], fp[k, j, i])
    near = np.empty(n_g, np.int64)
    n = 0
    for g in range(n_g):
        x_in = _maximum(q0[g, 0], q1[g, 0]) >= lo[0] and _minimum(q0[g, 0], q1[g, 0]) <= hi[0]
        y_in = _maximum(q0[g, 1], q1[g, 1]) >= lo[1] and _minimum(q0[g, 1], q1[g, 1]) <= hi[1]
        if x_in and y_in:
            near[n] = g
            n += 1
    count = 0
    for k in range(1, n_k):
        cx, cy = 0.5 * (fp[k, 0, 0] + fp[k, 2, 0]), 0.5 * (fp[k, 0, 1] + fp[k, 2, 1])
        radius = math.hypot(fp[k, 0, 0] - cx, fp[k, 0, 1] - cy)
        reach2 = radius * radius * (1 + 1e-9) + 1e-12
        for i in range(n):
            g = near[i]
            dx, dy = q1[g, 0] - q0[g, 0], q1[g, 1] - q0[g, 1]
            rx, ry = cx - q0[g, 0], cy - q0[g, 1]
            tau = (rx * dx + ry * dy) / (dx * dx + dy * dy)
            tau = _minimum(_maximum(tau, 0.0), 1.0)  # np.clip: NaN (a zero segment) kept
            gx, gy = rx - tau * dx, ry - tau * dy
            if not gx * gx + gy * gy <= reach2:
                continue
            if _meets(fp[k], q0[g, 0], q0[g, 1], q1[g, 0], q1[g, 1]):
                count += 1
                break
    return count


@numba.njit(cache=True)
def _escape_crossings(fp: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """(E,) bool: a footprint of fp (E, K, 4, 2) [m] at a knot 1..K-1 meets a segment q0 ->
    q1 (G, 2) [m] (`_meets`), tested where their bounding boxes meet (`refine.unavoidable`)."""
    n_e, n_k, n_g = fp.shape[0], fp.shape[1], q0.shape[0]
    s_lo, s_hi = np.empty((n_g, 2)), np.empty((n_g, 2))
    for g in range(n_g):
        for i in range(2):
            s_lo[g, i], s_hi[g, i] = _minimum(q0[g, i], q1[g, i]), _maximum(q0[g, i], q1[g, i])
    hit = np.zeros(n_e, np.bool_)
    lo, hi = np.empty(2), np.empty(2)
    for e in range(n_e):
        for k in range(1, n_k):
            box = fp[e, k]
            for i in range(2):
                lo[i] = _minimum(_minimum(box[0, i], box[1, i]), _minimum(box[2, i], box[3, i]))
                hi[i] = _maximum(_maximum(box[0, i], box[1, i]), _maximum(box[2, i], box[3, i]))
            for g in range(n_g):
                x_in = lo[0] <= s_hi[g, 0] and hi[0] >= s_lo[g, 0]
                y_in = lo[1] <= s_hi[g, 1] and hi[1] >= s_lo[g, 1]
                if x_in and y_in and _meets(box, q0[g, 0], q0[g, 1], q1[g, 0], q1[g, 1]):
                    hit[e] = True
                    break
            if hit[e]:
                break
    return hit


@numba.njit(cache=True)
def _footprints(
    xy: np.ndarray, cos: np.ndarray, sin: np.ndarray, ahead: float, length: float, width: float
) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2) centres and (K, 4, 2) corners [m] of the ego footprints at positions xy (K, 2)
    [m] with heading cosines / sines (K,) (numpy's: numba's may differ in the last bit);
    ahead: the centre ahead of the position [m]; length, width: the footprint's [m]. The
    arithmetic and corner order of `ppad_opt.boxes.rect_corners`, so the same bits."""
    n_k = xy.shape[0]
    centre, corners = np.empty((n_k, 2)), np.empty((n_k, 4, 2))
    hl, hw = length * 0.5, width * 0.5
    for k in range(n_k):
        c, s = cos[k], sin[k]
        cx, cy = xy[k, 0] + ahead * c, xy[k, 1] + ahead * s
        centre[k, 0], centre[k, 1] = cx, cy
        lx, ly, wx, wy = hl * c, hl * s, -hw * s, hw * c
        for j, (sl, sw) in enumerate(((1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0))):
            corners[k, j, 0] = cx + sl * lx + sw * wx
            corners[k, j, 1] = cy + sl * ly + sw * wy
    return centre, corners


def _ego_boxes(xy: np.ndarray, heading: np.ndarray, cfg: RefineConfig) -> tuple[np.ndarray, ...]:
    """`_footprints` at positions (K, 2) [m] with headings (K,) [rad]: (K, 2) centres and
    (K, 4, 2) corners [m]."""
    return _footprints(xy, np.cos(heading), np.sin(heading), cfg.ego_center_ahead_m,
                       cfg.ego_length_m, cfg.ego_width_m)  # fmt: skip


def ego_footprints(xy: np.ndarray, heading: np.ndarray, cfg: RefineConfig) -> np.ndarray:
    """(K, 4, 2) [m] ego footprint corners at positions (K, 2) with headings (K,) [rad]."""
    return _ego_boxes(xy, heading, cfg)[1]


def agent_overlap(
    center: np.ndarray,
    heading: np.ndarray,
    agents: AgentKnots,
    cfg: RefineConfig,
    first_knot: int = 1,
) -> tuple[int, float, np.ndarray]:
    """(knots among first_knot..K-1 where the ego footprint (centres (K, 2) [m], headings
    (K,) [rad]) overlaps a considered, valid agent box, the largest SAT penetration depth [m]
    there (0 when none), (A, M) bool the (agent, mode) pairs overlapped). Only pairs whose
    bounding circles touch are tested (`_sat_depth`, as `ppad_opt.boxes.sat_overlap_centred`)."""
    knots, depth, pairs = _overlap_batch(center[None], heading[None], agents, cfg, first_knot)
    return int(knots[0]), float(depth[0]), pairs


def footprint_centres(xy: np.ndarray, heading: np.ndarray, cfg: RefineConfig) -> np.ndarray:
    """(K, 2) [m] ego footprint centres at positions (K, 2) with headings (K,) [rad]."""
    return _ego_boxes(xy, heading, cfg)[0]


def boundary_crossing_knots(footprints: np.ndarray, segments: Segments) -> int:
    """Knots among 1..K-1 where a footprint (K, 4, 2) meets one of the boundary `segments`
    (separating-axis test on the footprint's two axes and the segment normal). Only the
    (knot, segment) pairs whose segment passes within the footprint's circumscribed circle
    are tested: the others cannot meet."""
    return int(_crossings(footprints, segments[0], segments[1]))


def violation_report(
    dense: DenseTrajectory | None,
    agents: AgentKnots,
    segments: Segments,
    cfg: RefineConfig,
) -> ViolationReport:
    """The checks of a trajectory at the knots against `agents` and the boundary `segments`
    (`RefineInput.boundary_segments`); None or non-finite: kinematics None, 0 counts."""
    if dense is None or not (np.isfinite(dense.xy).all() and np.isfinite(dense.velocity).all()):
        return ViolationReport(None, 0, 0.0, 0)
    kin = check_kinematics(dense, cfg.limits)
    centre, footprints = _ego_boxes(dense.xy, dense.heading, cfg)
    knots, depth, pairs = agent_overlap(centre, dense.heading, agents, cfg)
    bnd = boundary_crossing_knots(footprints, segments) if segments[0].shape[0] else 0
    return ViolationReport(kin, knots, depth, bnd, colliding_pairs=pairs)
