"""The exact reference of the refinement QP: the same cost and rows solved by ipopt (casadi).

`IpoptQpReference().solve(problem)` minimises 0.5 z'Pz + q'z s.t. l <= Az <= u for the
matrices of a `RefineProblem` with ipopt (interior point, MUMPS) to a tight tolerance
(`tol` 1e-10 by default) and without bound relaxation (`bound_relax_factor` 0: ipopt's
default 1e-8 lets the slack signs go slightly negative, so its cost dropped below the true
optimum, by 1.2e-5 on a zero-cost plan). The NLP is built once per sparsity pattern
(`ProblemLayout.pattern_key`) with the P / A data, q, l, u as parameters, so later samples
only pay for the solve. Used by the bench to measure the objective gap of the OSQP answer and
as a third timing column; research §4.2 found ipopt/qpOASES/qrqp agreeing to 1e-5 m where
OSQP did not.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from refine.backends.qp_solve import QpSolve
from refine.problem import RefineProblem

__all__ = ["CASADI_INF", "IpoptQpReference"]

CASADI_INF = 1e20  # casadi/ipopt's "no bound"


def _sparsity(indptr: np.ndarray, indices: np.ndarray, shape: tuple[int, int]) -> ca.Sparsity:
    return ca.Sparsity(shape[0], shape[1], indptr.tolist(), indices.tolist())


class IpoptQpReference:
    """ipopt on the exact QP of a `RefineProblem` (module docstring).

    tol: ipopt's `tol` (scaled NLP error) [-]; max_iter: its iteration cap; options: more
    ipopt options (names without the "ipopt." prefix).
    """

    def __init__(
        self, tol: float = 1e-10, max_iter: int = 500, options: dict[str, Any] | None = None
    ) -> None:
        self.tol = tol
        self.max_iter = max_iter
        self.options = dict(options or {})
        self._solvers: dict[tuple[int, int, int], ca.Function] = {}

    def _solver(self, problem: RefineProblem) -> ca.Function:
        key = problem.layout.pattern_key
        if key in self._solvers:
            return self._solvers[key]
        lay = problem.layout
        n = lay.n
        x = ca.SX.sym("z", n)
        p_data = ca.SX.sym("P", int(lay.P_indices.shape[0]))
        a_data = ca.SX.sym("A", int(lay.A_indices.shape[0]))
        q = ca.SX.sym("q", n)
        pu = ca.SX(_sparsity(lay.P_indptr, lay.P_indices, (n, n)), p_data)  # upper triangle
        am = ca.SX(_sparsity(lay.A_indptr, lay.A_indices, (lay.m, n)), a_data)
        # 0.5 z'(U + U' - D)z = z'Uz - 0.5 z'Dz
        f = ca.dot(x, ca.mtimes(pu, x)) - 0.5 * ca.dot(ca.diag(pu), x * x) + ca.dot(q, x)
        g = ca.densify(ca.mtimes(am, x))
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": self.tol,
            "ipopt.max_iter": self.max_iter,
            "ipopt.hessian_constant": "yes",
            "ipopt.jac_c_constant": "yes",
            "ipopt.jac_d_constant": "yes",
            # ipopt relaxes every inequality by 1e-8 by default, so its "optimum" sits below
            # the true one by the linear slack weights times 1e-8 (-1.2e-5 on a zero-cost plan)
            "ipopt.bound_relax_factor": 0.0,
        }
        opts.update({f"ipopt.{k}": v for k, v in self.options.items()})
        nlp = {"x": x, "p": ca.vertcat(p_data, a_data, q), "f": f, "g": g}
        solver = ca.nlpsol("refine_qp_ipopt", "ipopt", nlp, opts)
        self._solvers[key] = solver
        return solver

    def solve(self, problem: RefineProblem, x0: np.ndarray | None = None) -> QpSolve:
        """Solve `problem` exactly; x0: (n,) initial guess (default 0). Timed: the solve
        call only (the NLP of a new sparsity pattern is built, untimed, on first use)."""
        solver = self._solver(problem)
        params = np.concatenate([problem.P_data, problem.A_data, problem.q])
        lbg = np.where(np.isfinite(problem.l), problem.l, -CASADI_INF)
        ubg = np.where(np.isfinite(problem.u), problem.u, CASADI_INF)
        guess = np.zeros(problem.layout.n) if x0 is None else np.asarray(x0, dtype=np.float64)
        t0 = time.perf_counter()
        try:
            out = solver(x0=guess, p=params, lbg=lbg, ubg=ubg)
            z: np.ndarray | None = np.asarray(out["x"], dtype=np.float64).reshape(-1)
        except RuntimeError:
            z = None
        dt = time.perf_counter() - t0
        stats = solver.stats()
        status = str(stats.get("return_status", "error"))
        found = bool(stats.get("success", False))
        return QpSolve.from_solution(
            "ipopt", problem, z, found, status, int(stats.get("iter_count", -1)), dt
        )
