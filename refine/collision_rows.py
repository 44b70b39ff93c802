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

Keep-clear rows (`keep`, a linearisation that overlaps no agent: a clear escape, or an
answer of a pass from one): eight faces, the agent's four and the ego's own +t, -t, +n, -n
(projections: t . (p + ahead t - c) against hl + margin + the box's reach on t), so the
separating axis the check found is among them; each knot takes its best face, and a row
never asks for more than the linearisation's own clearance (sep < 0 only from the margin:
h . p_k >= h . p_lin then), so the linearisation meets every row.

Rows are active where the box exists and its bounding circle comes within
`activation_radius_m` of the ego's; inactive rows keep their entries and get l = -inf.
The loops over slots, knots and faces run in one numba kernel (`_collision_kernel`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ppad_opt.kinematics import unit_tangents
from refine.agents import AgentKnots
from refine.config import RefineConfig
from refine.layout import SOFT_ROW_SCALE, ProblemLayout

__all__ = ["fill_collision_rows"]

_FACE_U = np.array([1.0, -1.0, 0.0, 0.0])  # faces +u, -u, +w, -w on u
_FACE_W = np.array([0.0, 0.0, 1.0, -1.0])  # ... and on w


@numba.njit(cache=True)
def _argmax(v: np.ndarray, n: int) -> int:
    """Index of the largest of v[:n], the first one on ties or NaN (as `np.argmax`)."""
    best, top = 0, v[0]
    if math.isnan(top):
        return 0
    for f in range(1, n):
        if not v[f] <= top:
            best, top = f, v[f]
            if math.isnan(top):
                break
    return best


@numba.njit(cache=True)
def _overlap_faces(
    sep: np.ndarray,
    best: np.ndarray,
    valid: np.ndarray,
    overlap: np.ndarray,
    swerve_max: float,
    face: np.ndarray,
) -> None:
    """Write face (K,) int, the face (0..3) of every knot of one slot: the best one, except
    on the overlapping knots, which all get one face, and the knots a yielding slot is
    already past (module docstring).

    sep: (K, 4) [m] separations; best: (K,) best face; valid / overlap: (K,) bool;
    swerve_max [m].
    """
    k = best.shape[0]
    face[:] = best
    first = -1  # the first overlapping knot >= 1
    for j in range(1, k):
        if overlap[j]:
            first = j
            break
    if first < 0:
        return
    total, worst = np.zeros(4), np.zeros(4)  # penetration over the overlapping knots
    for j in range(k):
        for f in range(4):
            pen = -sep[j, f] if overlap[j] else 0.0
            total[f] += pen
            worst[f] = max(worst[f], pen)
    last = -1  # the last separated knot before `first`; -1: overlapping from the start
    for j in range(first):
        if valid[j] and not overlap[j]:
            last = j
    entry = best[last] if last >= 0 else -1
    if last >= 0:
        for f in range(4):  # never through the agent; another side only within swerve_max
            if f == entry ^ 1 or (worst[f] > swerve_max and f != entry):
                total[f] = np.inf
    chosen = _argmax(-total, 4)  # the least total penetration (np.argmin)
    yielding = last >= 0 and chosen == entry  # the later knots stay on the entry side too
    for j in range(k):
        if overlap[j]:
            face[j] = chosen
        if yielding and j >= first and valid[j] and best[j] == entry ^ 1:
            face[j] = entry


@numba.njit(cache=True)
def _collision_kernel(
    center: np.ndarray,
    yaw: np.ndarray,
    half_lw: np.ndarray,
    valid: np.ndarray,
    slot_agent: np.ndarray,
    slot_mode: np.ndarray,
    xy: np.ndarray,
    tangent: np.ndarray,
    params: tuple[float, float, float, float, float, float, float, float],
    keep: bool,
    block: np.ndarray,
    low: np.ndarray,
    up: np.ndarray,
    active: np.ndarray,
) -> None:
    """Fill the collision rows of S slots at K knots (module docstring).

    center (A, M, K, 2) [m], yaw (A, M, K) [rad], half_lw (A, 2) [m], valid (A, M, K) bool:
    the agent boxes; slot_agent / slot_mode (S,) int (-1: empty); xy (K, 2) [m] and tangent
    (K, 2) the linearisation; params: ahead, ego half diagonal, activation radius, ego half
    length / width, margin, swerve_max [m], the soft rows' scale. Writes block (S (K-1), 3)
    the row entries, low / up (S (K-1),) the bounds and active (S, K) bool (all False on
    entry).
    """
    ahead, half_diag, radius, hl, hw, margin, swerve, sc = params
    s, k = active.shape
    block[:, 0], block[:, 1], block[:, 2] = sc, 0.0, sc
    low[:], up[:] = -np.inf, np.inf
    if center.shape[0] == 0:
        return
    n_face = 8 if keep else 4
    sep = np.empty((k, 8))
    best = np.empty(k, np.int64)
    face = np.empty(k, np.int64)
    over = np.zeros(k, np.bool_)
    ca, sa = np.empty(k), np.empty(k)
    for i in range(s):
        a, m = slot_agent[i], slot_mode[i]
        if a < 0:
            continue
        box, box_yaw, ok = center[a, m], yaw[a, m], valid[a, m]
        el, ew = half_lw[a, 0], half_lw[a, 1]
        reach = math.hypot(el, ew) + half_diag
        used = False
        for j in range(1, k):  # knot 0 is pinned
            gap = math.hypot(
                xy[j, 0] + ahead * tangent[j, 0] - box[j, 0],
                xy[j, 1] + ahead * tangent[j, 1] - box[j, 1],
            )
            active[i, j] = ok[j] and gap - reach < radius
            used |= active[i, j]
        if not used:
            continue
        # faces 0..3 = +u, -u, +w, -w with u = (cos yaw, sin yaw), w = (-sin yaw, cos yaw);
        # with d = yaw - heading, h . t = (cos d, -cos d, -sin d, sin d), h . n = (sin d,
        # -sin d, cos d, -cos d); with U = u . (p_lin - c) + ahead cos d and W = w . (p_lin -
        # c) - ahead sin d the separations are (U, -U, W, -W) - (e_l + r_u + m, ..., e_w +
        # r_w + m)
        for j in range(k):
            ct, st = tangent[j, 0], tangent[j, 1]
            ca[j], sa[j] = math.cos(box_yaw[j]), math.sin(box_yaw[j])
            cd, sd = ca[j] * ct + sa[j] * st, sa[j] * ct - ca[j] * st
            acd, asd = abs(cd), abs(sd)
            rx, ry = xy[j, 0] - box[j, 0], xy[j, 1] - box[j, 1]
            along = ca[j] * rx + sa[j] * ry + ahead * cd
            across = ca[j] * ry - sa[j] * rx - ahead * sd
            reach_u = el + margin + hl * acd + hw * asd
            reach_w = ew + margin + hl * asd + hw * acd
            sep[j, 0], sep[j, 1] = along - reach_u, -along - reach_u
            sep[j, 2], sep[j, 3] = across - reach_w, -across - reach_w
            if keep:  # the ego's own faces: +t, -t, +n, -n
                fwd, side = ct * rx + st * ry + ahead, ct * ry - st * rx
                reach_t = hl + margin + el * acd + ew * asd
                reach_n = hw + margin + el * asd + ew * acd
                sep[j, 4], sep[j, 5] = fwd - reach_t, -fwd - reach_t
                sep[j, 6], sep[j, 7] = side - reach_n, -side - reach_n
            best[j] = _argmax(sep[j], n_face)
            over[j] = ok[j] and sep[j, best[j]] < 0
        if keep:
            face[:] = best
        else:
            _overlap_faces(sep, best, ok, over, swerve, face)
        for j in range(1, k):
            if not active[i, j]:
                continue
            f = face[j]
            if f < 4:  # the chosen face's normal: the agent's ...
                hx = _FACE_U[f] * ca[j] - _FACE_W[f] * sa[j]
                hy = _FACE_U[f] * sa[j] + _FACE_W[f] * ca[j]
            else:  # ... or the ego's
                hx = _FACE_U[f - 4] * tangent[j, 0] - _FACE_W[f - 4] * tangent[j, 1]
                hy = _FACE_U[f - 4] * tangent[j, 1] + _FACE_W[f - 4] * tangent[j, 0]
            row = i * (k - 1) + j - 1
            block[row, 0], block[row, 1] = sc * hx, sc * hy
            clearance = sep[j, f]  # by how much p_lin clears the row
            if keep:  # never more than p_lin has
                clearance = max(clearance, 0.0)
            low[row] = sc * (hx * xy[j, 0] + hy * xy[j, 1] - clearance)  # h . p_lin - sep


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
    keep: bool = False,
    margin: float | None = None,
) -> np.ndarray:
    """Fill the collision rows (module docstring); returns (S, K) bool active rows (k >= 1).

    xy_lin: (K, 2) [m] linearisation positions; heading: (K,) [rad] linearisation heading;
    tangent: optional (K, 2) (cos, sin) of heading (computed once per pass).
    """
    rows = layout.rows["collision"]
    active = np.zeros((layout.num_slots, layout.num_knots), dtype=bool)
    if tangent is None:
        tangent = unit_tangents(heading)
    params = (
        cfg.ego_center_ahead_m,
        cfg.ego_half_diagonal_m,
        cfg.activation_radius_m,
        0.5 * cfg.ego_length_m,
        0.5 * cfg.ego_width_m,
        cfg.collision_margin_m if margin is None else margin,
        cfg.swerve_max_m,
        SOFT_ROW_SCALE,  # an argument: numba's cache would keep another module's global
    )
    _collision_kernel(
        agents.center,
        agents.yaw,
        agents.half_lw,
        agents.valid,
        slot_agent,
        slot_mode,
        xy_lin,
        tangent,
        params,
        keep,
        layout.A_block(coo, "collision"),
        l[rows],
        u[rows],
        active,
    )
    return active
