"""The persistent OSQP workspace of the `Refiner` and the solve rule every OSQP call follows.

One `osqp.OSQP` is set up per sparsity pattern (which depends on the config only) and then
only updated (q, l, u, Px, Ax): no new workspace per sample. SCP passes warm-start from the
previous pass; each sample starts from the smoothed plan (`refine/smoothing.py`, dual 0)
with the initial rho, so its result does not depend on the samples solved before it. The
rho reset refactorises the KKT matrix, so it is done only when adaptive rho moved rho
(`osqp` `info.rho_updates`); rho updates come every cfg.osqp_adaptive_rho_interval
iterations (OSQP's default times them by a share of the setup time, which would make an
answer depend on the clock).

OSQP is capped at cfg.max_iter iterations per solve; a pass it leaves unsolved (not
"solved", or a hard row missed) goes to cfg.stall_solver (`rescue`: piqp, an interior-point
method, by default), and the next pass warm-starts from that answer; a pass stopped by
cfg.time_limit_s is not (a wall-clock budget is not extended).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import osqp

from refine.config import RefineConfig
from refine.exceptions import RefineConfigError
from refine.problem import PreparedSample, RefineProblem

__all__ = [
    "OsqpWorkspace",
    "check_stall_solver",
    "load_sample",
    "osqp_settings",
    "rescue",
    "solve_to_rows",
]

_NO_TIME_LIMIT_S = 1e10  # OSQP's default: effectively off
_RHO0 = 0.1  # OSQP's default initial ADMM step; reset per sample (adaptive rho moves it)


def osqp_settings(cfg: RefineConfig) -> dict[str, object]:
    """The `osqp.OSQP.setup` settings of a config (names of osqp >= 1.0)."""
    return {
        "verbose": False,
        "rho": _RHO0,
        "eps_abs": cfg.eps_abs,
        "eps_rel": cfg.eps_rel,
        "polishing": cfg.polishing,
        "alpha": cfg.osqp_alpha,
        "adaptive_rho_interval": cfg.osqp_adaptive_rho_interval,
        "adaptive_rho_tolerance": cfg.osqp_adaptive_rho_tolerance,
        "max_iter": cfg.max_iter,
        "time_limit": cfg.time_limit_s if cfg.time_limit_s > 0 else _NO_TIME_LIMIT_S,
        "warm_starting": True,
    }


def solve_to_rows(solver: osqp.OSQP, prob: RefineProblem, cfg: RefineConfig) -> tuple[Any, int]:
    """`solver.solve()`, continued from where it stopped with eps / 10 (then, if still
    needed, eps / 100) while OSQP's (relative) tolerances are met but a hard row is still
    violated by more than cfg.accept_tolerance. An answer whose hard rows hold is kept as it
    is, polished or not: its cost is within eps of the optimum and the checks that follow
    look at the rows, not at OSQP's residuals. Returns (OSQP's result, iterations of all
    solves)."""
    res = solver.solve(raise_error=False)
    iters = int(res.info.iter)
    tightened = False
    for factor in (0.1, 0.01):
        x = np.asarray(res.x, dtype=np.float64)
        if res.info.status_val not in (1, 2) or not np.isfinite(x).all():
            break
        if prob.max_hard_row_violation(x) <= cfg.accept_tolerance:
            break
        solver.update_settings(eps_abs=factor * cfg.eps_abs, eps_rel=factor * cfg.eps_rel)
        tightened = True
        res = solver.solve(raise_error=False)
        iters += int(res.info.iter)
    if tightened:
        solver.update_settings(eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel)
    return res, iters


class OsqpWorkspace:
    """One persistent `osqp.OSQP` (module docstring). Not thread-safe."""

    def __init__(self, cfg: RefineConfig) -> None:
        self.cfg = cfg
        self.solver: osqp.OSQP | None = None
        self._pattern: tuple[int, int, int] | None = None
        self.rho_moved = False  # adaptive rho changed rho since the last reset
        self.rescues = 0  # passes of the current sample solved by cfg.stall_solver

    def reset(self) -> None:
        """Forget the workspace (the next solve sets it up afresh)."""
        self.solver, self._pattern, self.rho_moved = None, None, False

    def start_sample(self) -> None:
        """Back to the initial rho (only when adaptive rho moved it); no rescues yet."""
        if self.solver is not None and self.rho_moved:
            self.solver.update_settings(rho=_RHO0)
        self.rho_moved = False
        self.rescues = 0

    def solve(
        self, prob: RefineProblem, prep: PreparedSample, cold: bool
    ) -> tuple[np.ndarray, str, int, int]:
        """Solve `prob` (`solve_to_rows`): (z, status string, status value, iterations). cold:
        a new sample or a restart: its cost is loaded and the solve starts from the smoothed
        plan (`reference_start`); otherwise only the rows change and it warm-starts."""
        if self.solver is None or self._pattern != prob.layout.pattern_key:
            self.solver = osqp.OSQP()
            self.solver.setup(prob.P, prob.q, prob.A, prob.l, prob.u, **osqp_settings(self.cfg))
            self._pattern = prob.layout.pattern_key
            cold = True
        if cold:  # a new sample: its cost (P, q) is new; SCP passes keep it
            load_sample(self.solver, prob)
            self.solver.warm_start(x=reference_start(prep), y=np.zeros(prob.layout.m))
        else:
            self.solver.update(l=prob.l, u=prob.u, Ax=prob.A_data)
        res, iters = solve_to_rows(self.solver, prob, self.cfg)
        info = res.info
        self.rho_moved = self.rho_moved or int(info.rho_updates) > 0
        z = np.asarray(res.x, dtype=np.float64)
        timed_out = info.status_val == osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED
        if (self.cfg.stall_solver != "none" and not timed_out  # a wall-clock budget stays
                and not _holds(prob, z, int(info.status_val), self.cfg)):  # fmt: skip
            rescued = rescue(prob, self.cfg)
            if rescued is not None:  # the next pass warm-starts from the rescued answer
                self.solver.warm_start(x=rescued)
                self.rescues += 1
                return rescued, "solved", 1, iters
        return z, str(info.status), int(info.status_val), iters


def load_sample(solver: osqp.OSQP, prob: RefineProblem) -> None:
    """Load a new sample's P, q, A, l, u so that the workspace, and so the answer, depends on
    this problem alone, to the last bit (also right after setup).

    An update of P or A unscales q, l and u with the old scaling and rescales them with a new
    one, computed from P, A and q (Ruiz and the cost factor): one `update(q=, l=, u=, Px=,
    Ax=)` leaves the previous sample's rounding in q and so in the scaling (on the demo, a
    closed-loop scenario drove differently after another scenario in the same process). q = 0
    survives that round trip exactly, so: q = 0; the matrices (a scaling from P and A); q,
    scaled exactly; the matrices again (the scaling from P, A and q, as setup computes it);
    then q, l and u under that scaling. One more KKT refactorisation per sample than a single
    update."""
    solver.update(q=np.zeros(prob.layout.n))
    solver.update(Px=prob.P_data, Ax=prob.A_data)
    solver.update(q=prob.q)
    solver.update(Px=prob.P_data, Ax=prob.A_data)
    solver.update(q=prob.q, l=prob.l, u=prob.u)


def check_stall_solver(cfg: RefineConfig) -> None:
    """Raise RefineConfigError unless cfg.stall_solver is "none" or an installed qpsolvers
    solver (checked when a refiner is made, not when a pass first stalls)."""
    if cfg.stall_solver == "none":
        return
    import qpsolvers

    if cfg.stall_solver not in qpsolvers.available_solvers:
        raise RefineConfigError(
            f"RefineConfig.stall_solver: {cfg.stall_solver!r} is not an installed qpsolvers "
            f"solver; expected 'none' or one of {sorted(qpsolvers.available_solvers)}"
        )


def _holds(prob: RefineProblem, z: np.ndarray, status_val: int, cfg: RefineConfig) -> bool:
    """Whether OSQP's answer z (n,) is "solved" (status 1) and holds every hard row."""
    return bool(status_val == 1 and np.isfinite(z).all()
                and prob.max_hard_row_violation(z) <= cfg.accept_tolerance)  # fmt: skip


def rescue(prob: RefineProblem, cfg: RefineConfig) -> np.ndarray | None:
    """(n,) the answer of cfg.stall_solver (an interior-point QP solver through qpsolvers) to
    a pass OSQP stalled on, or None when it finds none whose hard rows hold either.

    ADMM needs thousands of iterations on some passes (large slacks, rows nearly parallel;
    17% of the bench's passes need more than 400); an interior-point method solves the same
    QP in a few milliseconds. Capping OSQP at cfg.max_iter and handing such a pass over
    bounds the tail latency without touching the passes OSQP solves (`ppad bench refine`
    reports the share)."""
    from refine.backends.qpsolvers_backend import solve_with_qpsolvers  # qpsolvers on demand

    sol = solve_with_qpsolvers(prob, cfg.stall_solver, cfg)
    if not sol.found or sol.z is None:
        return None
    z = np.asarray(sol.z, dtype=np.float64)
    return z if _holds(prob, z, 1, cfg) else None


def reference_start(prep: PreparedSample) -> np.ndarray:
    """(n,) primal start: the smoothed plan's states (`refine/smoothing.py`), slacks 0."""
    z = np.zeros(prep.layout.n)
    z[: 6 * prep.layout.num_knots] = prep.smooth.reshape(-1)  # p, v, a of x, then of y
    return z
