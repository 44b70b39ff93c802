"""The other solvers of the refinement QP (refine/backends/): bare OSQP, qpsolvers, ipopt, nlp.

On small named scenes (tests/refine/scenes.py) the Refiner's answer, a fresh OSQP solve of
the same matrices, qpsolvers' OSQP and the ipopt reference agree in the full cost (within 1%)
and in the knot positions (within a few cm); the qpsolvers conversion keeps every row; the
bicycle NLP solves easy cases inside the kinematic limits.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from refine import (
    RefineConfig,
    RefineConfigError,
    RefineProblem,
    Refiner,
    RefineResult,
    build_problem,
    make_refiner,
)
from refine.backends.casadi_nlp import NlpSolver
from refine.backends.ipopt_reference import IpoptQpReference
from refine.backends.qp_solve import QpSolve, bare_osqp_solve, full_hessian, osqp_settings
from refine.backends.qpsolvers_backend import (
    QpsolversRefiner,
    available_qp_solvers,
    solve_with_qpsolvers,
    to_qpsolvers_problem,
)
from tests.refine import scenes

# one SCP pass: the Refiner then solves exactly build_problem(inp, CFG); no OSQP time limit,
# so a loaded test machine cannot turn a solve into a fallback
# one QP, returned whatever the re-check says: the backends are compared on the same problem
CFG = replace(RefineConfig(), scp_passes=1, time_limit_s=0.0, kinematic_fallback=False)
NAMED = (
    "straight_5mps_no_agents",
    "stopped_car_20m_plan_8mps",
    "pedestrian_crossing_ahead",
    "lateral_jump_8m_at_1p5s",
    "oncoming_car_two_modes",
)
XY_TOL_M = 0.03  # [m] "a few cm"
OBJ_RTOL = 0.01  # [-] 1% of the full cost
OBJ_FLOOR = 1e-3  # cost units: the gap of a zero optimum is absolute


@pytest.fixture(scope="module")
def ipopt() -> IpoptQpReference:
    return IpoptQpReference(tol=1e-10)


@pytest.fixture(scope="module")
def nlp() -> NlpSolver:
    return NlpSolver(CFG)


def _xy(problem: RefineProblem, z: np.ndarray) -> np.ndarray:
    """(K, 2) [m] knot positions of a solution z (n,)."""
    return z[problem.layout.p].T


def _assert_same_answer(name: str, problem: RefineProblem, result: RefineResult, other: QpSolve):
    assert other.found, f"{name}: {other.solver} status {other.status!r}"
    full = other.objective + problem.cost_constant
    gap = abs(result.objective - full) / max(abs(full), OBJ_FLOOR)
    assert gap <= OBJ_RTOL, f"{name}: {other.solver} cost {full} vs Refiner {result.objective}"
    dist = np.hypot(*(_xy(problem, other.z) - result.xy).T).max()
    assert dist <= XY_TOL_M, f"{name}: {other.solver} is {dist:.3f} m from the Refiner"
    assert other.max_hard_row_violation <= 1e-3
    assert other.solve_time_s > 0


@pytest.mark.parametrize("name", NAMED)
def test_refiner_bare_osqp_qpsolvers_and_ipopt_agree(name: str, ipopt: IpoptQpReference):
    inp = getattr(scenes, name)()
    problem = build_problem(inp, CFG)
    result = Refiner(CFG).refine(inp)
    assert result.found, f"{name}: {result.status} ({result.fallback_reason})"
    assert result.problem is not None
    np.testing.assert_array_equal(result.problem.A_data, problem.A_data)
    np.testing.assert_array_equal(result.problem.l, problem.l)
    for other in (bare_osqp_solve(problem, CFG), solve_with_qpsolvers(problem, "osqp", CFG),
                  solve_with_qpsolvers(problem, "piqp", CFG), ipopt.solve(problem)):  # fmt: skip
        _assert_same_answer(name, problem, result, other)


def test_bare_osqp_takes_a_warm_start_and_names_itself():
    problem = build_problem(scenes.stopped_car_20m_plan_8mps(), CFG)
    cold = bare_osqp_solve(problem, CFG)
    warm = bare_osqp_solve(problem, CFG, warm_x=cold.z)
    assert cold.solver == warm.solver == "osqp" and cold.found and warm.found
    # the same optimum to OSQP's own relative tolerance
    assert warm.objective == pytest.approx(cold.objective, rel=CFG.eps_rel)


def test_osqp_settings_without_a_time_limit_are_accepted_by_osqp():
    """time_limit_s = 0 means none; osqp >= 1.0 rejects a time_limit <= 0 at setup."""
    assert osqp_settings(CFG)["time_limit"] > 1e6
    assert osqp_settings(replace(CFG, time_limit_s=0.05))["time_limit"] == 0.05


def test_to_qpsolvers_problem_keeps_equalities_and_both_sides_of_inequalities():
    problem = build_problem(scenes.oncoming_car_two_modes(), CFG)
    lo, hi = problem.l, problem.u
    eq = np.isfinite(lo) & (lo == hi)
    lower, upper = np.isfinite(lo) & ~eq, np.isfinite(hi) & ~eq
    assert eq.any() and (lower & upper).any() and (~np.isfinite(lo) & ~np.isfinite(hi)).any()
    qp = to_qpsolvers_problem(problem)
    assert qp.A.shape[0] == eq.sum() and qp.G.shape[0] == lower.sum() + upper.sum()
    assert qp.lb is None and qp.ub is None
    assert (qp.P != qp.P.T).nnz == 0
    np.testing.assert_allclose(qp.P.toarray(), full_hessian(problem.P).toarray())
    rng = np.random.default_rng(0)
    for _ in range(5):
        z = rng.normal(scale=3.0, size=problem.layout.n)
        # same cost
        cost = 0.5 * z @ (qp.P @ z) + qp.q @ z
        assert cost == pytest.approx(problem.objective(z), rel=1e-9)
        # same feasibility: every row violation of l <= Az <= u appears as G/h or A/b residual
        viol = np.concatenate([np.maximum(qp.G @ z - qp.h, 0.0), np.abs(qp.A @ z - qp.b)])
        want = problem.row_violation(z)
        assert viol.max() == pytest.approx(want[np.isfinite(want)].max(), rel=1e-12)
        assert np.sort(viol[viol > 0]) == pytest.approx(np.sort(want[want > 0]), rel=1e-12)


def test_qpsolvers_refiner_returns_a_refine_result_like_the_refiner():
    inp = scenes.pedestrian_crossing_ahead()
    res = QpsolversRefiner(CFG, solver="osqp").refine(inp)
    ref = Refiner(CFG).refine(inp)
    assert isinstance(res, RefineResult) and res.found and res.fallback_reason is None
    assert res.xy.shape == (CFG.num_knots, 2) and res.plan_xy.shape == (6, 2)
    assert np.hypot(*(res.xy - ref.xy).T).max() <= XY_TOL_M
    assert res.objective == pytest.approx(ref.objective, rel=OBJ_RTOL)


def test_piqp_is_a_solver_choice_of_the_qpsolvers_backend():
    """piqp (a dependency) through `RefineConfig(backend="qpsolvers", qp_solver="piqp")`: the
    Refiner's answer on a named scene (OSQP stays the default backend)."""
    assert "piqp" in available_qp_solvers()
    assert RefineConfig().backend == "osqp"
    inp = scenes.pedestrian_crossing_ahead()
    cfg = replace(CFG, backend="qpsolvers", qp_solver="piqp")
    res = make_refiner(cfg).refine(inp)
    ref = Refiner(CFG).refine(inp)
    assert res.found, (res.status, res.fallback_reason)
    assert np.hypot(*(res.xy - ref.xy).T).max() <= XY_TOL_M
    assert res.objective == pytest.approx(ref.objective, rel=OBJ_RTOL)


def test_unknown_qpsolvers_solver_is_a_config_error_naming_it():
    assert "osqp" in available_qp_solvers()
    with pytest.raises(RefineConfigError, match="no-such-solver"):
        QpsolversRefiner(CFG, solver="no-such-solver")
    problem = build_problem(scenes.straight_5mps_no_agents(), CFG)
    with pytest.raises(RefineConfigError, match="no-such-solver"):
        solve_with_qpsolvers(problem, "no-such-solver", CFG)


def _assert_within_limits(sol, cfg: RefineConfig, tol: float = 1e-6) -> None:
    lim = cfg.limits
    assert sol.found, sol.status
    assert np.isfinite(sol.xy).all()
    assert sol.speed.min() >= -tol and sol.speed.max() <= lim.max_speed_mps + tol
    assert sol.lon_accel[1:].min() >= -lim.max_decel_mps2 - tol
    assert sol.lon_accel[1:].max() <= lim.max_accel_mps2 + tol
    assert np.abs(sol.curvature[1:]).max() <= lim.max_curvature_per_m + tol


def test_nlp_tracks_a_straight_line_exactly(nlp: NlpSolver):
    inp = scenes.straight_5mps_no_agents()
    problem = build_problem(inp, CFG)
    sol = nlp.solve(problem, inp.ego_accel_mps2)
    _assert_within_limits(sol, CFG)
    np.testing.assert_allclose(sol.xy[5::5], inp.plan_xy, atol=1e-3)
    np.testing.assert_allclose(sol.speed, 5.0, atol=1e-3)
    # objective excludes the constant tracking term, like RefineProblem.objective; ipopt (tol
    # 1e-6) keeps each slack ~1e-6 inside its bound, each costing w_slack_linear (300) per metre
    assert sol.objective + problem.cost_constant == pytest.approx(0.0, abs=1e-3)
    assert sol.solve_time_s > 0


def test_nlp_stops_for_a_stopped_car_within_the_limits(nlp: NlpSolver):
    """8 m/s towards a car standing 20 m ahead: brakes (within max decel), never reverses,
    ends clear of the car, and lands near the QP answer."""
    inp = scenes.stopped_car_20m_plan_8mps()
    problem = build_problem(inp, CFG)
    sol = nlp.solve(problem, inp.ego_accel_mps2)
    _assert_within_limits(sol, CFG)
    assert sol.speed[-1] < 4.0 and sol.lon_accel.min() < -1.0
    assert scenes.overlap_knots(sol.xy, sol.velocity, inp) == 0
    qp = Refiner(CFG).refine(inp)
    assert np.hypot(*(sol.xy - qp.xy).T).max() < 0.5


def test_nlp_keeps_a_standing_ego_still(nlp: NlpSolver):
    inp = scenes.standing_still()
    sol = nlp.solve(build_problem(inp, CFG), inp.ego_accel_mps2)
    _assert_within_limits(sol, CFG)
    assert np.abs(sol.xy).max() < 0.01 and np.abs(sol.speed).max() < 0.01
