"""What every QP backend returns for one `RefineProblem`, and the bare OSQP baseline.

A `RefineProblem` is 0.5 z'Pz + q'z s.t. l <= Az <= u with P upper-triangular CSC (OSQP's
convention, `refine/problem.py`). Backends that need the symmetric Hessian take
`full_hessian(P)`. Objectives here never include `RefineProblem.cost_constant`.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from refine.config import RefineConfig
from refine.osqp_workspace import osqp_settings, solve_to_rows
from refine.problem import RefineProblem

__all__ = ["QpSolve", "bare_osqp_solve", "full_hessian", "osqp_settings"]


@dataclass(frozen=True)
class QpSolve:
    """One QP solve by one backend.

    z: (n,) primal solution (NaN when the solver returned none); found: the backend's own
    success flag (OSQP: status "solved"; qpsolvers: `Solution.found`; ipopt: "Solve_Succeeded");
    status: the backend's status string; objective: 0.5 z'Pz + q'z (NaN without z);
    iterations: solver iterations (-1 when unknown); solve_time_s: [s] perf_counter wall time of
    the call (setup + solve; the conversion into the backend's format included);
    max_hard_row_violation: [row units] of z on the problem's hard rows (inf without z).
    """

    solver: str
    z: np.ndarray
    found: bool
    status: str
    objective: float
    iterations: int
    solve_time_s: float
    max_hard_row_violation: float

    @staticmethod
    def from_solution(
        solver: str,
        problem: RefineProblem,
        z: np.ndarray | None,
        found: bool,
        status: str,
        iterations: int,
        solve_time_s: float,
    ) -> QpSolve:
        """Fill objective and hard-row violation from `problem` (NaN / inf when z is None)."""
        n = problem.layout.n
        ok = z is not None and np.shape(z) == (n,) and bool(np.isfinite(z).all())
        zz = np.asarray(z, dtype=np.float64) if ok else np.full(n, np.nan)
        return QpSolve(
            solver=solver,
            z=zz,
            found=bool(found and ok),
            status=status,
            objective=problem.objective(zz) if ok else float("nan"),
            iterations=int(iterations),
            solve_time_s=float(solve_time_s),
            max_hard_row_violation=problem.max_hard_row_violation(zz) if ok else float("inf"),
        )


def full_hessian(p_upper: sp.spmatrix) -> sp.csc_matrix:
    """(n, n) symmetric CSC P from its upper triangle (P + P' - diag P)."""
    u = sp.triu(p_upper, format="csc")
    return (u + u.T - sp.diags(u.diagonal())).tocsc()


def bare_osqp_solve(
    problem: RefineProblem, cfg: RefineConfig, warm_x: np.ndarray | None = None
) -> QpSolve:
    """A fresh `osqp.OSQP` set up with the problem's final matrices and solved once, by the
    Refiner's own rule (`solve_to_rows`: once more at eps / 10 if a hard row is missed): the
    bench's "bare osqp" baseline, without problem building, SCP, checks or the stall rescue
    (so with OSQP's own iteration cap, not cfg.max_iter). warm_x: (n,)
    optional primal warm start. Timed from setup to the end of solve."""
    t0 = time.perf_counter()
    s = osqp.OSQP()
    settings = osqp_settings(cfg)
    del settings["max_iter"]  # OSQP alone, no stall rescue: its own cap (4000)
    s.setup(problem.P, problem.q, problem.A, problem.l, problem.u, **settings)
    if warm_x is not None:
        s.warm_start(x=warm_x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, iters = solve_to_rows(s, problem, cfg)
    dt = time.perf_counter() - t0
    found = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
    return QpSolve.from_solution("osqp", problem, res.x, found, str(res.info.status), iters, dt)
