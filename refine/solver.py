"""`Refiner`: the SCP loop, which pass comes back, and the fallback.

Per sample (REFINE.md, research §2.6):

1. a plan or ego state with NaN/inf -> fallback, status `STATUS_INVALID_INPUT`;
2. pass 1: the rows linearised along the smoothed plan (`refine/smoothing.py`: its heading,
   rate-limited to what the car can turn, and its speed), with the heading cone and
   first_pass_row_margin; passes 2..cfg.scp_passes: re-linearised around the last accepted
   answer, with the trust region, the heading cone (its stopping tail keeps one heading:
   `problem.stopping_tail`) and row_margin, warm-started. The collision slots are chosen
   along each linearisation, the (agent, mode) pairs any earlier answer overlapped first;
3. each solve follows `osqp_workspace.solve_to_rows` (eps / 10, eps / 100 only while a hard
   row is still missed) and `passes.check_pass` decides acceptance;
4. after an answer past a kinematic limit (at the knots or between them), the next pass
   tightens the acceleration bounds where it failed (`kinematic_rows.tightened_scales`);
   a rejected pass is tried once more without the heading cone;
5. the loop stops at an answer with no kinematic excess, agent overlap or boundary crossing,
   or once a feasible answer has no fewer collision / boundary knots than the pass before
   while every pair it overlaps already has a slot;
6. the best kinematically feasible pass comes back (fewest collision knots, then boundary
   knots, then cost), not the last one; when no pass is feasible, not even those of 7 (the
   layer's contract: an accepted plan meets every kinematic limit; `kinematic_fallback` false
   returns the last accepted pass, flagged in `violations_after`) or none was accepted, the
   learned plan comes back unchanged (`found=False`) with OSQP's status and the reason;
7. when the chosen answer still overlaps a predicted agent box at some knot, or no pass met
   the limits, the ego's escapes (`refine/unavoidable.py`: brake / hold / accelerate,
   straight and steering) are tried: an answer that overlaps with none collision free reads
   "collision unavoidable"; up to cfg.escape_passes more passes start from the first clear
   escape (or, with none clear and no feasible pass, from the brake): linearised along it at
   its own speeds (trust region around it, every overlapped pair slotted first), then around
   each answer that still breaks a limit (tightened where it failed) or, from a clear
   escape, still overlaps. Around a clear escape, and around an answer that overlaps no
   agent, the collision rows keep it clear (`Linearisation.keep_clear`: the check's
   separating axes, never more clearance than it has; hard, except once more with slacks
   when that pass is rejected). A feasible answer is taken when it ranks better (or when
   there was none), and an answer that still overlaps with an escape clear reads "collision
   not avoided" (`result.accepted_status`), never a clean "solved".

The learned plan's own checks (`violations_before`) are not computed on the solve's path
(`result.LazyReport`) unless a "solved inaccurate" post-check needs them.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ppad_opt.kinematics import DenseTrajectory
from refine.agents import agent_knots
from refine.checks import violation_report
from refine.config import RefineConfig
from refine.inputs import RefineInput
from refine.kinematic_rows import tightened_scales
from refine.osqp_workspace import OsqpWorkspace, check_stall_solver, osqp_settings, solve_to_rows
from refine.passes import Pass, check_pass
from refine.problem import (
    Linearisation,
    PreparedSample,
    RefineProblem,
    first_linearisation,
    prepare_sample,
    relinearise,
)
from refine.reference import check_plan_length, held_heading, tracking_reference
from refine.result import (
    STATUS_INVALID_INPUT,
    LazyReport,
    RefineResult,
    ViolationReport,
    accepted_status,
)
from refine.unavoidable import clear_escape, escapes

__all__ = ["Refiner", "osqp_settings", "solve_to_rows"]


class Refiner:
    """Refines learned plans with one persistent `osqp.OSQP` (module docstring).

    `refine` never raises for a well-formed `RefineInput` whose plan length matches the config:
    non-finite values, empty agent sets, agents on top of the ego and infeasible limits all give
    a fallback result with a status and a reason. Not thread-safe (one solver workspace).
    """

    def __init__(self, cfg: RefineConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else RefineConfig()
        check_stall_solver(self.cfg)
        self._workspace = OsqpWorkspace(self.cfg)
        self._cold = True  # next solve starts from the smoothed plan (no usable warm start)

    def reset(self) -> None:
        """Forget the OSQP workspace and its warm start (the next call sets up afresh)."""
        self._workspace.reset()
        self._cold = True

    # ------------------------------------------------------------------ solving

    def _start_sample(self) -> None:
        """Each sample starts from its own smoothed plan with the initial rho, so a result
        depends on its input only (not on the samples before it, nor on how a file is
        split)."""
        self._cold = True
        self._workspace.start_sample()

    def _solve(self, prob: RefineProblem, prep: PreparedSample) -> tuple[np.ndarray, str, int, int]:
        """Solve `prob` on the persistent workspace: (z, status string, status value, iters)."""
        return self._workspace.solve(prob, prep, self._cold)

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
        return replace(res, before_report=before, violations_after=after, fcl_time_s=fcl_s)

    def _refine(self, inp: RefineInput) -> RefineResult:
        """The solve of a finite input of the right length (`refine` without the checks of
        the input and the optional fcl checks): the SCP loop of the module docstring."""
        cfg = self.cfg
        t0 = time.perf_counter()
        prep = prepare_sample(inp, cfg)
        build_s, solve_s = time.perf_counter() - t0, 0.0
        before = LazyReport(  # the learned plan's checks: only when needed
            lambda: violation_report(prep.reference, prep.agents, inp.boundary_segments, cfg)
        )
        times = [0.0, 0.0]  # [s] building + checking, solving (`_pass` adds to them)
        lin: Linearisation | None = None
        best: Pass | None = None  # the best kinematically feasible pass
        last: Pass | None = None  # the last accepted pass
        lat: np.ndarray | None = None
        lon: np.ndarray | None = None
        priority: np.ndarray | None = None  # (A, M) pairs an answer overlapped
        statuses: list[str] = []
        iterations, reason, last_prob = 0, None, None
        for _ in range(cfg.scp_passes):
            prob, step, why, status, iters, error = self._pass(prep, lin, before, times)
            last_prob = prob
            reason = reason or error
            statuses.append(status)
            iterations += iters
            if step is None:
                self._cold = True
                reason = reason or why
                if lin is None:
                    lin = first_linearisation(prep)
                if lin.heading_cone:
                    # the cone may contradict the other rows (a tightened pass keeps the
                    # previous answer's turns while the bounds forbid them): once more without
                    lin = replace(lin, heading_cone=False)
                    continue
                break
            reason = None
            previous, last, self._cold = last, step, False
            feasible = step.feasible
            if feasible and (best is None or step.rank < best.rank):
                best = step
            hit = step.report.colliding_pairs
            new_pairs = hit is not None and bool((hit & ~priority).any() if priority is not None
                                                 else hit.any())  # fmt: skip
            stalled = previous is not None and step.soft_knots >= previous.soft_knots
            if feasible and (step.soft_knots == 0 or (stalled and not new_pairs)):
                break  # clean, or the passes stopped reducing collision / boundary knots with
                # every overlapped pair already given a slot
            if not feasible:
                fine = None if step.fine is None else step.fine[0]
                lat, lon = tightened_scales(step.dense, lat, lon, cfg, fine)
            if hit is not None:  # every pair some pass ran into keeps its slot from now on
                priority = hit if priority is None else priority | hit
            lin = Linearisation(step.dense.xy, step.dense.velocity, True, lat, lon,
                                priority=priority)  # fmt: skip
        chosen = best if (best is not None or cfg.kinematic_fallback) else last
        unavoidable = False
        answer = chosen if chosen is not None else last  # with none feasible: the last one
        if answer is not None and (answer.report.collides or chosen is None):
            escape = clear_escape(inp, prep.agents, cfg)  # (none: any collision unavoidable)
            unavoidable = escape is None
            start = escape
            if escape is None and chosen is None:  # no pass met the limits: along the brake
                start = next((e for e in escapes(inp, cfg) if e.name == "brake"), None)
            if start is not None and cfg.escape_passes > 0:
                seen = priority if chosen is None else chosen.report.colliding_pairs
                if priority is not None and seen is not None:
                    seen = priority | seen
                clear = escape is not None  # then its rows keep it clear (hard, soft on retry)
                lin = Linearisation(start.xy, start.velocity, True, lat, lon, priority=seen,
                                    own_speed=True, keep_clear=clear, hard_clear=clear)  # fmt: skip
                chosen, iters = self._escape_passes(prep, lin, before, times, chosen, statuses,
                                                    clear=clear)  # fmt: skip
                iterations += iters
        build_s += times[0]
        solve_s = times[1]
        if chosen is None and last is not None and last.report.kinematics is not None:
            kin = last.report.kinematics  # the contract: an accepted plan meets every limit
            where = ""
            if not kin.any_violation and last.fine is not None:
                kin, where = last.fine[1], "between knots: "
            over = ", ".join(f"{q} {kin.max_value[q]:.3g} > {kin.limit[q]:.3g}"
                             for q in kin.excess if kin.violating_knots[q])  # fmt: skip
            reason = f"kinematic re-check failed after {len(statuses)} passes: {where}{over}"
        if chosen is None:
            return self._fallback(inp, prep.reference, statuses[-1], reason or "not accepted",
                                  before.get(), tuple(statuses), len(statuses), iterations,
                                  build_s, solve_s, last_prob)  # fmt: skip
        return self._result(inp, chosen, before, tuple(statuses), iterations, build_s, solve_s,
                            unavoidable)  # fmt: skip

    def _escape_passes(
        self,
        prep: PreparedSample,
        lin: Linearisation,
        before: LazyReport,
        times: list[float],
        chosen: Pass | None,
        statuses: list[str],
        clear: bool,
    ) -> tuple[Pass | None, int]:
        """Up to cfg.escape_passes passes from `lin` (along an escape, its own speeds), each
        next one around the previous answer (tightened where it broke a limit, the pairs it
        overlapped slotted first) until one meets every limit and, from a clear escape
        (`clear`), overlaps no agent; a feasible answer replaces `chosen` when it ranks better
        (or when nothing was chosen). Returns (the pass to return, its iterations); appends
        the statuses."""
        cfg, iterations = self.cfg, 0
        priority = lin.priority
        for _ in range(cfg.escape_passes):
            _, step, _, status, iters, _ = self._pass(prep, lin, before, times)
            statuses.append(status)
            iterations += iters
            if step is None:  # hard rows: an escape may miss the dynamics rows by a few cm/s
                if not lin.hard_clear:
                    break
                lin = replace(lin, hard_clear=False)  # once more with slacks
                continue
            self._cold = False
            if step.feasible and (chosen is None or step.rank < chosen.rank):
                chosen = step
            if step.feasible and not (clear and step.report.collides):
                break
            lat, lon = lin.lat_scale, lin.lon_scale
            if not step.feasible:
                fine = None if step.fine is None else step.fine[0]
                lat, lon = tightened_scales(step.dense, lat, lon, cfg, fine)
            hit = step.report.colliding_pairs
            if hit is not None:
                priority = hit if priority is None else priority | hit
            free = not step.report.collides  # an answer clear of the agents stays clear
            lin = Linearisation(step.dense.xy, step.dense.velocity, True, lat, lon,
                                priority=priority, own_speed=free, keep_clear=free,
                                hard_clear=free)  # fmt: skip
        return chosen, iterations

    # ------------------------------------------------------------------ results

    def _pass(
        self,
        prep: PreparedSample,
        lin: Linearisation | None,
        before: LazyReport,
        times: list[float],
    ) -> tuple[RefineProblem, Pass | None, str | None, str, int, str | None]:
        """Build, solve and check one pass linearised at `lin` (None: the first pass's): (its
        problem, the accepted pass or None, why not, OSQP's status, its iterations, an OSQP
        error message or None); adds the solve time to times[1], building and checking to
        times[0]."""
        tb = time.perf_counter()
        prob = relinearise(prep, lin)
        ts = time.perf_counter()
        times[0] += ts - tb
        error = None
        try:
            z, status, status_val, iters = self._solve(prob, prep)
        except ValueError as exc:  # OSQP refuses the data (osqp.OSQPException is one)
            z, status, status_val, iters = np.full(prob.layout.n, np.nan), "error", -1, 0
            error = f"osqp error: {exc}"
        tc = time.perf_counter()
        times[1] += tc - ts
        step, why = check_pass(prob, z, status, status_val, before.get, prep.agents, prep.inp,
                               self.cfg)  # fmt: skip
        times[0] += time.perf_counter() - tc
        return prob, step, why, status, iters, error

    def _result(
        self,
        inp: RefineInput,
        step: Pass,
        before: LazyReport,
        statuses: tuple[str, ...],
        iterations: int,
        build_s: float,
        solve_s: float,
        unavoidable: bool,
    ) -> RefineResult:
        prob, z, dense = step.problem, step.z, step.dense
        lay = prob.layout
        stride = self.cfg.knots_per_waypoint
        slack = z[np.concatenate([lay.s_coll.reshape(-1), lay.s_bnd.reshape(-1)])]
        return RefineResult(
            t_s=dense.t,
            xy=dense.xy,
            velocity_mps=dense.velocity,
            accel_mps2=dense.accel,
            plan_xy=dense.xy[stride::stride].copy(),
            found=True,
            status=accepted_status(step.status, step.report, unavoidable),
            fallback_reason=None,
            scp_passes=len(statuses),
            iterations=iterations,
            build_time_s=build_s,
            solve_time_s=solve_s,
            objective=step.objective + prob.cost_constant,
            slack_used=float(np.maximum(slack, 0.0).max(initial=0.0)),
            max_hard_row_violation=step.max_hard_row_violation,
            before_report=before,
            violations_after=step.report,
            pass_statuses=statuses,
            problem=prob,
            rescued_passes=self._workspace.rescues,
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
            before_report=before,
            violations_after=before,
            pass_statuses=statuses,
            problem=prob,
            rescued_passes=self._workspace.rescues,
        )
