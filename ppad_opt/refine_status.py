"""The refiner's statuses: what a plans file's `refine_status` may hold, and what each means.

Accepted (the refined plan is the refiner's answer and meets every kinematic limit of its
re-check; `refined_knots` are written):
- "solved", "solved inaccurate": OSQP's status strings ("solved inaccurate" only after the
  post-check, `refine/solver.py`);
- "collision not avoided": the accepted answer still overlaps a considered predicted agent box
  at some knot (SAT at the 0.1 s knots, the refiner's own check), so the collision slack was
  used; the plan is kinematically feasible and as far from the agents as the limits allow,
  but it is not collision free although some plan could have been (a slot left out, a
  linearisation that did not find the way round);
- "collision unavoidable": the same, but no escape of the ego is collision free
  (`refine/unavoidable.py`: braking as hard as its limits allow, holding its speed and
  accelerating each run into a forecast box; e.g. a box on the ego at t = 0);
- "Solve_Succeeded", "Solved_To_Acceptable_Level", "Feasible_Point_Found": ipopt's success
  statuses (`backend: nlp`).

Fallback (the refined plan is the raw plan): "fallback: <reason>", the reason saying why
(an OSQP / ipopt status, the kinematic re-check, a non-finite input). `refine/result.py`
re-exports the names; they live in the core so that validating a plans file needs no solver.
"""

from __future__ import annotations

__all__ = [
    "ACCEPTED_STATUSES",
    "FALLBACK_PREFIX",
    "IPOPT_SUCCESS_STATUSES",
    "STATUS_COLLISION_NOT_AVOIDED",
    "STATUS_COLLISION_UNAVOIDABLE",
    "STATUS_INVALID_INPUT",
    "STATUS_SOLVED",
    "STATUS_SOLVED_INACCURATE",
    "status_problem",
]

STATUS_SOLVED = "solved"  # OSQP's status string for status_val 1
STATUS_SOLVED_INACCURATE = "solved inaccurate"  # OSQP's status_val 2
STATUS_COLLISION_NOT_AVOIDED = "collision not avoided"  # ours: accepted, still overlapping
STATUS_COLLISION_UNAVOIDABLE = "collision unavoidable"  # ours: accepted, no plan can escape
STATUS_INVALID_INPUT = "invalid_input"  # ours: non-finite plan / ego state, nothing was solved
IPOPT_SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Feasible_Point_Found")
ACCEPTED_STATUSES: tuple[str, ...] = (
    STATUS_SOLVED,
    STATUS_SOLVED_INACCURATE,
    STATUS_COLLISION_NOT_AVOIDED,
    STATUS_COLLISION_UNAVOIDABLE,
    *IPOPT_SUCCESS_STATUSES,
)
FALLBACK_PREFIX = "fallback: "


def status_problem(status: object) -> str | None:
    """Why `status` is not a refiner status a plans file may hold (None when it is one)."""
    if not isinstance(status, str):
        return f"expected a string, got {type(status).__name__} {status!r}"
    if status in ACCEPTED_STATUSES:
        return None
    if status.startswith(FALLBACK_PREFIX) and status[len(FALLBACK_PREFIX) :].strip():
        return None
    known = " | ".join(repr(s) for s in ACCEPTED_STATUSES)
    return f"{status!r} is not a refiner status (expected {known} or '{FALLBACK_PREFIX}<reason>')"
