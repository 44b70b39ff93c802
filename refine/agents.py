"""Predicted agent boxes at the QP knots, and which (agent, mode) pairs get collision rows.

Planning frame (x right, y forward) [m], headings [rad] CCW from +x, knots k = 0..K-1 every
knot_dt_s. Forecast steps are at t = plan_dt_s, 2 plan_dt_s, ...; t = 0 is the agent's current
pose (given, or extrapolated back linearly from the first two steps). Boxes are interpolated
linearly in time (yaw along the shorter arc); NaN anywhere in a box's inputs makes it invalid.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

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


@functools.lru_cache(maxsize=16)
def _interpolation(
    num_knots: int, knot_dt: float, plan_dt: float, steps: int
) -> tuple[np.ndarray, ...]:
    """(K, T + 1) one-hot gathers of the forecast step before / after each knot, the
    interpolation weights W = (1 - frac) before + frac after, and the (K, 1) fractions."""
    tk = np.arange(num_knots) * knot_dt / plan_dt  # knot time in plan steps
    i0 = np.minimum(np.floor(tk + 1e-9).astype(np.int64), steps - 1)
    frac = (tk - i0)[:, None]
    before = np.zeros((num_knots, steps + 1))
    before[np.arange(num_knots), i0] = 1.0
    after = np.zeros((num_knots, steps + 1))
    after[np.arange(num_knots), i0 + 1] = 1.0
    weights = (1.0 - frac) * before + frac * after
    out = (before, after, weights, frac)
    for arr in out:
        arr.setflags(write=False)
    return out


def agent_knots(inp: RefineInput, cfg: RefineConfig) -> AgentKnots:
    """Interpolate the forecasts of `inp` to the cfg knots (module docstring). A knot is
    valid when the steps it is interpolated from (weight > 0) and the box size are finite."""
    xy, yaw = inp.agent_xy, inp.agent_yaw_rad  # (A, M, T, 2), (A, M, T)
    a, m, t = yaw.shape
    if inp.agent_current_xy is not None:
        c0 = np.broadcast_to(inp.agent_current_xy[:, None, None, :], (a, m, 1, 2))
    elif t >= 2:
        c0 = 2.0 * xy[:, :, :1] - xy[:, :, 1:2]
    else:
        c0 = xy[:, :, :1]
    if inp.agent_current_yaw_rad is not None:
        y0 = np.broadcast_to(inp.agent_current_yaw_rad[:, None, None], (a, m, 1))
    else:
        y0 = yaw[:, :, :1]
    cx = np.concatenate([c0, xy], axis=2)  # (A, M, T + 1, 2) at t = 0, dt, ..., T dt
    cy = np.concatenate([y0, yaw], axis=2)
    before, after, weights, frac = _interpolation(cfg.num_knots, cfg.knot_dt_s, cfg.plan_dt_s, t)
    bad = ~(np.isfinite(cx).all(-1) & np.isfinite(cy))  # (A, M, T + 1)
    any_bad = bool(bad.any())
    if any_bad:
        cx = np.where(bad[..., None], 0.0, cx)
        cy = np.where(bad, 0.0, cy)
    center = weights @ cx  # (A, M, K, 2)
    lo, hi = cy @ before.T, cy @ after.T  # (A, M, K)
    heading = lo + frac[:, 0] * wrap_angle(hi - lo)
    size = np.abs(inp.agent_size_lw_m)
    if any_bad:
        valid = (bad.astype(np.float64) @ (weights > 0).T) == 0
    else:  # every step finite: every knot valid
        valid = np.ones(heading.shape, dtype=bool)
    valid &= np.isfinite(size).all(-1)[:, None, None]
    if not valid.all():
        center = np.where(valid[..., None], center, 0.0)
        heading = np.where(valid, heading, 0.0)
    half = np.where(np.isfinite(size), 0.5 * size, 0.0)
    scores = np.where(np.isfinite(inp.agent_scores), inp.agent_scores, -np.inf)
    considered = scores >= cfg.agent_score_threshold
    if m > cfg.max_modes:  # keep the max_modes best-scored modes of each agent
        rank = np.argsort(np.argsort(-scores, axis=1, kind="stable"), axis=1, kind="stable")
        considered &= rank < cfg.max_modes
    return AgentKnots(center, heading, half, valid, considered)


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
    avoided). Returns (S,) agent and (S,) mode indices.
    """
    s = cfg.collision_slots
    slot_agent = np.full(s, -1, dtype=np.int64)
    slot_mode = np.full(s, -1, dtype=np.int64)
    a = agents.center.shape[0]
    if a == 0 or s == 0:
        return slot_agent, slot_mode
    dx = agents.center[:, :, 1:, 0] - ego_center[1:, 0]
    dy = agents.center[:, :, 1:, 1] - ego_center[1:, 1]
    d2 = np.where(agents.checked[:, :, 1:], dx * dx + dy * dy, np.inf).min(axis=-1)  # (A, M)
    d = np.sqrt(d2) - (agents.radius[:, None] + cfg.ego_half_diagonal_m)  # inf unconsidered
    if priority is not None:
        d = np.where(priority & agents.considered, d - _PRIORITY_M, d)
    near = d < cfg.activation_radius_m
    agent_clear = np.where(near, d, np.inf).min(axis=1)  # (A,)
    order = np.argsort(agent_clear, kind="stable")[: cfg.max_agents]
    keep = np.zeros(a, dtype=bool)
    keep[order[agent_clear[order] < np.inf]] = True
    d = np.where(near & keep[:, None], d, np.inf)
    flat = np.argsort(d, axis=None, kind="stable")[:s]
    flat = flat[d.reshape(-1)[flat] < np.inf]
    ai, mi = np.unravel_index(flat, d.shape)
    slot_agent[: ai.shape[0]] = ai
    slot_mode[: mi.shape[0]] = mi
    return slot_agent, slot_mode
