"""Independent checks of a trajectory at the QP knots: kinematics, agent overlap, boundaries.

Used for `RefineResult.violations_before/after` and the "solved inaccurate" post-check; they
never look at OSQP's residuals. Planning frame (x right, y forward) [m]; K knots every
knot_dt_s; the ego footprint (cfg.ego_length_m x cfg.ego_width_m) is centred
cfg.ego_center_ahead_m ahead of the LiDAR position along the trajectory heading (its velocity
direction, held below 0.5 m/s, +y before the first moving knot, as `ppad_opt.kinematics`).
"""

from __future__ import annotations

import numpy as np

from ppad_opt.boxes import rect_corners, sat_overlap_centred
from ppad_opt.kinematics import DenseTrajectory, check_kinematics
from refine.agents import AgentKnots
from refine.boundary_rows import Segments, near_segments
from refine.config import RefineConfig
from refine.result import ViolationReport

__all__ = [
    "agent_overlap",
    "boundary_crossing_knots",
    "ego_footprints",
    "footprint_centres",
    "violation_report",
]


def ego_footprints(xy: np.ndarray, heading: np.ndarray, cfg: RefineConfig) -> np.ndarray:
    """(K, 4, 2) [m] ego footprint corners at positions (K, 2) with headings (K,) [rad]."""
    t = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    return rect_corners(xy + cfg.ego_center_ahead_m * t, cfg.ego_length_m, cfg.ego_width_m, heading)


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
    bounding circles touch are tested (`ppad_opt.boxes.sat_overlap_centred`)."""
    a, m = agents.valid.shape[:2]
    pairs = np.zeros((a, m), dtype=bool)
    if a == 0:
        return 0, 0.0, pairs
    dx = agents.center[..., 0] - center[:, 0]
    dy = agents.center[..., 1] - center[:, 1]
    reach = agents.radius + cfg.ego_half_diagonal_m  # (A,) bounding circles touch
    mask = dx * dx + dy * dy < (reach * reach)[:, None, None]
    mask &= agents.checked
    mask[:, :, :first_knot] = False
    ai, mi, ki = np.nonzero(mask)
    if ai.size == 0:
        return 0, 0.0, pairs
    half_ego = np.array([0.5 * cfg.ego_length_m, 0.5 * cfg.ego_width_m])
    depth = sat_overlap_centred(
        center[ki], heading[ki], half_ego, agents.center[ai, mi, ki], agents.yaw[ai, mi, ki],
        agents.half_lw[ai],
    )  # fmt: skip
    hit = depth > 0
    if not hit.any():
        return 0, 0.0, pairs
    pairs[ai[hit], mi[hit]] = True
    return int(np.unique(ki[hit]).size), float(depth[hit].max()), pairs


def footprint_centres(xy: np.ndarray, heading: np.ndarray, cfg: RefineConfig) -> np.ndarray:
    """(K, 2) [m] ego footprint centres at positions (K, 2) with headings (K,) [rad]."""
    t = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    return xy + cfg.ego_center_ahead_m * t


def boundary_crossing_knots(footprints: np.ndarray, segments: Segments) -> int:
    """Knots among 1..K-1 where a footprint (K, 4, 2) meets one of the boundary `segments`
    (separating-axis test on the footprint's two axes and the segment normal). Only the
    (knot, segment) pairs whose segment passes within the footprint's circumscribed circle
    are tested: the others cannot meet."""
    fp = footprints[1:]  # (K-1, 4, 2)
    q0, q1, _ = near_segments(*segments, fp.reshape(-1, 2), 0.0)
    if q0.shape[0] == 0:
        return 0
    centre = 0.5 * (fp[:, 0] + fp[:, 2])  # (K-1, 2) opposite corners
    radius = np.hypot(*(fp[:, 0] - centre).T)  # (K-1,)
    d = q1 - q0  # (G, 2)
    rel = centre[:, None] - q0[None]  # (K-1, G, 2)
    tau = np.clip((rel * d).sum(-1) / (d * d).sum(-1), 0.0, 1.0)
    gap = rel - tau[..., None] * d
    ki, gi = np.nonzero((gap * gap).sum(-1) <= (radius * radius)[:, None] * (1 + 1e-9) + 1e-12)
    if ki.size == 0:
        return 0
    box, a, b = fp[ki], q0[gi], q1[gi]  # (P, 4, 2), (P, 2), (P, 2)
    seg = b - a
    axes = (box[:, 1] - box[:, 0], box[:, 2] - box[:, 1], np.stack([-seg[:, 1], seg[:, 0]], -1))
    separated = np.zeros(ki.size, dtype=bool)
    for ax in axes:  # (P, 2) each
        pb = (box * ax[:, None]).sum(-1)  # (P, 4)
        s0, s1 = (a * ax).sum(-1), (b * ax).sum(-1)
        separated |= (pb.max(-1) < np.minimum(s0, s1)) | (pb.min(-1) > np.maximum(s0, s1))
    return int(np.unique(ki[~separated]).size)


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
    centre = footprint_centres(dense.xy, dense.heading, cfg)
    knots, depth, pairs = agent_overlap(centre, dense.heading, agents, cfg)
    bnd = 0
    if segments[0].shape[0]:
        bnd = boundary_crossing_knots(ego_footprints(dense.xy, dense.heading, cfg), segments)
    return ViolationReport(kin, knots, depth, bnd, colliding_pairs=pairs)
