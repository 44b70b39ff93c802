"""What `ppad bench refine` measures: per-sample records, timing stats, targets, the summary."""

from __future__ import annotations

import math
from dataclasses import dataclass

from refine.config import RefineConfig

# issue 4 "Must show" targets
BENCH_TARGETS: dict[str, float] = {  # issue 17's targets (`--samples 300 --cpu 0`)
    "median_ms": 3.0,  # [ms] median per sample, one core
    "p95_ms": 30.0,  # [ms] 95th percentile per sample
    "ratio_to_bare_osqp": 1.5,  # [-] Refiner median / bare osqp median on the final matrices
    "fallback_rate": 0.01,  # [-] share of samples returning the learned plan
    "collision_after": 0.02,  # [-] share colliding after (fcl, continuous), ...
    "collision_unmarked": 0.0,  # ... none of them without the "collision unavoidable" status
    "kinematic_after_solved": 0.0,  # [-] accepted plans past a limit at the knots
    "between_knot_excess_share": 0.0,  # [-] accepted plans > 1% past a limit between knots
    "objective_gap": 0.01,  # [-] relative gap to the ipopt optimum ...
    "objective_gap_share": 0.99,  # ... on at least this share of solved samples
    "hard_violation_after": 0.0,  # [-] share of solved samples violating a hard row (> 1e-3)
}


BARE_OSQP = "osqp-bare"  # SolverRun.name of `bare_osqp_solve`
IPOPT = "ipopt"  # SolverRun.name of `IpoptQpReference`
HARD_TOL = 1e-3  # [row units] a solved sample "violates a hard row" above this
IPOPT_TOL = 1e-10  # [-] ipopt's tol for the exact optimum


@dataclass(frozen=True)
class SolverRun:
    """One solver on one sample's final QP (or the nlp backend on its rows).

    name: "osqp-bare", "qpsolvers-<solver>", "ipopt" or "nlp"; ms: [ms] perf_counter wall
    time of the call (`QpSolve.solve_time_s`); found: the backend's own success flag; status:
    its status string; objective: the full cost 0.5 z'Pz + q'z + cost_constant (the same
    scale as `RefineResult.objective`; NaN without a solution); max_hard_row_violation: [row
    units] of its z on the QP's hard rows (NaN for nlp, whose variables differ); xy_gap_m: [m]
    the largest knot distance of its trajectory from the Refiner's (NaN unless both found).
    """

    name: str
    ms: float
    found: bool
    status: str
    objective: float
    max_hard_row_violation: float
    xy_gap_m: float


@dataclass(frozen=True)
class CollisionFlags:
    """Whether one trajectory overlaps a considered predicted-agent box (modes above the
    score threshold) at a knot of 1..K-1: sat: the Refiner's own SAT check
    (`ViolationReport.collides`, touching is not overlapping); fcl: `fcl.collide` at the
    knots (touching counts); fcl_swept: `fcl.continuousCollide` between consecutive knots of
    1..K-1 or a knot hit (`refine.fcl_check.check_trajectory`)."""

    sat: bool
    fcl: bool
    fcl_swept: bool


@dataclass(frozen=True)
class RefineBenchSample:
    """One bench sample (module docstring).

    refine_ms: [ms] wall time around `Refiner.refine`; build_ms / solve_ms: [ms] its
    `build_time_s` / `solve_time_s`; objective: `RefineResult.objective` (full cost, NaN on
    fallback); objective_gap: [-] (objective - ipopt's) / max(ipopt's, floor), both full
    costs, NaN unless both found; kinematic_before / _after: `kinematics.any_violation` of
    `violations_before` / `violations_after` (non-finite counts as violating); solvers: the
    baselines on `RefineResult.problem` (empty when nothing was built); nlp: the bicycle NLP
    (None when not run on this sample); between_knot_excess: [-] how far the worst kinematic
    quantity of the accepted trajectory, sampled every 10 ms, goes past its limit
    (`refine.between_knots`; NaN on fallback); rescued_passes: passes OSQP stalled on that
    cfg.stall_solver solved (`RefineResult.rescued_passes`).
    """

    sample_token: str
    status: str
    found: bool
    fallback_reason: str | None
    scp_passes: int
    iterations: int
    refine_ms: float
    build_ms: float
    solve_ms: float
    objective: float
    objective_gap: float
    max_hard_row_violation: float
    kinematic_before: bool
    kinematic_after: bool
    collision_before: CollisionFlags
    collision_after: CollisionFlags
    solvers: tuple[SolverRun, ...]
    nlp: SolverRun | None
    between_knot_excess: float = float("nan")
    rescued_passes: int = 0

    def solver(self, name: str) -> SolverRun | None:
        """The run of solver `name` on this sample, None when it did not run."""
        return next((r for r in self.solvers if r.name == name), None)


@dataclass(frozen=True)
class TimingStats:
    """Per-sample wall times of one solver: samples it ran on, median / p95 / mean [ms] and
    the share of those samples on which it reported success (found)."""

    name: str
    samples: int
    median_ms: float
    p95_ms: float
    mean_ms: float
    found_rate: float


@dataclass(frozen=True)
class TargetCheck:
    """One `BENCH_TARGETS` entry: the measured value, the target and whether it holds
    (op "<=": value <= target; ">=": value >= target; NaN never passes)."""

    name: str
    value: float
    target: float
    op: str
    passed: bool

    @staticmethod
    def make(name: str, value: float, target: float, op: str) -> TargetCheck:
        ok = value <= target if op == "<=" else value >= target
        return TargetCheck(name, float(value), float(target), op, bool(ok and math.isfinite(value)))


@dataclass(frozen=True)
class RefineBenchSummary:
    """The aggregates of one bench run; rates are shares in [0, 1].

    timings: "refiner" (plus "refiner.build" / "refiner.solve", its own split), "osqp-bare",
    "qpsolvers-<solver>", "ipopt" and "nlp"; ratio_*: ratios of their medians (Refiner / bare
    osqp; qpsolvers-osqp / Refiner; ipopt / Refiner). fallback_rate: share of samples not
    found; objective_gap_*: |gap| statistics over solved samples with an ipopt optimum,
    objective_gap_share the share of them within BENCH_TARGETS["objective_gap"];
    hard_violation_after: share of solved samples with a hard row violated by > 1e-3;
    kinematic_* / collision_*: shares of all samples whose input plan (before) or returned
    trajectory (after; on fallback the plan again) violate (`CollisionFlags`), *_after_solved
    over solved samples only; nlp_xy_gap_*: [m] distance of the nlp answer from the QP's;
    one_pass_share: share of all samples solved (accepted) in a single SCP pass;
    rescued_sample_share / rescued_pass_share: share of all samples with a pass OSQP stalled
    on that cfg.stall_solver solved, and share of all passes that were;
    collision_unavoidable / collision_unmarked: shares of all samples whose returned
    trajectory collides (fcl, continuous) with the status "collision unavoidable" / any
    other status;
    between_knot_excess_max / _share: over solved samples, the largest `between_knot_excess`
    and the share of them past a limit by more than 1% between the knots.
    """

    samples: int
    distinct_records: int
    solved: int
    fallback_rate: float
    status_counts: dict[str, int]
    timings: tuple[TimingStats, ...]
    ratio_to_bare_osqp: float
    ratio_qpsolvers_osqp: float
    ratio_ipopt: float
    objective_gap_samples: int
    objective_gap_median: float
    objective_gap_p95: float
    objective_gap_max: float
    objective_gap_share: float
    hard_violation_after: float
    kinematic_before: float
    kinematic_after: float
    kinematic_after_solved: float
    collision_sat_before: float
    collision_sat_after: float
    collision_fcl_before: float
    collision_fcl_after: float
    collision_fcl_swept_before: float
    collision_fcl_swept_after: float
    nlp_samples: int
    nlp_found: int
    nlp_xy_gap_median_m: float
    nlp_xy_gap_max_m: float
    one_pass_share: float
    rescued_sample_share: float
    rescued_pass_share: float
    collision_unavoidable: float
    collision_unmarked: float
    between_knot_excess_max: float
    between_knot_excess_share: float
    checks: tuple[TargetCheck, ...]
    cpu: int | None
    wall_s: float
    first_refine_s: float = 0.0  # [s] the untimed warm-up refine (numba kernels load)

    def timing(self, name: str) -> TimingStats | None:
        """The timing row `name`, None when that solver did not run."""
        return next((t for t in self.timings if t.name == name), None)


@dataclass(frozen=True)
class RefineBenchResult:
    """What `run_refine_bench` returns: the summary, every sample, and the config used."""

    summary: RefineBenchSummary
    samples: tuple[RefineBenchSample, ...]
    config: RefineConfig
