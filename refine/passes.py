"""One SCP pass's answer: accepted or rejected, and the checks the loop decides by.

A pass is accepted when OSQP says "solved" or "solved inaccurate", its solution is finite
and violates no hard row by more than cfg.accept_tolerance (recomputed from the matrices
after knot 0 is set to the pinned state and the slacks to what the positions need,
`settle_slacks`), and, for "solved inaccurate" only, it overlaps predicted agents at no more
knots than the learned plan does. An accepted pass carries its independent checks
(`refine/checks.py`) and, when its knots meet every kinematic limit, the same check every
10 ms between them (`refine/between_knots.py`): `Pass.feasible` needs both.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from ppad_opt.kinematics import (
    DenseTrajectory,
    KinematicReport,
    check_kinematics,
    dense_from_states,
)
from refine.agents import AgentKnots
from refine.between_knots import sample_between_knots
from refine.checks import violation_report
from refine.config import RefineConfig
from refine.inputs import RefineInput
from refine.layout import SOFT_ROW_SCALE
from refine.problem import RefineProblem
from refine.result import STATUS_SOLVED_INACCURATE, ViolationReport

__all__ = ["Pass", "check_pass", "settle_slacks"]

_FINE_STEP_S = 0.01  # [s] the re-check between the knots samples every 10 ms


@numba.njit(cache=True)
def _maximum(a: float, b: float) -> float:
    """np.maximum of two floats: NaN if either is, b when they are equal (so +0.0 of -0.0
    and 0.0)."""
    return a if a > b or a != a else b


@numba.njit(cache=True)
def _raise_slacks(
    z: np.ndarray, az: np.ndarray, lo: np.ndarray, slack: np.ndarray, row0: int, rows: int,
    scale: float,
) -> None:  # fmt: skip
    """z[slack] += max(0, the largest (lo - az) / scale of its soft rows), in place: slack
    (P, Q) the slack indices; the family's `rows` rows from row0 on, in (P, R, Q) order; z
    (n,); az, lo (m,) [row units]; scale: row units per metre of slack."""
    n_p, n_q = slack.shape
    if n_p * n_q == 0:
        return
    n_r = rows // (n_p * n_q)
    for p in range(n_p):
        for q in range(n_q):
            r = row0 + p * n_r * n_q + q
            short = (lo[r] - az[r]) / scale
            for _ in range(1, n_r):
                r += n_q
                short = _maximum(short, (lo[r] - az[r]) / scale)
            z[slack[p, q]] += _maximum(short, 0.0)


@numba.njit(cache=True)
def _settle(
    indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, z: np.ndarray, lo: np.ndarray,
    hi: np.ndarray, hard: np.ndarray, s_coll: np.ndarray, coll: tuple[int, int],
    s_bnd: np.ndarray, bnd: tuple[int, int], scale: float,
) -> tuple[np.ndarray, float]:  # fmt: skip
    """`settle_slacks` of z (n,) in place, for A (m, n) given by its CSC indptr (n + 1,),
    indices and data (nnz,); lo, hi (m,) its bounds l, u [row units]; hard (m,) bool the hard
    rows; s_coll (S, K-1) / s_bnd (2, K-1) the slack indices, coll / bnd (first row, rows) of
    their soft families; scale: `SOFT_ROW_SCALE`. Returns ((m,) A z before the slacks were
    raised, its largest hard-row violation [row units], inf if one is not finite). A z sums
    each row in CSC order from 0.0, as `ProblemLayout.matvec_A` (np.bincount) does."""
    for slack in (s_coll, s_bnd):
        for p in range(slack.shape[0]):
            for q in range(slack.shape[1]):
                z[slack[p, q]] = _maximum(z[slack[p, q]], 0.0)
    az = np.zeros(lo.shape[0])
    for col in range(indptr.shape[0] - 1):
        for j in range(indptr[col], indptr[col + 1]):
            az[indices[j]] += data[j] * z[col]
    _raise_slacks(z, az, lo, s_coll, coll[0], coll[1], scale)
    _raise_slacks(z, az, lo, s_bnd, bnd[0], bnd[1], scale)
    worst = 0.0
    for r in range(lo.shape[0]):
        if hard[r]:
            v = _maximum(_maximum(lo[r] - az[r], az[r] - hi[r]), 0.0)
            if not math.isfinite(v):
                return az, math.inf
            worst = _maximum(worst, v)
    return az, worst


def _settled(prob: RefineProblem, z: np.ndarray) -> tuple[np.ndarray, float]:
    """`_settle` of z (n,) for `prob`: (A z, the largest hard-row violation [row units])."""
    lay = prob.layout
    coll, bnd = lay.rows["collision"], lay.rows["boundary"]
    return _settle(lay.A_indptr, lay.A_indices, prob.A_data, z, prob.l, prob.u, lay.hard_rows,
                   lay.s_coll, (coll.start, coll.stop - coll.start), lay.s_bnd,
                   (bnd.start, bnd.stop - bnd.start), SOFT_ROW_SCALE)  # fmt: skip


def settle_slacks(prob: RefineProblem, z: np.ndarray) -> np.ndarray:
    """Set the slacks of z (n,) in place to what its positions need: each at least 0 and at
    least its soft rows' shortfall l - A z (the solver meets the rows only to its tolerance,
    and a slack row's multiplier is w_slack_linear, so eps-sized shortfalls would make the
    reported cost look lower than the trajectory's). Then every soft row holds exactly and
    `RefineProblem.objective` is the cost of the trajectory itself. Returns (m,) A z before
    the slacks were raised (the same on every row that holds no slack)."""
    return _settled(prob, z)[0]


@dataclass(frozen=True)
class Pass:
    """One accepted QP pass: the problem, its solution z (n,), the dense trajectory, checks;
    fine: the trajectory every 10 ms with its kinematic check (only when the knots pass)."""

    problem: RefineProblem
    status: str
    z: np.ndarray
    dense: DenseTrajectory
    report: ViolationReport
    fine: tuple[DenseTrajectory, KinematicReport] | None = None
    max_hard_row_violation: float = 0.0  # [row units] of z's hard rows (`check_pass`)

    @property
    def feasible(self) -> bool:
        """Every kinematic limit met at the knots and between them."""
        kin = self.report.kinematics
        return (kin is not None and not kin.any_violation and self.fine is not None
                and not self.fine[1].any_violation)  # fmt: skip

    @property
    def soft_knots(self) -> int:
        """Knots overlapping a predicted agent plus knots crossing a road boundary."""
        return self.report.collision_knots + self.report.boundary_knots

    @functools.cached_property
    def objective(self) -> float:
        """0.5 z'Pz + q'z of the pass's answer (without the cost constant)."""
        return self.problem.objective(self.z)

    @property
    def rank(self) -> tuple[int, int, float]:
        """Passes compare by collision knots, then boundary knots, then cost."""
        return (self.report.collision_knots, self.report.boundary_knots, self.objective)


def check_pass(
    prob: RefineProblem,
    z: np.ndarray,
    status: str,
    status_val: int,
    before: Callable[[], ViolationReport],
    agents: AgentKnots,
    inp: RefineInput,
    cfg: RefineConfig,
) -> tuple[Pass | None, str | None]:
    """(the accepted pass, None) or (None, why it is rejected) for OSQP's answer z (n,) to
    `prob` (module docstring). before: the learned plan's checks, computed on demand."""
    if status_val not in (1, 2):  # osqp.SolverStatus: 1 solved, 2 solved inaccurate
        return None, f"osqp status {status!r}"
    if not np.isfinite(z).all():
        return None, f"osqp status {status!r} with a non-finite solution"
    # knot 0 is the ego state by equality rows, met to the solver's accuracy: make it exact;
    # the slacks are what the trajectory needs (`settle_slacks`)
    z = z.copy()
    lay = prob.layout
    z[lay.initial_cols] = prob.l[lay.rows["initial"]]
    worst = _settled(prob, z)[1]  # `settle_slacks`; the hard rows do not hold the slacks
    if worst > cfg.accept_tolerance:
        return None, (
            f"osqp status {status!r}: a hard row is violated by {worst:.3g} > "
            f"accept_tolerance {cfg.accept_tolerance:g}"
        )
    k = lay.num_knots
    # `layout_for` orders the states (axis, p / v / a, knot): one copy gives (3, K, 2)
    xy, vel, acc = z[: 6 * k].reshape(2, 3, k).transpose(1, 2, 0).copy()
    dense = dense_from_states(xy, vel, acc, cfg.knot_dt_s)
    report = violation_report(dense, agents, inp.boundary_segments, cfg)
    if status == STATUS_SOLVED_INACCURATE and report.collision_knots > (
        plan_knots := before().collision_knots
    ):
        return None, (
            f"osqp status {status!r}: overlaps predicted agents at "
            f"{report.collision_knots} knots, the plan at {plan_knots}"
        )
    fine = None
    if report.kinematics is not None and not report.kinematics.any_violation:
        dt = cfg.knot_dt_s
        sampled = sample_between_knots(xy, vel, acc, dt, _FINE_STEP_S)
        fine = (sampled, check_kinematics(sampled, cfg.limits))
    return Pass(prob, status, z, dense, report, fine, worst), None
