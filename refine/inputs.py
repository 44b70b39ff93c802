"""`RefineInput`: one sample's learned plan, ego state, agent forecasts and road boundaries.

All positions in the planning frame (LiDAR_TOP at t0: x right, y forward) [m], headings [rad]
CCW from +x, times [s]. The split between errors and fallbacks:

- construction raises `RefineInputError` for malformed *shapes* or dtypes (the message names
  the field and the shape it got);
- non-finite *values* are accepted: a NaN/inf plan or ego state makes `Refiner.refine` return a
  fallback result (status ``invalid_input``); NaN agent centres/yaws mark forecast steps that
  do not exist (their rows stay inactive); NaN scores count as 0; NaN boundary points split
  nothing and are skipped (segments touching them are ignored).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from refine.boundary_rows import Segments, boundary_segments
from refine.exceptions import RefineInputError

__all__ = ["RefineInput"]


def _as_float(name: str, value: object, shape: tuple[int | None, ...]) -> np.ndarray:
    """Read-only float64 copy of `value`, checked against `shape` (None = any size)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise RefineInputError(f"RefineInput.{name}: not a numeric array ({exc})") from exc
    ok = arr.ndim == len(shape) and all(
        w is None or w == g for w, g in zip(shape, arr.shape, strict=False)
    )
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise RefineInputError(f"RefineInput.{name}: expected shape {want}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class RefineInput:
    """One refinement problem's data (module docstring for frames, units and NaN handling).

    plan_xy: (T, 2) [m] learned waypoints at t = 0.5, 1.0, ..., T * 0.5 s (T = 6).
    ego_velocity_mps: (2,) [m/s] current ego velocity (planning frame; EgoState.velocity_mps).
    ego_accel_mps2: (2,) [m/s^2] current ego acceleration, or None (then 0 is used and the
        first jerk row is softened anyway).
    agent_xy: (A, M, T, 2) [m] predicted centres of A agents in M modes at the T plan steps
        (A = 0 by default: no agents; an empty set may have any M and T).
    agent_yaw_rad: (A, M, T) [rad] predicted headings (of the length axis).
    agent_size_lw_m: (A, 2) [m] box length, width.
    agent_scores: (A, M) [-] mode scores (probabilities; modes below the config's threshold
        are ignored).
    agent_current_xy: (A, 2) [m] centres at t = 0, or None (then extrapolated back linearly
        from the first two forecast steps).
    agent_current_yaw_rad: (A,) [rad] headings at t = 0, or None (then the first step's).
    boundaries_xy: (B, P >= 2, 2) [m] road-boundary polylines (B = 0 by default).
    sample_token: free-form id carried into logs.
    """

    plan_xy: np.ndarray
    ego_velocity_mps: np.ndarray
    ego_accel_mps2: np.ndarray | None = None
    agent_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 0, 2)))
    agent_yaw_rad: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 0)))
    agent_size_lw_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    agent_scores: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    agent_current_xy: np.ndarray | None = None
    agent_current_yaw_rad: np.ndarray | None = None
    boundaries_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    sample_token: str = ""

    def __post_init__(self) -> None:
        put = object.__setattr__
        plan = _as_float("plan_xy", self.plan_xy, (None, 2))
        if plan.shape[0] < 1:
            raise RefineInputError("RefineInput.plan_xy: expected at least one waypoint, got 0")
        t = plan.shape[0]
        put(self, "plan_xy", plan)
        put(self, "ego_velocity_mps", _as_float("ego_velocity_mps", self.ego_velocity_mps, (2,)))
        if self.ego_accel_mps2 is not None:
            put(self, "ego_accel_mps2", _as_float("ego_accel_mps2", self.ego_accel_mps2, (2,)))
        xy = _as_float("agent_xy", self.agent_xy, (None, None, None, 2))
        a, m = xy.shape[:2]
        if a == 0:  # an empty agent set may come with any mode/step count
            m = max(m, 1)
            xy = _as_float("agent_xy", np.zeros((0, m, t, 2)), (0, m, t, 2))
            yaw = _as_float("agent_yaw_rad", self.agent_yaw_rad, (0, None, None))
            yaw = _as_float("agent_yaw_rad", np.zeros((0, m, t)), (0, m, t))
            scores = _as_float("agent_scores", self.agent_scores, (0, None))
            scores = _as_float("agent_scores", np.zeros((0, m)), (0, m))
        else:
            xy = _as_float("agent_xy", xy, (a, m, t, 2))
            yaw = _as_float("agent_yaw_rad", self.agent_yaw_rad, (a, m, t))
            scores = _as_float("agent_scores", self.agent_scores, (a, m))
        put(self, "agent_xy", xy)
        put(self, "agent_yaw_rad", yaw)
        put(self, "agent_scores", scores)
        put(self, "agent_size_lw_m", _as_float("agent_size_lw_m", self.agent_size_lw_m, (a, 2)))
        if self.agent_current_xy is not None:
            cur = _as_float("agent_current_xy", self.agent_current_xy, (a, 2))
            put(self, "agent_current_xy", cur)
        if self.agent_current_yaw_rad is not None:
            cur = _as_float("agent_current_yaw_rad", self.agent_current_yaw_rad, (a,))
            put(self, "agent_current_yaw_rad", cur)
        bnd = _as_float("boundaries_xy", self.boundaries_xy, (None, None, 2))
        if bnd.shape[0] > 0 and bnd.shape[1] < 2:
            raise RefineInputError(
                f"RefineInput.boundaries_xy: polylines need >= 2 points, got {bnd.shape}"
            )
        put(self, "boundaries_xy", bnd)
        if not isinstance(self.sample_token, str):
            raise RefineInputError(
                f"RefineInput.sample_token: expected str, got {type(self.sample_token).__name__}"
            )

    @property
    def num_agents(self) -> int:
        """A: agents in the forecasts (0 when none)."""
        return int(self.agent_xy.shape[0])

    @property
    def num_modes(self) -> int:
        """M: forecast modes per agent."""
        return int(self.agent_xy.shape[1])

    @functools.cached_property
    def boundary_segments(self) -> Segments:
        """The finite, non-degenerate segments of boundaries_xy: start (G, 2), end (G, 2),
        polyline index (G,) [m] (computed once; every SCP pass and check reuses them)."""
        return boundary_segments(self.boundaries_xy)

    def is_finite(self) -> bool:
        """Whether the plan and the ego state are finite (else the refiner falls back)."""
        ok = bool(np.isfinite(self.plan_xy).all() and np.isfinite(self.ego_velocity_mps).all())
        if self.ego_accel_mps2 is not None:
            ok = ok and bool(np.isfinite(self.ego_accel_mps2).all())
        return ok
