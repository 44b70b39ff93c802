"""`ppad bench refine`: the refine layer timed and checked against other solvers, one run.

Samples (`bench_inputs`): world records with a complete GT future; draw d of record i takes
the GT future plus noise as the "learned" plan (per-waypoint Gaussian noise, sigma drawn
uniformly in `noise_m` per sample, and with probability `jump_prob` an impossible 1 s jump:
every waypoint from a random one on is pushed ahead by one second of travel, >= 2 m); the
<= `max_agents` vehicles / pedestrians nearest to the GT ego path as forecasts with `modes`
modes (mode 0 the GT future, the others that future bent by growing longitudinal / lateral
offsets; scores 0.5 for the GT mode, the rest shared); the map's BOUNDARY polylines.
More draws than records cycle through the records with new noise.

Per sample (`run_refine_bench`): the `Refiner` (timed around `refine`, warm across samples),
then on the *final* QP of the sample (`RefineResult.problem`): a bare fresh `osqp` solve, each
qpsolvers solver, and ipopt (`IpoptQpReference`, tol 1e-10), timed the same way; the objective
gap of the Refiner's answer to the ipopt optimum; hard-row and kinematic violations, and
predicted-agent collisions (SAT at the knots and python-fcl, discrete and continuous), before
and after. Optionally the `nlp` backend on the first `nlp_samples` samples.
Timings are perf_counter wall time in this process (`cpu` pins it to one core), after one
untimed refine: the numba kernels load on their first call (compile first on a fresh install).

Costs are compared on one scale, the full cost 0.5 z'Pz + q'z + cost_constant (what
`RefineResult.objective` reports; `QpSolve.objective` excludes the constant, so it is added
back). The gap uses `RefineResult.problem`, which for a found result is the QP of the accepted
pass (the Refiner's objective belongs to it, also when a later pass was rejected).
Out (`write_refine_bench`): bench_refine.json (summary, targets, config; NaN as null) and
bench_refine_samples.csv (one row per sample); `format_refine_bench`: the console table.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from refine.agents import agent_knots
from refine.backends.casadi_nlp import NlpSolver
from refine.backends.ipopt_reference import IpoptQpReference
from refine.backends.qp_solve import QpSolve, bare_osqp_solve
from refine.backends.qpsolvers_backend import available_qp_solvers, solve_with_qpsolvers
from refine.bench_inputs import bench_inputs
from refine.bench_report import format_refine_bench, write_refine_bench
from refine.bench_results import (
    BARE_OSQP,
    BENCH_TARGETS,
    HARD_TOL,
    IPOPT,
    IPOPT_TOL,
    CollisionFlags,
    RefineBenchResult,
    RefineBenchSample,
    RefineBenchSummary,
    SolverRun,
    TargetCheck,
    TimingStats,
)
from refine.between_knots import between_knot_excess
from refine.config import RefineConfig
from refine.fcl_check import BoxTracks, EgoFootprint, check_trajectory
from refine.inputs import RefineInput
from refine.problem import RefineProblem
from refine.reference import held_heading, tracking_reference
from refine.result import STATUS_COLLISION_UNAVOIDABLE, RefineResult
from refine.solver import Refiner

__all__ = [
    "BENCH_TARGETS",
    "CollisionFlags",
    "RefineBenchResult",
    "RefineBenchSample",
    "RefineBenchSummary",
    "SolverRun",
    "TargetCheck",
    "TimingStats",
    "bench_inputs",
    "format_refine_bench",
    "run_refine_bench",
    "write_refine_bench",
]

_GAP_FLOOR = 1e-3  # cost units: below this the optimum counts as 0 for the relative gap


# ---------------------------------------------------------------------------------- running


@contextmanager
def _pinned(cpu: int | None) -> Iterator[None]:
    """Pin this process to core `cpu` (None: leave it) and restore the affinity afterwards."""
    if cpu is None:
        yield
        return
    before = os.sched_getaffinity(0)
    if cpu not in before:
        raise ValueError(f"run_refine_bench: cpu {cpu} is not one of this process's cores "
                         f"{sorted(before)}")  # fmt: skip
    os.sched_setaffinity(0, {cpu})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def _xy_gap(a: np.ndarray, b: np.ndarray) -> float:
    """[m] largest distance between two (K, 2) trajectories (NaN if either is not finite)."""
    if a.shape != b.shape or not (np.isfinite(a).all() and np.isfinite(b).all()):
        return float("nan")
    return float(np.hypot(*(a - b).T).max(initial=0.0))


def _solver_run(qs: QpSolve, problem: RefineProblem, result: RefineResult) -> SolverRun:
    """A `QpSolve` as a `SolverRun` (objective on the full-cost scale of the Refiner)."""
    gap = math.nan
    if qs.found and result.found:  # the answer's knot positions (K, 2) [m] against the Refiner's
        gap = _xy_gap(np.asarray(qs.z[problem.layout.p].T, dtype=np.float64), result.xy)
    return SolverRun(
        name=BARE_OSQP if qs.solver == "osqp" else qs.solver,
        ms=1e3 * qs.solve_time_s,
        found=qs.found,
        status=qs.status,
        objective=qs.objective + problem.cost_constant,
        max_hard_row_violation=qs.max_hard_row_violation,
        xy_gap_m=gap,
    )


def _objective_gap(result: RefineResult, ipopt: SolverRun | None) -> float:
    """[-] relative gap of the Refiner's full cost to ipopt's optimum (module docstring)."""
    if not result.found or ipopt is None or not ipopt.found:
        return math.nan
    return (result.objective - ipopt.objective) / max(abs(ipopt.objective), _GAP_FLOOR)


def _agent_boxes(inp: RefineInput, cfg: RefineConfig) -> BoxTracks:
    """The considered (agent, mode) boxes at the knots as fcl tracks; knot 0 (the current
    pose) is never checked, like the Refiner's own overlap check."""
    ag = agent_knots(inp, cfg)
    a, m, k = ag.valid.shape
    valid = ag.valid & ag.considered[:, :, None]
    valid[:, :, 0] = False
    valid = valid.reshape(a * m, k)
    keep = valid.any(axis=1)
    return BoxTracks(
        center=ag.center.reshape(a * m, k, 2)[keep],
        yaw=ag.yaw.reshape(a * m, k)[keep],
        length=np.repeat(2.0 * ag.half_lw[:, 0], m)[keep],
        width=np.repeat(2.0 * ag.half_lw[:, 1], m)[keep],
        valid=valid[keep],
    )


def _collision_flags(
    xy: np.ndarray, yaw: np.ndarray, sat: bool, boxes: BoxTracks, fp: EgoFootprint, dt_s: float
) -> CollisionFlags:
    """SAT flag (given) plus fcl discrete / continuous flags of the trajectory xy (K, 2)."""
    if len(boxes) == 0 or not (np.isfinite(xy).all() and np.isfinite(yaw).all()):
        return CollisionFlags(sat, False, False)
    rep = check_trajectory(xy, boxes, fp, ego_yaw=yaw, dt_s=dt_s, distance=False, continuous=True)
    return CollisionFlags(sat, rep.any_hit, rep.any_swept_hit)


def _kin_violates(report: Any) -> bool:
    """`kinematics.any_violation` of a ViolationReport (None: not finite, counts as violating)."""
    return True if report.kinematics is None else bool(report.kinematics.any_violation)


def _bench_sample(
    inp: RefineInput,
    refiner: Refiner,
    solvers: Sequence[str],
    ipopt: IpoptQpReference,
    nlp: NlpSolver | None,
) -> RefineBenchSample:
    """Refine one input and run every baseline on its final QP (module docstring)."""
    cfg = refiner.cfg
    t0 = time.perf_counter()
    res = refiner.refine(inp)
    refine_s = time.perf_counter() - t0
    prob = res.problem
    runs: list[SolverRun] = []
    nlp_run: SolverRun | None = None
    if prob is not None:
        runs.append(_solver_run(bare_osqp_solve(prob, cfg), prob, res))
        runs.extend(_solver_run(solve_with_qpsolvers(prob, s, cfg), prob, res) for s in solvers)
        runs.append(_solver_run(ipopt.solve(prob), prob, res))
        if nlp is not None:
            sol = nlp.solve(prob, inp.ego_accel_mps2)
            gap = _xy_gap(sol.xy, res.xy) if sol.found and res.found else math.nan
            nlp_run = SolverRun("nlp", 1e3 * sol.solve_time_s, sol.found, sol.status,
                                sol.objective + prob.cost_constant, math.nan, gap)  # fmt: skip
    fp = EgoFootprint(cfg.ego_length_m, cfg.ego_width_m, cfg.ego_center_ahead_m)
    boxes = _agent_boxes(inp, cfg)
    k = cfg.num_knots
    if inp.is_finite():
        ref = tracking_reference(inp, cfg)
        before = _collision_flags(ref.xy, ref.heading, res.violations_before.collides, boxes, fp,
                                  cfg.knot_dt_s)  # fmt: skip
    else:
        before = CollisionFlags(False, False, False)
    if res.found:
        yaw = held_heading(res.velocity_mps, np.full(k, np.pi / 2))  # as refine/checks.py
        after = _collision_flags(res.xy, yaw, res.violations_after.collides, boxes, fp,
                                 cfg.knot_dt_s)  # fmt: skip
    else:
        after = before  # the learned plan comes back unchanged
    ipopt_run = next((r for r in runs if r.name == IPOPT), None)
    return RefineBenchSample(
        sample_token=inp.sample_token,
        status=res.status,
        found=res.found,
        fallback_reason=res.fallback_reason,
        scp_passes=res.scp_passes,
        iterations=res.iterations,
        refine_ms=1e3 * refine_s,
        build_ms=1e3 * res.build_time_s,
        solve_ms=1e3 * res.solve_time_s,
        objective=float(res.objective),
        objective_gap=_objective_gap(res, ipopt_run),
        max_hard_row_violation=float(res.max_hard_row_violation),
        kinematic_before=_kin_violates(res.violations_before),
        kinematic_after=_kin_violates(res.violations_after),
        collision_before=before,
        collision_after=after,
        solvers=tuple(runs),
        nlp=nlp_run,
        between_knot_excess=(
            between_knot_excess(res.xy, res.velocity_mps, res.accel_mps2, cfg.knot_dt_s, cfg.limits)
            if res.found
            else math.nan
        ),
        rescued_passes=res.rescued_passes,
    )


def run_refine_bench(
    inputs: Sequence[RefineInput],
    cfg: RefineConfig | None = None,
    solvers: Sequence[str] | None = None,
    nlp_samples: int = 0,
    cpu: int | None = None,
    progress: bool = True,
    out_dir: Path | None = None,
) -> RefineBenchResult:
    """Bench the `Refiner` on `inputs` against the other solvers (module docstring).

    cfg: the Refiner's config (default `RefineConfig()`); solvers: qpsolvers solver names
    (default: all of `available_qp_solvers()`); nlp_samples: run the `nlp` backend on the
    first this many samples (0: never); cpu: pin this process to that core while running
    (its affinity is restored afterwards); out_dir: also write the JSON and CSV there
    (`write_refine_bench`). One `Refiner` serves every sample, so its OSQP workspace and warm
    start carry over from sample to sample.
    """
    cfg = cfg if cfg is not None else RefineConfig()
    names = tuple(available_qp_solvers() if solvers is None else solvers)
    refiner, ipopt = Refiner(cfg), IpoptQpReference(tol=IPOPT_TOL)
    nlp = NlpSolver(cfg) if nlp_samples > 0 else None
    t0 = time.perf_counter()
    rows = []
    with _pinned(cpu):
        t1 = time.perf_counter()
        refiner.refine(inputs[0])  # the untimed warm-up (module docstring)
        first_s = time.perf_counter() - t1
        bar = tqdm(inputs, desc="bench refine", unit="sample", disable=not progress)
        for i, inp in enumerate(bar):
            rows.append(_bench_sample(inp, refiner, names, ipopt, nlp if i < nlp_samples else None))
    wall = time.perf_counter() - t0
    distinct = len({inp.sample_token.split("#")[0] for inp in inputs})
    summary = replace(_summarise(rows, names, distinct, cpu, wall), first_refine_s=first_s)
    result = RefineBenchResult(summary, tuple(rows), cfg)
    if out_dir is not None:
        write_refine_bench(result, out_dir)
    return result


# ---------------------------------------------------------------------------------- summary


def _share(flags: Sequence[bool]) -> float:
    return float(np.mean(flags)) if len(flags) else math.nan


def _timing(name: str, ms: Sequence[float], found: Sequence[bool]) -> TimingStats:
    v = np.asarray([x for x in ms if math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return TimingStats(name, 0, math.nan, math.nan, math.nan, math.nan)
    return TimingStats(name, int(v.size), float(np.median(v)), float(np.percentile(v, 95)),
                       float(v.mean()), _share(found))  # fmt: skip


def _ratio(a: TimingStats | None, b: TimingStats | None) -> float:
    if a is None or b is None or not b.median_ms > 0:
        return math.nan
    return a.median_ms / b.median_ms


def _summarise(
    rows: Sequence[RefineBenchSample],
    solvers: Sequence[str],
    distinct: int,
    cpu: int | None,
    wall_s: float,
) -> RefineBenchSummary:
    solved = [r for r in rows if r.found]
    found = [r.found for r in rows]
    timings = [
        _timing("refiner", [r.refine_ms for r in rows], found),
        _timing("refiner.build", [r.build_ms for r in rows], found),
        _timing("refiner.solve", [r.solve_ms for r in rows], found),
    ]
    for name in (BARE_OSQP, *(f"qpsolvers-{s}" for s in solvers), IPOPT):
        runs = [run for r in rows if (run := r.solver(name)) is not None]
        timings.append(_timing(name, [x.ms for x in runs], [x.found for x in runs]))
    nlp = [r.nlp for r in rows if r.nlp is not None]
    if nlp:
        timings.append(_timing("nlp", [x.ms for x in nlp], [x.found for x in nlp]))
    by = {t.name: t for t in timings}
    gaps = np.abs([r.objective_gap for r in solved if math.isfinite(r.objective_gap)])
    share = float((gaps <= BENCH_TARGETS["objective_gap"]).mean()) if gaps.size else math.nan
    nlp_gaps = np.asarray([x.xy_gap_m for x in nlp if math.isfinite(x.xy_gap_m)])
    hard = _share([r.max_hard_row_violation > HARD_TOL for r in solved])
    refiner = by["refiner"]
    ratio_bare = _ratio(refiner, by.get(BARE_OSQP))
    swept_after = _share([r.collision_after.fcl_swept for r in rows])
    unavoidable = _share([r.collision_after.fcl_swept and r.status == STATUS_COLLISION_UNAVOIDABLE
                          for r in rows])  # fmt: skip
    unmarked = _share([r.collision_after.fcl_swept and r.status != STATUS_COLLISION_UNAVOIDABLE
                       for r in rows])  # fmt: skip
    kin_solved = _share([r.kinematic_after for r in solved])
    between = _share([r.between_knot_excess > 0.01 for r in solved])
    rescued = sum(r.rescued_passes for r in rows)
    fallback = 1.0 - _share(found) if rows else math.nan
    measured = {
        "median_ms": refiner.median_ms,
        "p95_ms": refiner.p95_ms,
        "ratio_to_bare_osqp": ratio_bare,
        "fallback_rate": fallback,
        "collision_after": swept_after,
        "collision_unmarked": unmarked,
        "kinematic_after_solved": kin_solved,
        "between_knot_excess_share": between,
        "objective_gap_share": share,
        "hard_violation_after": hard,
    }
    checks = tuple(
        TargetCheck.make(
            name, value, BENCH_TARGETS[name], ">=" if name == "objective_gap_share" else "<="
        )
        for name, value in measured.items()
    )
    return RefineBenchSummary(
        samples=len(rows),
        distinct_records=distinct,
        solved=len(solved),
        fallback_rate=fallback,
        status_counts=dict(Counter(r.status for r in rows).most_common()),
        timings=tuple(timings),
        ratio_to_bare_osqp=ratio_bare,
        ratio_qpsolvers_osqp=_ratio(by.get("qpsolvers-osqp"), refiner),
        ratio_ipopt=_ratio(by.get(IPOPT), refiner),
        objective_gap_samples=int(gaps.size),
        objective_gap_median=float(np.median(gaps)) if gaps.size else math.nan,
        objective_gap_p95=float(np.percentile(gaps, 95)) if gaps.size else math.nan,
        objective_gap_max=float(gaps.max()) if gaps.size else math.nan,
        objective_gap_share=share,
        hard_violation_after=hard,
        kinematic_before=_share([r.kinematic_before for r in rows]),
        kinematic_after=_share([r.kinematic_after for r in rows]),
        kinematic_after_solved=kin_solved,
        collision_sat_before=_share([r.collision_before.sat for r in rows]),
        collision_sat_after=_share([r.collision_after.sat for r in rows]),
        collision_fcl_before=_share([r.collision_before.fcl for r in rows]),
        collision_fcl_after=_share([r.collision_after.fcl for r in rows]),
        collision_fcl_swept_before=_share([r.collision_before.fcl_swept for r in rows]),
        collision_fcl_swept_after=swept_after,
        nlp_samples=len(nlp),
        nlp_found=sum(x.found for x in nlp),
        nlp_xy_gap_median_m=float(np.median(nlp_gaps)) if nlp_gaps.size else math.nan,
        nlp_xy_gap_max_m=float(nlp_gaps.max()) if nlp_gaps.size else math.nan,
        one_pass_share=_share([r.found and r.scp_passes == 1 for r in rows]),
        rescued_sample_share=_share([r.rescued_passes > 0 for r in rows]),
        rescued_pass_share=rescued / max(sum(r.scp_passes for r in rows), 1),
        collision_unavoidable=unavoidable,
        collision_unmarked=unmarked,
        between_knot_excess_max=max((r.between_knot_excess for r in solved), default=math.nan),
        between_knot_excess_share=between,
        checks=checks,
        cpu=cpu,
        wall_s=wall_s,
    )


# ---------------------------------------------------------------------------------- output
