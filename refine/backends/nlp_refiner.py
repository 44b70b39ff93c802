"""`NlpRefiner` (`backend: nlp`): the kinematic-bicycle NLP (casadi/ipopt) behind `Refiner`'s API.

One ipopt solve per sample (`refine/backends/casadi_nlp.py`) with the QP's cost and its soft
collision / boundary half-planes of the first pass (linearised along the learned plan), but the
exact nonlinear kinematic limits instead of the linearised rows. It is the slow, exact
counterpart of the OSQP path: the same `RefineResult`, the same independent checks and the
same fallback rules (ipopt not converged, or its answer past a limit by more than
cfg.accept_tolerance -> the learned plan comes back with the status and the reason; an
accepted answer that still overlaps a predicted agent reads "collision not avoided", or
"collision unavoidable" when no plan can escape it, `refine/unavoidable.py`).
"""

from __future__ import annotations

import time

import numpy as np

from ppad_opt.kinematics import dense_from_states
from refine.backends.casadi_nlp import NlpSolver
from refine.checks import violation_report
from refine.config import RefineConfig
from refine.inputs import RefineInput
from refine.problem import prepare_sample, relinearise
from refine.result import RefineResult, accepted_status
from refine.solver import Refiner
from refine.unavoidable import no_escape

__all__ = ["NlpRefiner"]


class NlpRefiner(Refiner):
    """`Refiner` with the bicycle NLP as the solver (module docstring).

    `max_hard_row_violation` of a result is the largest excess of the exact kinematic limits
    (the NLP's hard constraints) by the answer. tol / max_iter: ipopt's.
    """

    def __init__(
        self, cfg: RefineConfig | None = None, tol: float = 1e-6, max_iter: int = 300
    ) -> None:
        super().__init__(cfg)
        self._nlp = NlpSolver(self.cfg, tol=tol, max_iter=max_iter)

    def _refine(self, inp: RefineInput) -> RefineResult:
        """Refine one plan with ipopt (`Refiner.refine` for the contract)."""
        cfg = self.cfg
        t0 = time.perf_counter()
        prep = prepare_sample(inp, cfg)
        before = violation_report(prep.reference, prep.agents, inp.boundary_segments, cfg)
        prob = relinearise(prep, None)
        build_s = time.perf_counter() - t0
        sol = self._nlp.solve(prob, inp.ego_accel_mps2)
        status = sol.status
        if not sol.found:
            return self._fallback(
                inp,
                prep.reference,
                status,
                f"ipopt status {status!r}",
                before,
                (status,),
                1,
                sol.iterations,
                build_s,
                sol.solve_time_s,
                prob,
            )
        dense = dense_from_states(sol.xy, sol.velocity, sol.accel, cfg.knot_dt_s)
        report = violation_report(dense, prep.agents, inp.boundary_segments, cfg)
        excess = 0.0 if report.kinematics is None else max(report.kinematics.excess.values())
        if report.kinematics is None or excess > cfg.accept_tolerance:
            why = f"ipopt status {status!r}: a kinematic limit is exceeded by {excess:.3g}"
            return self._fallback(
                inp,
                prep.reference,
                status,
                why,
                before,
                (status,),
                1,
                sol.iterations,
                build_s,
                sol.solve_time_s,
                prob,
            )
        stride = cfg.knots_per_waypoint
        unavoidable = report.collides and no_escape(inp, prep.agents, cfg)
        return RefineResult(
            t_s=dense.t,
            xy=dense.xy,
            velocity_mps=dense.velocity,
            accel_mps2=dense.accel,
            plan_xy=dense.xy[stride::stride].copy(),
            found=True,
            status=accepted_status(status, report, unavoidable),
            fallback_reason=None,
            scp_passes=1,
            iterations=sol.iterations,
            build_time_s=build_s,
            solve_time_s=sol.solve_time_s,
            objective=sol.objective + prob.cost_constant,
            slack_used=float(np.maximum(sol.slack, 0.0).max(initial=0.0)),
            max_hard_row_violation=excess,
            before_report=before,
            violations_after=report,
            pass_statuses=(status,),
            problem=prob,
        )
