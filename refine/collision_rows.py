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

from refine.agents import AgentKnots
from refine.config import RefineConfig
from refine.layout import SOFT_ROW_SCALE, ProblemLayout

__all__ = ["fill_collision_rows", "slot_boxes"]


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


def _overlap_face(
    sep: np.ndarray, best: np.ndarray, valid: np.ndarray, overlap: np.ndarray, cfg: RefineConfig
) -> tuple[int, int, int]:
    """(the face (0..3) of a slot's overlapping knots, the entry face or -1, the first
    overlapping knot >= 1) (module docstring).

    sep: (K, 4) [m] separations; best: (K,) best face; valid / overlap: (K,) bool.
    """
    pen = np.where(overlap[:, None], -sep, 0.0)  # (K, 4) penetration where overlapping
    total, worst = pen.sum(0), pen.max(0)
    first = int(np.argmax(overlap[1:])) + 1
    before = np.nonzero(valid[:first] & ~overlap[:first])[0]
    if before.size == 0:  # overlapping from the start (an agent on top of the ego)
        return int(np.argmin(total)), -1, first
    entry = int(best[before[-1]])
    total[entry ^ 1] = np.inf  # never through the agent
    total[(worst > cfg.swerve_max_m) & (np.arange(4) != entry)] = np.inf
    return int(np.argmin(total)), entry, first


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
) -> np.ndarray:
    """Fill the collision rows (module docstring); returns (S, K) bool active rows (k >= 1).

    xy_lin: (K, 2) [m] linearisation positions; heading: (K,) [rad] linearisation heading.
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
    ct, st = np.cos(heading), np.sin(heading)  # (K,)
    centre = xy_lin + cfg.ego_center_ahead_m * np.stack([ct, st], axis=-1)  # (K, 2)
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
    # -cos d): everything per face from (S', K) arrays
    ca, sa = np.cos(yaw), np.sin(yaw)  # (S', K)
    cd, sd = ca * ct + sa * st, sa * ct - ca * st
    hl, hw = 0.5 * cfg.ego_length_m, 0.5 * cfg.ego_width_m
    r_u = hl * np.abs(cd) + hw * np.abs(sd)
    r_w = hl * np.abs(sd) + hw * np.abs(cd)
    uc = ca * c[..., 0] + sa * c[..., 1]
    wc = -sa * c[..., 0] + ca * c[..., 1]
    up = ca * xy_lin[:, 0] + sa * xy_lin[:, 1]
    wp = -sa * xy_lin[:, 0] + ca * xy_lin[:, 1]
    m, ahead = cfg.collision_margin_m, cfg.ego_center_ahead_m
    el, ew = half[:, :1], half[:, 1:]  # (S', 1)
    bound = np.stack(
        [
            uc + el + r_u + m - ahead * cd,
            -uc + el + r_u + m + ahead * cd,
            wc + ew + r_w + m + ahead * sd,
            -wc + ew + r_w + m - ahead * sd,
        ],
        axis=-1,
    )  # (S', K, 4)
    sep = np.stack([up, -up, wp, -wp], axis=-1) - bound
    best = sep.argmax(-1)
    overlap = valid & (sep.max(-1) < 0)
    face = best.copy()
    for i in np.nonzero(overlap[:, 1:].any(axis=1))[0]:  # at most S slots
        chosen, entry, first = _overlap_face(sep[i], best[i], valid[i], overlap[i], cfg)
        face[i, overlap[i]] = chosen
        if chosen == entry:  # yielding: the later knots stay on the entry side too
            through = (np.arange(k) >= first) & valid[i] & (best[i] == (entry ^ 1))
            face[i, through] = entry
    hx = np.choose(face, [ca, -ca, -sa, sa])  # (S', K) the chosen face's outward normal
    hy = np.choose(face, [sa, -sa, ca, -ca])
    b = np.take_along_axis(bound, face[..., None], axis=2)[..., 0]  # (S', K)
    on = active[used, 1:]
    block[used, :, 0] = np.where(on, sc * hx[:, 1:], sc)
    block[used, :, 1] = np.where(on, sc * hy[:, 1:], 0.0)
    low = np.full((s, k - 1), -np.inf)
    low[used] = np.where(on, sc * b[:, 1:], -np.inf)
    l[rows] = low.reshape(-1)
    return active
