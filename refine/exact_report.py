"""python-fcl checks of a refined (or raw) trajectory against the predicted agent boxes.

The Refiner's own checks (`refine/checks.py`) are a vectorised SAT at the 0.1 s knots; this is
the exact counterpart for reports: `fcl.collide` and `fcl.distance` at every knot and
`fcl.continuousCollide` between knots (`refine/fcl_check.py`), against every considered
(agent, mode) box track (modes above the score threshold). Slow (python loops over pairs), so
it runs after the timed solve, in `ppad refine` and `ppad bench refine`.
"""

from __future__ import annotations

import numpy as np

from refine.agents import AgentKnots
from refine.config import RefineConfig
from refine.fcl_check import BoxTracks, EgoFootprint, check_trajectory
from refine.result import ExactCollisions

__all__ = ["ExactCollisions", "agent_tracks", "exact_collisions"]

_DISTANCE_REACH_M = 5.0  # [m] fcl distances are computed for pairs at most this far apart


def agent_tracks(agents: AgentKnots) -> BoxTracks:
    """One `BoxTracks` row per considered (agent, mode) pair of `agents` (A, M, K)."""
    ai, mi = np.nonzero(agents.considered)
    return BoxTracks(
        center=agents.center[ai, mi],
        yaw=agents.yaw[ai, mi],
        length=2.0 * agents.half_lw[ai, 0],
        width=2.0 * agents.half_lw[ai, 1],
        valid=agents.valid[ai, mi],
    )


def exact_collisions(
    xy: np.ndarray, heading: np.ndarray, agents: AgentKnots, cfg: RefineConfig
) -> ExactCollisions | None:
    """fcl checks of xy (K, 2) [m] with footprint headings (K,) [rad]; None if not finite.

    Knot 0 (the current pose, which refinement cannot change) is excluded, as in the SAT checks.
    """
    if not (np.isfinite(xy).all() and np.isfinite(heading).all()):
        return None
    tracks = agent_tracks(agents)
    tracks = BoxTracks(tracks.center, tracks.yaw, tracks.length, tracks.width,
                       tracks.valid & (np.arange(xy.shape[0]) > 0))  # fmt: skip
    fp = EgoFootprint(cfg.ego_length_m, cfg.ego_width_m, cfg.ego_center_ahead_m)
    rep = check_trajectory(xy, tracks, fp, heading, cfg.knot_dt_s, reach_m=_DISTANCE_REACH_M)
    return ExactCollisions(
        hit_knots=int(rep.hit.any(0).sum()),
        swept_intervals=int(rep.swept_hit.any(0).sum()),
        min_distance_m=rep.min_distance_m,
        first_contact_s=rep.first_contact_s,
    )
