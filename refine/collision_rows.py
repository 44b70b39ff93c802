"""Soft collision half-planes against predicted agent boxes (one slack per slot and knot).

For a slot (agent a, mode m) at knot k, with the agent box centre c, its four outward face
normals h (front +u, rear -u, left +w, right -w; u = (cos yaw, sin yaw), w its left normal)
and half extents e_a(h) (half length for +-u, half width for +-w), the ego footprint (half
length / width hl, hw, centre `ego_center_ahead_m` ahead of the planned LiDAR position p_k
along the linearisation tangent t_k, normal n_k) projects on h to r(h) = hl |h.t_k| +
hw |h.n_k|. The row

    h . p_k + s_slot,k >= h . c + e_a(h) + r(h) + margin - ahead (h . t_k)

keeps the footprint's projection on h clear of the agent's (a separating axis) unless the
knot's own slack s_slot,k >= 0 is used (a knot that cannot be cleared relaxes only itself).
Its separation at the linearisation point is
sep(h) = h . (p_lin + ahead t) - (h . c + e_a(h) + r(h) + margin).

Face choice (the SCP linearisation): where some face separates (max sep >= 0) the best one;
on the knots where none does (the linearised plan overlaps the widened box), one face for
all of them. The plan came from the "entry" face (the best one at the last separated knot
before the first overlap): it may stay on that side (brake / yield), or pass on another
side when that needs a push of at most `swerve_max_m` at every overlapping knot (then the
one with the least total penetration), never jump through to the opposite face; when it
yields, the later knots that are already past the agent (best face opposite the entry one)
keep the entry face as well. An agent
overlapping from the start (on top of the ego) gets the face of least total penetration.

Rows are active where the box exists and its bounding circle comes within
`activation_radius_m` of the ego's; inactive rows keep their entries and get l = -inf.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.kinematics import unit_tangents
from refine.agents import AgentKnots
from refine.config import RefineConfig
from refine.layout import SOFT_ROW_SCALE, ProblemLayout

__all__ = ["fill_collision_rows", "slot_boxes"]

_FACE_U = np.array([1.0, -1.0, 0.0, 0.0])  # faces +u, -u, +w, -w on u
_FACE_W = np.array([0.0, 0.0, 1.0, -1.0])  # ... and on w


def slot_boxes(
    agents: AgentKnots, slot_agent: np.ndarray, slot_mode: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per slot: centre (S, K, 2) [m], yaw (S, K) [rad], half l/w (S, 2) [m], valid (S, K)."""
    used = slot_agent >= 0
    ai, mi = np.where(used, slot_agent, 0), np.where(used, slot_mode, 0)
    if agents.center.shape[0] == 0:
        k = agents.center.shape[2]
        s = slot_agent.shape[0]
        return np.zeros((s, k, 2)), np.zeros((s, k)), np.zeros((s, 2)), np.zeros((s, k), bool)
    valid = agents.valid[ai, mi] & used[:, None]
    return agents.center[ai, mi], agents.yaw[ai, mi], agents.half_lw[ai], valid


def _overlap_faces(
    sep: np.ndarray, best: np.ndarray, valid: np.ndarray, overlap: np.ndarray, cfg: RefineConfig
) -> np.ndarray:
    """(S', K) the face (0..3) of every knot: the best one, except on the overlapping knots
    of a slot, which all get one face, and the knots a yielding slot is already past
    (module docstring).

    sep: (S', K, 4) [m] separations; best: (S', K) best face; valid / overlap: (S', K) bool.
    """
    face = best.copy()
    hit = overlap[:, 1:].any(axis=1)  # (S',) slots overlapping at some knot >= 1
    if not hit.any():
        return face
    sep, best, valid, overlap = sep[hit], best[hit], valid[hit], overlap[hit]
    k = overlap.shape[1]
    knot = np.arange(k)
    pen = np.where(overlap[..., None], -sep, 0.0)  # (H, K, 4) penetration where overlapping
    total, worst = pen.sum(axis=1), pen.max(axis=1)  # (H, 4)
    first = np.argmax(overlap[:, 1:], axis=1) + 1  # (H,) first overlapping knot >= 1
    clear = valid & ~overlap & (knot < first[:, None])  # separated knots before it
    entered = clear.any(axis=1)  # else overlapping from the start (an agent on the ego)
    last = k - 1 - np.argmax(clear[:, ::-1], axis=1)  # the last separated knot before
    entry = np.where(entered, best[np.arange(best.shape[0]), last], -1)
    faces = np.arange(4)
    barred = (faces == (entry ^ 1)[:, None]) | (
        (worst > cfg.swerve_max_m) & (faces != entry[:, None])
    )  # never through the agent; another side only within swerve_max_m
    chosen = np.argmin(np.where(barred & entered[:, None], np.inf, total), axis=1)  # (H,)
    sub = np.where(overlap, chosen[:, None], best)
    yielding = entered & (chosen == entry)  # the later knots stay on the entry side too
    through = yielding[:, None] & (knot >= first[:, None]) & valid & (best == (entry ^ 1)[:, None])
    face[hit] = np.where(through, entry[:, None], sub)
    return face


def fill_collision_rows(
    coo: np.ndarray,
    l: np.ndarray,  # noqa: E741
    u: np.ndarray,
    layout: ProblemLayout,
    agents: AgentKnots,
    slot_agent: np.ndarray,
    slot_mode: np.ndarray,
    xy_lin: np.ndarray,
    heading: np.ndarray,
    cfg: RefineConfig,
    tangent: np.ndarray | None = None,
) -> np.ndarray:
    """Fill the collision rows (module docstring); returns (S, K) bool active rows (k >= 1).

    xy_lin: (K, 2) [m] linearisation positions; heading: (K,) [rad] linearisation heading;
    tangent: optional (K, 2) (cos, sin) of heading (computed once per pass).
    """
    s, k = layout.num_slots, layout.num_knots
    rows = layout.rows["collision"]
    block = layout.A_block(coo, "collision").reshape(s, k - 1, 3)
    active = np.zeros((s, k), dtype=bool)
    sc = SOFT_ROW_SCALE
    block[..., 0], block[..., 1], block[..., 2] = sc, 0.0, sc
    l[rows], u[rows] = -np.inf, np.inf
    if s == 0 or not (slot_agent >= 0).any():
        return active
    c_all, yaw_all, half_all, valid_all = slot_boxes(agents, slot_agent, slot_mode)
    if tangent is None:
        tangent = unit_tangents(heading)
    ct, st = tangent[:, 0], tangent[:, 1]  # (K,)
    centre = xy_lin + cfg.ego_center_ahead_m * tangent  # (K, 2)
    gap = np.hypot(centre[:, 0] - c_all[..., 0], centre[:, 1] - c_all[..., 1])
    reach = np.hypot(half_all[:, :1], half_all[:, 1:]) + cfg.ego_half_diagonal_m  # (S, 1)
    active = valid_all & (gap - reach < cfg.activation_radius_m)
    active[:, 0] = False  # knot 0 is pinned
    used = np.nonzero(active.any(axis=1))[0]  # only slots with an active row get faces
    if used.size == 0:
        return active
    c, yaw, half, valid = c_all[used], yaw_all[used], half_all[used], valid_all[used]
    # faces 0..3 = +u, -u, +w, -w with u = (cos yaw, sin yaw), w = (-sin yaw, cos yaw); with
    # d = yaw - heading, h . t = (cos d, -cos d, -sin d, sin d), h . n = (sin d, -sin d, cos d,
    # -cos d); with U = u . (p_lin - c) + ahead cos d and W = w . (p_lin - c) - ahead sin d the
    # separations are (U, -U, W, -W) - (e_l + r_u + m, e_l + r_u + m, e_w + r_w + m, ...)
    ca, sa = np.cos(yaw), np.sin(yaw)  # (S', K)
    cd, sd = ca * ct + sa * st, sa * ct - ca * st
    acd, asd = np.abs(cd), np.abs(sd)
    hl, hw = 0.5 * cfg.ego_length_m, 0.5 * cfg.ego_width_m
    m, ahead = cfg.collision_margin_m, cfg.ego_center_ahead_m
    rx, ry = xy_lin[:, 0] - c[..., 0], xy_lin[:, 1] - c[..., 1]
    along = ca * rx + sa * ry + ahead * cd
    across = ca * ry - sa * rx - ahead * sd
    reach_u = half[:, :1] + m + hl * acd + hw * asd
    reach_w = half[:, 1:] + m + hl * asd + hw * acd
    sep = np.stack([along - reach_u, -along - reach_u, across - reach_w, -across - reach_w], -1)
    best = sep.argmax(-1)  # (S', K, 4) -> (S', K)
    slot_i, knot_i = np.arange(used.size)[:, None], np.arange(k)[None, :]
    overlap = valid & (sep[slot_i, knot_i, best] < 0)
    face = _overlap_faces(sep, best, valid, overlap, cfg)
    along_sign, across_sign = _FACE_U[face], _FACE_W[face]  # the chosen face's normal:
    hx = along_sign * ca - across_sign * sa  # (S', K)
    hy = along_sign * sa + across_sign * ca
    b = hx * xy_lin[:, 0] + hy * xy_lin[:, 1] - sep[slot_i, knot_i, face]  # h . p_lin - sep
    on = active[used, 1:]
    block[used, :, 0] = np.where(on, sc * hx[:, 1:], sc)
    block[used, :, 1] = np.where(on, sc * hy[:, 1:], 0.0)
    low = np.full((s, k - 1), -np.inf)
    low[used] = np.where(on, sc * b[:, 1:], -np.inf)
    l[rows] = low.reshape(-1)
    return active
