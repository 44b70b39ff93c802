"""`Refiner`: the persistent OSQP solver, the SCP loop and the accept / fall-back logic.

Per sample (REFINE.md, research §2.6):

1. a plan or ego state with NaN/inf -> fallback, status `STATUS_INVALID_INPUT`;
2. pass 1: the QP linearised along the learned plan; passes 2..cfg.scp_passes: re-linearised
   around the last accepted solution with the trust region |p_k - p_lin,k| <= trust_region_m
   and the heading cone (its stopping tail keeps one heading: `problem.stopping_tail`),
   warm-started. The loop stops early once a solution passes the independent checks
   (`refine/checks.py`: no kinematic excess, no predicted-agent overlap, no boundary crossing);
3. OSQP's tolerances are relative; when a "solved" answer was not polished, or still
   violates a hard row by more than cfg.accept_tolerance, the solve continues with eps / 10,
   then eps / 100, from where it stopped (`solve_to_rows`);
4. a pass is accepted when OSQP says "solved" or "solved inaccurate", its solution is finite
   and violates no hard row by more than cfg.accept_tolerance (recomputed from the matrices),
   and, for "solved inaccurate" only, it overlaps predicted agents at no more knots than the
   learned plan does;
5. after an answer that fails the kinematic re-check, the next pass also tightens the
   acceleration bounds at the knots where it failed (`kinematic_rows.tightened_scales`: the
   linearised rows bound a_lat at the linearisation speed, loose for an answer that brakes
   harder than that);
6. the last accepted pass is returned if it meets every kinematic limit of the re-check (the
   layer's contract: an accepted plan is kinematically feasible; `kinematic_fallback` false
   returns it anyway, flagged in `violations_after`); otherwise, or when pass 1 is
   not accepted, the learned plan comes back unchanged (`found=False`) with OSQP's status and
   the reason;
7. an accepted answer that still overlaps a predicted agent box at some knot (the collision
   slack was used: e.g. an agent forecast on top of the ego) is returned with the status
   "collision not avoided" (`result.accepted_status`), never as a clean "solved".

One `osqp.OSQP` is set up per sparsity pattern (which depends on the config only) and then
only updated (q, l, u, Px, Ax): no new workspace per sample. SCP passes warm-start from the
previous pass; each sample starts from its own reference (primal: the densified plan, dual 0)
with the initial rho, so its result does not depend on the samples solved before it (measured
on the demo val split: 100 iterations median from the reference vs 75 from the previous sample,
and no difference in the median solve time).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import osqp

from ppad_opt.kinematics import DenseTrajectory, dense_from_states
from refine.agents import AgentKnots, agent_knots
from refine.checks import violation_report
from refine.config import RefineConfig
from refine.inputs import RefineInput
from refine.kinematic_rows import tightened_scales
from refine.problem import Linearisation, RefineProblem, prepare_sample, relinearise
from refine.reference import check_plan_length, held_heading, tracking_reference
from refine.result import (
    STATUS_INVALID_INPUT,
    STATUS_SOLVED_INACCURATE,
    RefineResult,
    ViolationReport,
    accepted_status,
)

__all__ = ["Refiner", "osqp_settings", "solve_to_rows"]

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
        "adaptive_rho_tolerance": cfg.osqp_adaptive_rho_tolerance,
        "max_iter": cfg.max_iter,
        "time_limit": cfg.time_limit_s if cfg.time_limit_s > 0 else _NO_TIME_LIMIT_S,
        "warm_starting": True,
    }


def solve_to_rows(solver: osqp.OSQP, prob: RefineProblem, cfg: RefineConfig) -> tuple[Any, int]:
    """`solver.solve()`, continued from where it stopped with eps / 10 (then, if still
    needed, eps / 100) when OSQP's (relative) tolerances are met but polishing failed (the
    answer is only as good as eps) or a hard row is still violated by more than
    cfg.accept_tolerance. Returns (OSQP's result, iterations of all solves)."""
    res = solver.solve(raise_error=False)
    iters = int(res.info.iter)
    for factor in (0.1, 0.01):
        x = np.asarray(res.x, dtype=np.float64)
        if res.info.status_val not in (1, 2) or not np.isfinite(x).all():
            break
        unpolished = cfg.polishing and res.info.status_polish != 1
        if not unpolished and prob.max_hard_row_violation(x) <= cfg.accept_tolerance:
            break
        solver.update_settings(eps_abs=factor * cfg.eps_abs, eps_rel=factor * cfg.eps_rel)
        res = solver.solve(raise_error=False)
        iters += int(res.info.iter)
    solver.update_settings(eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel)
    return res, iters


@dataclass(frozen=True)
class _Pass:
    """One accepted QP pass: the problem, its solution z (n,), the dense trajectory, checks."""

    problem: RefineProblem
    status: str
    z: np.ndarray
    dense: DenseTrajectory
    report: ViolationReport


class Refiner:
    """Refines learned plans with one persistent `osqp.OSQP` (module docstring).

    `refine` never raises for a well-formed `RefineInput` whose plan length matches the config:
    non-finite values, empty agent sets, agents on top of the ego and infeasible limits all give
    a fallback result with a status and a reason. Not thread-safe (one solver workspace).
    """

    def __init__(self, cfg: RefineConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else RefineConfig()
        self._solver: osqp.OSQP | None = None
        self._pattern: tuple[int, int, int] | None = None
        self._cold = True  # next solve starts from the reference (no usable warm start)

    def reset(self) -> None:
        """Forget the OSQP workspace and its warm start (the next call sets up afresh)."""
        self._solver, self._pattern, self._cold = None, None, True

    # ------------------------------------------------------------------ solving

    def _start_sample(self) -> None:
        """Each sample starts from its own reference with the initial rho, so a result depends
        on its input only (not on the samples before it, nor on how a file is split)."""
        self._cold = True
        if self._solver is not None:
            self._solver.update_settings(rho=_RHO0)

    def _reference_start(self, prob: RefineProblem) -> np.ndarray:
        """(n,) primal start: the reference states, slacks 0."""
        lay, ref = prob.layout, prob.reference
        z = np.zeros(lay.n)
        for c in range(2):
            z[lay.p[c]], z[lay.v[c]], z[lay.a[c]] = (
                ref.xy[:, c],
                ref.velocity[:, c],
                ref.accel[:, c],
            )
        return z

    def _solve(self, prob: RefineProblem) -> tuple[np.ndarray, str, int, int]:
        """Solve `prob` on the persistent workspace: (z, status string, status value, iters)."""
        if self._solver is None or self._pattern != prob.layout.pattern_key:
            self._solver = osqp.OSQP()
            self._solver.setup(prob.P, prob.q, prob.A, prob.l, prob.u, **osqp_settings(self.cfg))
            self._pattern = prob.layout.pattern_key
            self._cold = True
        # always through `update` (also right after setup): then the workspace, and so the
        # answer, depend on this problem's data only, to the last bit
        if self._cold:  # a new sample: its cost (P, q) is new; SCP passes keep it
            self._solver.update(q=prob.q, l=prob.l, u=prob.u, Px=prob.P_data, Ax=prob.A_data)
        else:
            self._solver.update(l=prob.l, u=prob.u, Ax=prob.A_data)
        if self._cold:
            self._solver.warm_start(x=self._reference_start(prob), y=np.zeros(prob.layout.m))
        res, iters = solve_to_rows(self._solver, prob, self.cfg)
        info = res.info
        z = np.asarray(res.x, dtype=np.float64)
        return z, str(info.status), int(info.status_val), iters

    def _check_pass(
        self,
        prob: RefineProblem,
        z: np.ndarray,
        status: str,
        status_val: int,
        before: ViolationReport,
        agents: AgentKnots,
        inp: RefineInput,
    ) -> tuple[_Pass | None, str | None]:
        """(the accepted pass, None) or (None, why it is rejected)."""
        if status_val not in (1, 2):  # osqp.SolverStatus: 1 solved, 2 solved inaccurate
            return None, f"osqp status {status!r}"
        if not np.isfinite(z).all():
            return None, f"osqp status {status!r} with a non-finite solution"
        # knot 0 is the ego state by equality rows, met to the solver's accuracy: make it exact
        z = z.copy()
        z[prob.layout.initial_cols] = prob.l[prob.layout.rows["initial"]]
        worst = prob.max_hard_row_violation(z)
        if worst > self.cfg.accept_tolerance:
            return None, (
                f"osqp status {status!r}: a hard row is violated by {worst:.3g} > "
                f"accept_tolerance {self.cfg.accept_tolerance:g}"
            )
        lay = prob.layout
        dense = dense_from_states(z[lay.p].T, z[lay.v].T, z[lay.a].T, self.cfg.knot_dt_s)
        report = violation_report(dense, agents, inp.boundary_segments, self.cfg)
        if status == STATUS_SOLVED_INACCURATE and report.collision_knots > before.collision_knots:
            return None, (
                f"osqp status {status!r}: overlaps predicted agents at "
                f"{report.collision_knots} knots, the plan at {before.collision_knots}"
            )
        return _Pass(prob, status, z, dense, report), None

    # ------------------------------------------------------------------ public

    def refine(self, inp: RefineInput) -> RefineResult:
        """Refine one plan (module docstring; `RefineResult` for what comes back).

        Raises RefineInputError only when inp.plan_xy does not have cfg.num_waypoints rows.
        With cfg.fcl_report both violation reports also carry the python-fcl checks.
        """
        check_plan_length(inp, self.cfg)
        self._start_sample()
        if not inp.is_finite():
            empty = ViolationReport(None, 0, 0.0, 0)
            reason = "plan_xy / ego state not finite"
            res = self._fallback(
                inp, None, STATUS_INVALID_INPUT, reason, empty, (), 0, 0, 0.0, 0.0, None
            )
        else:
            res = self._refine(inp)
        return self._with_fcl(inp, res) if self.cfg.fcl_report else res

    def _with_fcl(self, inp: RefineInput, res: RefineResult) -> RefineResult:
        """`res` with python-fcl checks of the learned plan and of what is returned."""
        from refine.exact_report import exact_collisions  # fcl only when asked for

        cfg = self.cfg
        t0 = time.perf_counter()
        agents = agent_knots(inp, cfg)
        before = res.violations_before
        if inp.is_finite():
            ref = tracking_reference(inp, cfg)
            before = replace(before, exact=exact_collisions(ref.xy, ref.heading, agents, cfg))
        after = before
        if res.found:
            heading = held_heading(res.velocity_mps, np.full(res.t_s.shape, np.pi / 2))
            exact = exact_collisions(res.xy, heading, agents, cfg)
            after = replace(res.violations_after, exact=exact)
        fcl_s = time.perf_counter() - t0
        return replace(res, violations_before=before, violations_after=after, fcl_time_s=fcl_s)

    def _refine(self, inp: RefineInput) -> RefineResult:
        """The solve of a finite input of the right length (`refine` without the checks of
        the input and the optional fcl checks)."""
        cfg = self.cfg
        t0 = time.perf_counter()
        prep = prepare_sample(inp, cfg)
        before = violation_report(prep.reference, prep.agents, inp.boundary_segments, cfg)
        build_s, solve_s = time.perf_counter() - t0, 0.0
        lin: Linearisation | None = None
        accepted: _Pass | None = None
        lat: np.ndarray | None = None
        lon: np.ndarray | None = None
        statuses: list[str] = []
        iterations, reason, last_prob = 0, None, None
        for _ in range(cfg.scp_passes):
            tb = time.perf_counter()
            prob = last_prob = relinearise(prep, lin)
            ts = time.perf_counter()
            build_s += ts - tb
            try:
                z, status, status_val, iters = self._solve(prob)
            except ValueError as exc:  # OSQP refuses the data (osqp.OSQPException is one)
                z, status, status_val, iters = np.full(prob.layout.n, np.nan), "error", -1, 0
                reason = f"osqp error: {exc}"
            solve_s += time.perf_counter() - ts
            statuses.append(status)
            iterations += iters
            tc = time.perf_counter()
            step, why = self._check_pass(prob, z, status, status_val, before, prep.agents, inp)
            build_s += time.perf_counter() - tc
            if step is None:
                self._cold = True
                if accepted is not None and lin is not None and lin.heading_cone:
                    # a tightened pass may contradict the heading cone (it keeps the previous
                    # answer's turns while the bounds forbid them): once more without it
                    lin = replace(lin, heading_cone=False)
                    continue
                reason = reason or why
                break
            accepted, self._cold = step, False
            if not step.report.any_violation:
                break
            if step.report.kinematics is not None and step.report.kinematics.any_violation:
                lat, lon = tightened_scales(step.dense, lat, lon, cfg)
            lin = Linearisation(step.dense.xy, step.dense.velocity, True, lat, lon)
        if cfg.kinematic_fallback and accepted is not None and accepted.report.kinematics:
            kin = accepted.report.kinematics
            if kin.any_violation:  # the contract: an accepted plan meets every kinematic limit
                over = ", ".join(f"{q} {kin.max_value[q]:.3g} > {kin.limit[q]:.3g}"
                                 for q in kin.excess if kin.violating_knots[q])  # fmt: skip
                reason = f"kinematic re-check failed after {len(statuses)} passes: {over}"
                accepted = None
        if accepted is None:
            return self._fallback(
                inp,
                prep.reference,
                statuses[-1],
                reason or "not accepted",
                before,
                tuple(statuses),
                len(statuses),
                iterations,
                build_s,
                solve_s,
                last_prob,
            )
        return self._result(inp, accepted, before, tuple(statuses), iterations, build_s, solve_s)

    # ------------------------------------------------------------------ results

    def _result(
        self,
        inp: RefineInput,
        step: _Pass,
        before: ViolationReport,
        statuses: tuple[str, ...],
        iterations: int,
        build_s: float,
        solve_s: float,
    ) -> RefineResult:
        prob, z, dense = step.problem, step.z, step.dense
        lay = prob.layout
        stride = self.cfg.knots_per_waypoint
        slack = z[np.concatenate([lay.s_coll, lay.s_bnd])]
        return RefineResult(
            t_s=dense.t,
            xy=dense.xy,
            velocity_mps=dense.velocity,
            accel_mps2=dense.accel,
            plan_xy=dense.xy[stride::stride].copy(),
            found=True,
            status=accepted_status(step.status, step.report),
            fallback_reason=None,
            scp_passes=len(statuses),
            iterations=iterations,
            build_time_s=build_s,
            solve_time_s=solve_s,
            objective=prob.objective(z) + prob.cost_constant,
            slack_used=float(np.maximum(slack, 0.0).max(initial=0.0)),
            max_hard_row_violation=prob.max_hard_row_violation(z),
            violations_before=before,
            violations_after=step.report,
            pass_statuses=statuses,
            problem=prob,
        )

    def _fallback(
        self,
        inp: RefineInput,
        reference: DenseTrajectory | None,
        status: str,
        reason: str,
        before: ViolationReport,
        statuses: tuple[str, ...],
        passes: int,
        iterations: int,
        build_s: float,
        solve_s: float,
        prob: RefineProblem | None,
    ) -> RefineResult:
        k = self.cfg.num_knots
        t = self.cfg.knot_dt_s * np.arange(k)
        if reference is None:
            xy = vel = acc = np.full((k, 2), np.nan)
        else:
            xy, vel, acc = reference.xy, reference.velocity, reference.accel
        return RefineResult(
            t_s=t,
            xy=xy,
            velocity_mps=vel,
            accel_mps2=acc,
            plan_xy=np.array(inp.plan_xy),
            found=False,
            status=status,
            fallback_reason=reason,
            scp_passes=passes,
            iterations=iterations,
            build_time_s=build_s,
            solve_time_s=solve_s,
            objective=float("nan"),
            slack_used=float("nan"),
            max_hard_row_violation=float("nan"),
            violations_before=before,
            violations_after=before,
            pass_statuses=statuses,
            problem=prob,
        )
