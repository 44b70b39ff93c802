"""Whether a collision with the predicted agents is one no plan can avoid
(`STATUS_COLLISION_UNAVOIDABLE`).

An accepted answer that still overlaps a forecast box is "collision unavoidable" when each of
the ego's longitudinal escapes along its current heading also overlaps a considered box at
some knot 0..K-1: braking as hard as the limits allow, holding its speed and accelerating as
hard as they allow (jerk-limited from the pinned a_0, speed kept in [0, max_speed]). That
covers a box on the ego at t = 0 (every escape starts there), one closing faster than the
ego can brake (an oncoming car in the ego's lane reaches it wherever it stops) and a queue
(braking is hit from behind, accelerating runs into the car ahead). When some escape is
clear, the answer's overlap is the refiner's failure ("collision not avoided"), e.g. a pair
left out of the collision slots. The escapes do not steer: a swerve that clears everything
is not looked for. Planning frame [m]; knots every knot_dt_s; the unscaled limits (what the
car can do, not the rows' margins).
"""

from __future__ import annotations

import numpy as np

from refine.agents import AgentKnots
from refine.checks import agent_overlap, footprint_centres
from refine.config import RefineConfig
from refine.inputs import RefineInput
from refine.reference import held_heading, initial_accel

__all__ = ["escape_trajectories", "no_escape"]

_FINE_STEPS = 10  # integration steps per knot interval


def escape_trajectories(inp: RefineInput, cfg: RefineConfig) -> tuple[np.ndarray, float]:
    """(3, K, 2) [m] positions of the brake / hold / accelerate escapes at the knots and their
    heading [rad] (the ego's velocity direction, +y at rest)."""
    lim = cfg.limits
    v0 = inp.ego_velocity_mps
    heading = float(held_heading(v0[None], np.array([np.pi / 2]))[0])
    t_hat = np.array([np.cos(heading), np.sin(heading)])
    a0 = float(initial_accel(inp, cfg) @ t_hat)
    dt = cfg.knot_dt_s / _FINE_STEPS
    steps = (cfg.num_knots - 1) * _FINE_STEPS
    out = np.zeros((3, cfg.num_knots, 2))
    for i, target in enumerate((-lim.max_decel_mps2, 0.0, lim.max_accel_mps2)):
        s, v, a = 0.0, float(np.hypot(v0[0], v0[1])), a0
        for step in range(1, steps + 1):
            a += float(np.clip(target - a, -lim.max_jerk_mps3 * dt, lim.max_jerk_mps3 * dt))
            v_next = min(max(v + a * dt, 0.0), lim.max_speed_mps)
            s += 0.5 * (v + v_next) * dt
            v = v_next
            if step % _FINE_STEPS == 0:
                out[i, step // _FINE_STEPS] = s * t_hat
    return out, heading


def no_escape(inp: RefineInput, agents: AgentKnots, cfg: RefineConfig) -> bool:
    """Whether every escape (module docstring) overlaps a considered, valid agent box."""
    xy, heading = escape_trajectories(inp, cfg)
    headings = np.full(cfg.num_knots, heading)
    for path in xy:
        centre = footprint_centres(path, headings, cfg)
        knots, _, _ = agent_overlap(centre, headings, agents, cfg, first_knot=0)
        if knots == 0:
            return False
    return True
