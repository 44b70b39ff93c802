"""ego_progress_along_expert_route (EP), ego_is_making_progress, route_completion.

Source: nuplan-devkit `planning/metrics/evaluation_metrics/common/
ego_progress_along_expert_route.py` and `ego_is_making_progress.py`. nuPlan measures progress
along the baselines of the roadblocks the expert drove; here along `route_xy`, the expert
route as one polyline from the scenario start to the expert's final position.

- Progress of a track: the arc length of its rear axle's projection on the route at the last
  step minus at the first. The route is the path the expert's rear axle drove, so the rear
  axle (not nuPlan's box centre) is the point that follows it. Each step is projected on the
  route near the previous step's projection (within `SEARCH_BACK_M` behind and
  `SEARCH_AHEAD_M` ahead), so a route that passes a place twice is never short-cut.
- EP = 0 if the ego progress < -2 m, else min(1, max(ego, 2 m) / max(expert, 2 m)) with the
  nuPlan floor `ep_min_progress_m` = 2 m (an expert that stood still gives 1).
- Making progress: EP >= 0.2.
- Route completion = the ego progress / the route length from the ego's start projection,
  clipped to [0, 1] (1 on a route shorter than 0.1 m).

NAVSIM's EP is the progress relative to the best PDM-Closed proposal (1 when that is below
5 m); here the expert is the reference in both scores.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics.config import MetricsConfig

__all__ = ["ego_progress", "route_arc_length", "route_completion"]

SEARCH_BACK_M = 10.0  # [m] a step's projection searched this far behind the previous one
SEARCH_AHEAD_M = 20.0  # [m] and this far ahead (2 m per 0.1 s step at most in practice)
MIN_ROUTE_M = 0.1  # [m] a shorter route is no route


def route_arc_length(route_xy: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N,) arc length [m] of the projections of a track (N, 2) on the route (R, 2) [m],
    each near the previous (module docstring); zeros on a route of one point."""
    route = np.asarray(route_xy, dtype=np.float64)
    n = xy.shape[0]
    if route.shape[0] < 2 or n == 0:
        return np.zeros(n)
    a, b = route[:-1], route[1:]
    seg = b - a
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    s0 = np.concatenate([[0.0], np.cumsum(seg_len)])[:-1]
    rel = xy[:, None, :] - a[None]  # (N, S, 2)
    t = np.clip((rel * seg[None]).sum(-1) / np.maximum(seg_len**2, 1e-12)[None], 0.0, 1.0)
    foot = a[None] + t[..., None] * seg[None]
    dist = np.hypot(*(xy[:, None, :] - foot).transpose(2, 0, 1))  # (N, S)
    s = s0[None] + t * seg_len[None]
    out = np.empty(n)
    prev = float(s[0, np.argmin(dist[0])])
    for k in range(n):
        near = (s[k] >= prev - SEARCH_BACK_M) & (s[k] <= prev + SEARCH_AHEAD_M)
        row = np.where(near, dist[k], np.inf)
        j = int(np.argmin(row)) if near.any() else int(np.argmin(dist[k]))
        prev = out[k] = float(s[k, j])
    return out


def ego_progress(
    route_xy: np.ndarray, ego_xy: np.ndarray, expert_xy: np.ndarray, cfg: MetricsConfig
) -> tuple[float, float, float]:
    """(EP in [0, 1], ego progress [m], expert progress [m]) of rear-axle tracks (N, 2)."""
    s_ego = route_arc_length(route_xy, ego_xy)
    s_exp = route_arc_length(route_xy, expert_xy)
    ego = float(s_ego[-1] - s_ego[0]) if s_ego.size else 0.0
    expert = float(s_exp[-1] - s_exp[0]) if s_exp.size else 0.0
    floor = cfg.ep_min_progress_m
    if ego < -floor:
        return 0.0, ego, expert
    return min(1.0, max(ego, floor) / max(expert, floor)), ego, expert


def route_completion(route_xy: np.ndarray, ego_xy: np.ndarray) -> float:
    """Ego progress / remaining route length from its start, in [0, 1] (module docstring)."""
    route = np.asarray(route_xy, dtype=np.float64)
    length = float(np.hypot(*np.diff(route, axis=0).T).sum()) if route.shape[0] > 1 else 0.0
    s = route_arc_length(route, ego_xy)
    remaining = length - float(s[0]) if s.size else 0.0
    if remaining < MIN_ROUTE_M:
        return 1.0
    return float(np.clip((s[-1] - s[0]) / remaining, 0.0, 1.0))
