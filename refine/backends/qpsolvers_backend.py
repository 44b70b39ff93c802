"""The refinement QP handed to `qpsolvers` (any installed solver, chosen by name).

`to_qpsolvers_problem` is a pure conversion of a `RefineProblem` (l <= Az <= u, P upper
triangle) into qpsolvers' form 0.5 x'Px + q'x s.t. Gx <= h, Ax = b (P symmetric): rows with
l == u become equalities, every finite side of the other rows one row of G (two-sided rows
appear twice, as -a'x <= -l and a'x <= u), rows with both sides infinite (inactive collision
/ boundary rows) are dropped. qpsolvers has no two-sided rows and builds a new solver
workspace on every call (research §3), so it is a cross-check, not the fast path.

`QpsolversRefiner` runs the `Refiner`'s SCP loop and acceptance logic with each QP pass
solved through qpsolvers instead of the persistent OSQP object (refine/backends/__init__.py).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from refine.backends.qp_solve import QpSolve, full_hessian, osqp_settings
from refine.config import RefineConfig
from refine.exceptions import RefineConfigError
from refine.problem import PreparedSample, RefineProblem
from refine.solver import Refiner

__all__ = [
    "QpsolversRefiner",
    "available_qp_solvers",
    "solve_with_qpsolvers",
    "to_qpsolvers_problem",
]


def available_qp_solvers() -> tuple[str, ...]:
    """Names qpsolvers can use in this environment (`qpsolvers.available_solvers`)."""
    return tuple(qpsolvers.available_solvers)


def to_qpsolvers_problem(problem: RefineProblem) -> qpsolvers.Problem:
    """The same QP as a `qpsolvers.Problem` (module docstring for the row mapping).

    Returns P (n, n) symmetric CSC, q (n,), G (r, n) CSC / h (r,) (None when r = 0),
    A (e, n) CSC / b (e,) (None when e = 0); no lb / ub (bounds stay rows).
    """
    a = problem.A.tocsr()
    lo, hi = problem.l, problem.u
    eq = np.isfinite(lo) & np.isfinite(hi) & (lo == hi)
    upper = np.isfinite(hi) & ~eq
    lower = np.isfinite(lo) & ~eq
    g_rows = sp.vstack([a[upper], -a[lower]], format="csc")
    h = np.concatenate([hi[upper], -lo[lower]])
    a_eq = a[eq].tocsc()
    return qpsolvers.Problem(
        full_hessian(problem.P),
        np.asarray(problem.q, dtype=np.float64),
        g_rows if h.size else None,
        h if h.size else None,
        a_eq if eq.any() else None,
        lo[eq] if eq.any() else None,
    )


def _solver_kwargs(solver: str, cfg: RefineConfig, extra: dict[str, Any] | None) -> dict[str, Any]:
    """Backend settings: OSQP gets the config's own settings at eps / 10 (with OSQP's own
    iteration cap: the Refiner's cfg.max_iter is where it hands a pass to cfg.stall_solver,
    and this path has no rescue); others their defaults;
    `extra` (solver keyword arguments, e.g. {"tol_gap_abs": 1e-7} for clarabel) on top."""
    kw: dict[str, Any] = dict(osqp_settings(cfg)) if solver == "osqp" else {}
    kw.pop("verbose", None)
    kw.pop("max_iter", None)  # no stall rescue here: OSQP's own cap (4000), not cfg.max_iter
    if solver == "osqp":  # one solve, no continuation (`solve_to_rows`): start at eps / 10
        kw["eps_abs"], kw["eps_rel"] = 0.1 * cfg.eps_abs, 0.1 * cfg.eps_rel
    kw.update(extra or {})
    return kw


def solve_with_qpsolvers(
    problem: RefineProblem,
    solver: str,
    cfg: RefineConfig,
    initvals: np.ndarray | None = None,
    solver_kwargs: dict[str, Any] | None = None,
) -> QpSolve:
    """Convert and solve `problem` with qpsolvers' `solver` (timed: conversion + solve).

    initvals: (n,) primal warm start (solvers that take one). Never raises for a solver
    failure (found False, status says why); raises RefineConfigError for a solver name that
    is not installed (`available_qp_solvers`).
    """
    if solver not in qpsolvers.available_solvers:
        raise RefineConfigError(
            f"qpsolvers solver {solver!r} is not installed; available: {available_qp_solvers()}"
        )
    t0 = time.perf_counter()
    qp = to_qpsolvers_problem(problem)
    status, z, found, iters = "error", None, False, -1
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(
                qp, solver=solver, initvals=initvals, **_solver_kwargs(solver, cfg, solver_kwargs)
            )
        z, found = sol.x, bool(sol.found)
        info = sol.extras.get("info") if isinstance(sol.extras, dict) else None
        if info is not None and hasattr(info, "status"):  # osqp: keep its status string
            status, iters = str(info.status), int(getattr(info, "iter", -1))
        else:
            status = "solved" if found else "not found"
    except Exception as exc:  # a solver failure is a fallback, never a crash
        status = f"error: {type(exc).__name__}: {exc}"
    dt = time.perf_counter() - t0
    return QpSolve.from_solution(f"qpsolvers-{solver}", problem, z, found, status, iters, dt)


def _status_val(solve: QpSolve) -> int:
    """OSQP's status value semantics for a qpsolvers answer: 1 solved, 2 solved inaccurate
    (osqp's own string), -1 anything else (rejected by the Refiner)."""
    if solve.found:
        return 1
    return 2 if solve.status == "solved inaccurate" else -1


class QpsolversRefiner(Refiner):
    """The `Refiner` (same SCP loop, acceptance checks, fallback and `RefineResult`) with each
    QP pass solved by qpsolvers' `solver` instead of the persistent OSQP workspace.

    solver: a name in `available_qp_solvers()` (RefineConfigError otherwise); solver_kwargs:
    extra keyword arguments for it. Passes after the first are warm-started with the previous
    pass's solution (`initvals`). Statuses: "solved" (osqp: its own status string) when
    qpsolvers reports `found`, else the solver's status or "not found" (a fallback).
    """

    def __init__(
        self,
        cfg: RefineConfig | None = None,
        solver: str = "osqp",
        solver_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(cfg)
        if solver not in qpsolvers.available_solvers:
            raise RefineConfigError(
                f"qpsolvers solver {solver!r} is not installed; available: {available_qp_solvers()}"
            )
        self.solver = solver
        self.solver_kwargs = dict(solver_kwargs or {})
        self._last: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the warm start."""
        super().reset()
        self._last = None

    def _solve(self, prob: RefineProblem, prep: PreparedSample) -> tuple[np.ndarray, str, int, int]:
        """One pass through qpsolvers: (z, status string, OSQP-style status value, iters);
        a cold pass starts from the solver's own default (`prep` is not used)."""
        init = self._last if (self._last is not None and not self._cold) else None
        init = init if init is not None and init.shape == (prob.layout.n,) else None
        res = solve_with_qpsolvers(prob, self.solver, self.cfg, init, self.solver_kwargs)
        self._last = res.z if res.found else None
        return res.z, res.status, _status_val(res), res.iterations
