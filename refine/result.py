"""`RefineResult` (what `Refiner.refine` returns) and `ViolationReport` (before/after checks).

Planning frame (LiDAR_TOP at t0: x right, y forward) [m]; K knots every 0.1 s from t = 0
(K = 31), T waypoints every 0.5 s from t = 0.5 s (T = 6). The status names and what each
means: `ppad_opt/refine_status.py` (re-exported here).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ppad_opt.kinematics import KinematicReport
from ppad_opt.refine_status import (
    ACCEPTED_STATUSES,
    STATUS_COLLISION_NOT_AVOIDED,
    STATUS_COLLISION_UNAVOIDABLE,
    STATUS_INVALID_INPUT,
    STATUS_SOLVED,
    STATUS_SOLVED_INACCURATE,
)

if TYPE_CHECKING:
    from refine.problem import RefineProblem

__all__ = [
    "ACCEPTED_STATUSES",
    "STATUS_COLLISION_NOT_AVOIDED",
    "STATUS_COLLISION_UNAVOIDABLE",
    "STATUS_INVALID_INPUT",
    "STATUS_SOLVED",
    "STATUS_SOLVED_INACCURATE",
    "ExactCollisions",
    "LazyReport",
    "RefineResult",
    "ViolationReport",
    "accepted_status",
]


@dataclass(frozen=True)
class ExactCollisions:
    """fcl summary of one trajectory (K knots) vs the considered agent boxes.

    hit_knots: knots (of 1..K-1) in contact with some box; swept_intervals: intervals k -> k+1
    (of the K-1) with a contact during the motion (continuous collision); min_distance_m: [m]
    the smallest footprint-box distance over knots 1..K-1 (0 = contact; inf: nothing within
    reach); first_contact_s: [s] first contact time, NaN when collision free.
    """

    hit_knots: int
    swept_intervals: int
    min_distance_m: float
    first_contact_s: float

    @property
    def collides(self) -> bool:
        return self.hit_knots > 0 or self.swept_intervals > 0


@dataclass(frozen=True)
class ViolationReport:
    """What a trajectory (at the K knots) violates.

    kinematics: `ppad_opt.kinematics.check_kinematics` of the trajectory against the config's
        limits (the learned plan: densified with `ppad_opt.kinematics.densify`; the refined one:
        from the QP states); None when the trajectory is not finite.
    collision_knots: knots (of 1..K-1) where the ego footprint overlaps a considered predicted
        agent box (modes above the score threshold; SAT, touching is not overlapping).
    max_penetration_m: [m] the largest SAT overlap depth there (0 when none).
    boundary_knots: knots where the ego footprint crosses a road-boundary polyline.
    exact: the python-fcl checks of the same trajectory (discrete and continuous between
        knots, `refine/exact_report.py`) when cfg.fcl_report, else None.
    colliding_pairs: (A, M) bool the (agent, mode) pairs overlapped at some knot (None when
        not computed).
    """

    kinematics: KinematicReport | None
    collision_knots: int
    max_penetration_m: float
    boundary_knots: int
    exact: ExactCollisions | None = None
    colliding_pairs: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def collides(self) -> bool:
        """Whether any knot overlaps a predicted agent box."""
        return self.collision_knots > 0

    @property
    def any_violation(self) -> bool:
        """Any kinematic excess, collision or boundary crossing (non-finite counts)."""
        kin = True if self.kinematics is None else self.kinematics.any_violation
        return kin or self.collision_knots > 0 or self.boundary_knots > 0


def accepted_status(status: str, after: ViolationReport, unavoidable: bool = False) -> str:
    """The status of an accepted answer: the solver's `status`, or, when its knots still
    overlap a considered predicted agent box (`after.collision_knots`),
    `STATUS_COLLISION_UNAVOIDABLE` if no escape of the ego is collision free (`unavoidable`,
    `refine/unavoidable.py`), else `STATUS_COLLISION_NOT_AVOIDED`: no accepted
    collision reads as a clean "solved"."""
    if not after.collides:
        return status
    return STATUS_COLLISION_UNAVOIDABLE if unavoidable else STATUS_COLLISION_NOT_AVOIDED


class LazyReport:
    """A `ViolationReport` computed on first use: the learned plan's checks are a diagnostic
    of the input, so `Refiner.refine` does not spend its time on them unless a pass needs
    them (a "solved inaccurate" post-check) or a caller reads `violations_before`. Pickles as
    the computed report."""

    def __init__(self, compute: Callable[[], ViolationReport]) -> None:
        self._compute: Callable[[], ViolationReport] | None = compute
        self._value: ViolationReport | None = None

    def get(self) -> ViolationReport:
        """The report (computed once)."""
        if self._value is None:
            assert self._compute is not None
            self._value, self._compute = self._compute(), None
        return self._value

    def __reduce__(self) -> tuple[Callable[[ViolationReport], ViolationReport], tuple[Any]]:
        return _identity, (self.get(),)


def _identity(report: ViolationReport) -> ViolationReport:
    return report


@dataclass(frozen=True)
class RefineResult:
    """The outcome of refining one plan.

    t_s: (K,) [s] knot times 0, 0.1, ..., 3.0.
    xy: (K, 2) [m] refined trajectory at the knots (xy[0] = (0, 0)); on fallback the learned
        plan densified (`ppad_opt.kinematics.densify`), NaN where that is impossible.
    velocity_mps: (K, 2) [m/s]; accel_mps2: (K, 2) [m/s^2] at the knots (same rule).
    plan_xy: (T, 2) [m] the 0.5 s resampling (xy at k = 5, 10, ..., 30); on fallback the input
        plan unchanged.
    found: True iff the QP answer was accepted (status "solved", "solved inaccurate" that
        passed the post-check, "collision not avoided" or "collision unavoidable"); False =
        fallback to the input plan.
    status: accepted: the accepted pass's status ("solved", "solved inaccurate"; the nlp
        backend: ipopt's), or `STATUS_COLLISION_NOT_AVOIDED` when the answer still overlaps a
        predicted agent at some knot (`accepted_status`); fallback: OSQP's status of the last
        pass (`osqp` `info.status`, e.g. "primal infeasible", or "solved" when the kinematic
        re-check failed), or `STATUS_INVALID_INPUT`.
    fallback_reason: why the input plan was returned (None when found).
    scp_passes: QP solves done; iterations: OSQP iterations summed over them;
    pass_statuses: OSQP's status of each pass (the last one may be a rejected re-linearisation
        while an earlier pass was accepted: `status` comes from the accepted pass).
    build_time_s / solve_time_s: [s] perf_counter time building matrices / in OSQP (update +
        solve) summed over passes.
    objective: the accepted QP's full cost 0.5 z'Pz + q'z + const (>= 0; NaN on fallback).
    slack_used: [m] the largest collision/boundary slack of the accepted solution (0 = every
        soft row held).
    max_hard_row_violation: [row units] the largest violation of the accepted QP's hard rows by
        its solution, computed from the matrices (NaN when nothing was solved).
    before_report: the input plan's checks (`violations_before`), possibly deferred
        (`LazyReport`); violations_after: the returned trajectory's checks.
    fcl_time_s: [s] the python-fcl checks (cfg.fcl_report; not in `total_time_s`).
    problem: the `RefineProblem` of the accepted pass (on fallback: of the last pass built;
        None when nothing was built), for benches: `objective` belongs to it.
    rescued_passes: passes OSQP stalled on that cfg.stall_solver solved
        (`osqp_workspace.rescue`; counted in `scp_passes`, not in `iterations`).
    """

    t_s: np.ndarray
    xy: np.ndarray
    velocity_mps: np.ndarray
    accel_mps2: np.ndarray
    plan_xy: np.ndarray
    found: bool
    status: str
    fallback_reason: str | None
    scp_passes: int
    iterations: int
    build_time_s: float
    solve_time_s: float
    objective: float
    slack_used: float
    max_hard_row_violation: float
    before_report: ViolationReport | LazyReport = field(repr=False, compare=False)
    violations_after: ViolationReport
    pass_statuses: tuple[str, ...] = ()
    problem: RefineProblem | None = field(default=None, repr=False, compare=False)
    fcl_time_s: float = 0.0
    rescued_passes: int = 0

    def __post_init__(self) -> None:
        k = self.t_s.shape[0]
        for name in ("xy", "velocity_mps", "accel_mps2"):
            if getattr(self, name).shape != (k, 2):
                raise ValueError(
                    f"RefineResult.{name}: expected ({k}, 2), got {getattr(self, name).shape}"
                )
        if self.plan_xy.ndim != 2 or self.plan_xy.shape[1] != 2:
            raise ValueError(f"RefineResult.plan_xy: expected (T, 2), got {self.plan_xy.shape}")
        if self.found != (self.fallback_reason is None):
            raise ValueError("RefineResult: fallback_reason must be None exactly when found")

    @property
    def violations_before(self) -> ViolationReport:
        """The input plan's checks (computed on first use when deferred)."""
        b = self.before_report
        return b.get() if isinstance(b, LazyReport) else b

    @property
    def total_time_s(self) -> float:
        """[s] build + solve time."""
        return self.build_time_s + self.solve_time_s
