"""Predicted agent boxes at the QP knots, and which (agent, mode) pairs get collision rows.

Planning frame (x right, y forward) [m], headings [rad] CCW from +x, knots k = 0..K-1 every
knot_dt_s. Forecast steps are at t = plan_dt_s, 2 plan_dt_s, ...; t = 0 is the agent's current
pose (given, or extrapolated back linearly from the first two steps). Boxes are interpolated
linearly in time (yaw along the shorter arc); NaN anywhere in a box's inputs makes it invalid.
The interpolation (`agent_knots`) and the slot ranking (`select_slots`) loop over agents,
modes and knots in numba.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from refine.config import RefineConfig
from refine.inputs import RefineInput

__all__ = ["AgentKnots", "agent_knots", "select_slots", "wrap_angle"]

_PRIORITY_M = 1e6  # [m] subtracted from a priority pair's clearance: ranked before all others


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (x + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class AgentKnots:
    """A agents x M modes at K knots: center (A, M, K, 2) [m], yaw (A, M, K) [rad],
    half_lw (A, 2) [m] half length / width, valid (A, M, K) bool, considered (A, M) bool
    (finite score >= the threshold and among the agent's `max_modes` best)."""

    center: np.ndarray
    yaw: np.ndarray
    half_lw: np.ndarray
    valid: np.ndarray
    considered: np.ndarray

    @functools.cached_property
    def checked(self) -> np.ndarray:
        """(A, M, K) bool the boxes the checks look at: valid knots of considered pairs
        (computed once per sample, read-only)."""
        mask = self.valid & self.considered[:, :, None]
        mask.setflags(write=False)
        return mask

    @functools.cached_property
    def radius(self) -> np.ndarray:
        """(A,) [m] bounding-circle radii (computed once: every pass and check reads them)."""
        return np.hypot(self.half_lw[:, 0], self.half_lw[:, 1])


@numba.njit(cache=True)
def _knot_kernel(
    xy: np.ndarray,
    yaw: np.ndarray,
    size: np.ndarray,
    scores: np.ndarray,
    current_xy: np.ndarray | None,
    current_yaw: np.ndarray | None,
    params: tuple[int, float, float, float, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """center (A, M, K, 2) [m], yaw (A, M, K) [rad], half_lw (A, 2) [m], valid (A, M, K),
    considered (A, M) of `agent_knots`.

    xy (A, M, T, 2) [m], yaw (A, M, T) [rad]: the forecast steps; size (A, 2) [m] length,
    width; scores (A, M) [-]; current_xy (A, 2) [m] / current_yaw (A,) [rad] or None;
    params: knots K, knot dt [s], plan dt [s], score threshold [-], max modes.
    """
    k_num, knot_dt, plan_dt, threshold, max_modes = params
    a, m, t = yaw.shape
    center = np.zeros((a, m, k_num, 2))
    heading = np.zeros((a, m, k_num))
    valid = np.zeros((a, m, k_num), np.bool_)
    half = np.zeros((a, 2))
    cx = np.empty((t + 1, 2))  # one pair's steps at t = 0, dt, ..., T dt; bad ones 0
    cy = np.empty(t + 1)
    bad = np.empty(t + 1, np.bool_)
    turn = np.empty(t)  # wrap_angle(cy[s + 1] - cy[s]) [rad]
    before = np.empty(k_num, np.int64)  # the step before each knot, and the fraction past it
    frac = np.empty(k_num)
    for k in range(k_num):
        tk = k * knot_dt / plan_dt  # knot time in plan steps
        before[k] = min(int(np.floor(tk + 1e-9)), t - 1)
        frac[k] = tk - before[k]
    for i in range(a):
        size_ok = np.isfinite(size[i, 0]) and np.isfinite(size[i, 1])
        for d in range(2):
            if np.isfinite(size[i, d]):
                half[i, d] = 0.5 * abs(size[i, d])
        for j in range(m):
            for s in range(t + 1):
                if s > 0:
                    x, y, h = xy[i, j, s - 1, 0], xy[i, j, s - 1, 1], yaw[i, j, s - 1]
                else:
                    if current_xy is not None:
                        x, y = current_xy[i, 0], current_xy[i, 1]
                    elif t >= 2:
                        x = 2.0 * xy[i, j, 0, 0] - xy[i, j, 1, 0]
                        y = 2.0 * xy[i, j, 0, 1] - xy[i, j, 1, 1]
                    else:
                        x, y = xy[i, j, 0, 0], xy[i, j, 0, 1]
                    h = yaw[i, j, 0] if current_yaw is None else current_yaw[i]
                bad[s] = not (np.isfinite(x) and np.isfinite(y) and np.isfinite(h))
                if bad[s]:
                    x = y = h = 0.0
                cx[s, 0], cx[s, 1], cy[s] = x, y, h
            for s in range(t):
                turn[s] = (cy[s + 1] - cy[s] + np.pi) % (2 * np.pi) - np.pi
            for k in range(k_num):
                s0, f = before[k], frac[k]  # weights 1 - f on step s0, f on s0 + 1
                if not size_ok or (bad[s0] and 1.0 - f > 0) or (bad[s0 + 1] and f > 0):
                    continue
                valid[i, j, k] = True
                for d in range(2):
                    center[i, j, k, d] = (1.0 - f) * cx[s0, d] + f * cx[s0 + 1, d]
                heading[i, j, k] = cy[s0] + f * turn[s0]
    considered = np.zeros((a, m), np.bool_)
    for i in range(a):
        for j in range(m):
            sj = scores[i, j] if np.isfinite(scores[i, j]) else -np.inf
            rank = 0  # position in a stable best-first order (ties: lower mode first)
            if m > max_modes:
                for q in range(m):
                    sq = scores[i, q] if np.isfinite(scores[i, q]) else -np.inf
                    if sq > sj or (sq == sj and q < j):
                        rank += 1
            considered[i, j] = sj >= threshold and rank < max_modes
    return center, heading, half, valid, considered


def agent_knots(inp: RefineInput, cfg: RefineConfig) -> AgentKnots:
    """Interpolate the forecasts of `inp` to the cfg knots (module docstring). A knot is
    valid when the steps it is interpolated from (weight > 0) and the box size are finite."""
    params = (
        cfg.num_knots,
        cfg.knot_dt_s,
        cfg.plan_dt_s,
        cfg.agent_score_threshold,
        cfg.max_modes,
    )
    return AgentKnots(
        *_knot_kernel(
            inp.agent_xy,
            inp.agent_yaw_rad,
            inp.agent_size_lw_m,
            inp.agent_scores,
            inp.agent_current_xy,
            inp.agent_current_yaw_rad,
            params,
        )
    )


@numba.njit(cache=True)
def _nearest(d: np.ndarray, count: int) -> np.ndarray:
    """The flat indices of the (up to) `count` smallest finite entries of d (n,), nearest
    first, the first index on ties (the order of a stable argsort)."""
    taken = np.zeros(d.shape[0], np.bool_)
    out = np.empty(min(count, d.shape[0]), np.int64)
    n = 0
    while n < out.shape[0]:
        pick, low = -1, np.inf
        for i in range(d.shape[0]):
            if not taken[i] and d[i] < low:
                pick, low = i, d[i]
        if pick < 0:
            break
        taken[pick] = True
        out[n] = pick
        n += 1
    return out[:n]


@numba.njit(cache=True)
def _slot_kernel(
    center: np.ndarray,
    checked: np.ndarray,
    considered: np.ndarray,
    radius: np.ndarray,
    ego_center: np.ndarray,
    priority: np.ndarray,
    use_priority: bool,
    params: tuple[float, float, int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """(S,) agent and (S,) mode of the slots, -1 when empty (`select_slots`).

    center (A, M, K, 2) [m], checked (A, M, K) bool, considered (A, M) bool, radius (A,) [m]:
    the agent boxes; ego_center (K, 2) [m]; priority (A, M) bool, read when use_priority;
    params: ego half diagonal [m], activation radius [m], max_agents, slots S.
    """
    half_diag, activation, max_agents, s = params
    slot_agent = np.full(s, -1, np.int64)
    slot_mode = np.full(s, -1, np.int64)
    a, m, k = checked.shape
    if a == 0 or s == 0:
        return slot_agent, slot_mode
    d = np.empty((a, m))  # clearance [m], priority pairs first; inf: not near
    agent_clear = np.full(a, np.inf)
    for i in range(a):
        for j in range(m):
            d2 = np.inf
            for t in range(1, k):
                if checked[i, j, t]:
                    dx = center[i, j, t, 0] - ego_center[t, 0]
                    dy = center[i, j, t, 1] - ego_center[t, 1]
                    d2k = dx * dx + dy * dy
                    if math.isnan(d2k):  # NaN propagates (as np.min)
                        d2 = np.nan
                        break
                    d2 = min(d2, d2k)
            d[i, j] = math.sqrt(d2) - (radius[i] + half_diag)
            if use_priority and priority[i, j] and considered[i, j]:
                d[i, j] -= _PRIORITY_M
            if not d[i, j] < activation:
                d[i, j] = np.inf
            agent_clear[i] = min(agent_clear[i], d[i, j])
    keep = np.zeros(a, np.bool_)
    keep[_nearest(agent_clear, max_agents)] = True
    for i in range(a):
        if not keep[i]:
            d[i, :] = np.inf
    flat = _nearest(d.reshape(-1), s)
    slot_agent[: flat.shape[0]] = flat // m
    slot_mode[: flat.shape[0]] = flat % m
    return slot_agent, slot_mode


def select_slots(
    agents: AgentKnots,
    ego_center: np.ndarray,
    cfg: RefineConfig,
    priority: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The (agent, mode) of each of the cfg.collision_slots row blocks, -1 when empty.

    ego_center: (K, 2) [m] ego footprint centres along the linearisation. Pairs are ranked by
    their bounding-circle clearance to the ego over knots 1..K-1; only agents closer than
    cfg.activation_radius_m count, at most cfg.max_agents of them (nearest first), then the
    nearest pairs fill the slots. priority: optional (A, M) bool pairs ranked before all
    others (those the previous answer overlaps: a pair left out of the slots is never
    avoided). Returns (S,) agent and (S,) mode indices (the ranking runs in numba).
    """
    params = (
        cfg.ego_half_diagonal_m,
        cfg.activation_radius_m,
        cfg.max_agents,
        cfg.collision_slots,
    )
    return _slot_kernel(
        agents.center,
        agents.checked,
        agents.considered,
        agents.radius,
        ego_center,
        agents.considered if priority is None else priority,
        priority is not None,
        params,
    )
