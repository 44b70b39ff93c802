"""A pass OSQP stalls on goes to the interior-point `stall_solver` (issue 17: the p95 came
from passes ADMM needed thousands of iterations for).

Named scene: the stopped car 12 m ahead of a 5 m/s plan (the refiner brakes clear of it). With
`max_iter: 5` OSQP cannot finish any pass: piqp solves each one, the answer is accepted, meets
every limit and clears the car, and `rescued_passes` counts them. With `stall_solver: none`
the same cap is a fallback with OSQP's status. A solver that is not installed is refused when
the refiner is made, naming the field.
"""

from __future__ import annotations

import numpy as np
import pytest

from refine import RefineConfig, RefineConfigError, Refiner
from refine.problem import build_problem
from tests.refine import scenes


def test_a_pass_osqp_cannot_finish_is_solved_by_the_stall_solver() -> None:
    inp = scenes.stopped_car_12m_plan_5mps()
    res = Refiner(RefineConfig(max_iter=5)).refine(inp)
    assert res.found and res.status == "solved", (res.status, res.fallback_reason)
    assert res.rescued_passes >= 1
    assert res.rescued_passes <= res.scp_passes
    assert not res.violations_after.kinematics.any_violation
    assert res.violations_after.collision_knots == 0
    assert scenes.overlap_knots(res.xy, res.velocity_mps, inp) == 0  # independent check
    assert res.max_hard_row_violation <= RefineConfig().accept_tolerance
    # the same answer as OSQP given all the iterations it needs, to the solvers' tolerance
    full = Refiner(RefineConfig()).refine(inp)
    assert full.found and full.rescued_passes == 0
    assert np.abs(res.xy - full.xy).max() < 0.05


def test_without_a_stall_solver_the_cap_is_a_fallback_with_osqps_status() -> None:
    res = Refiner(RefineConfig(max_iter=5, stall_solver="none")).refine(
        scenes.stopped_car_12m_plan_5mps()
    )
    assert not res.found and res.rescued_passes == 0
    assert res.status in {"maximum iterations reached", "solved inaccurate"}, res.status
    assert res.fallback_reason


def test_an_answer_osqp_solves_is_not_handed_over() -> None:
    """The learned plan of a clear straight road: one OSQP pass, no rescue."""
    res = Refiner(RefineConfig()).refine(scenes.straight_5mps_no_agents())
    assert res.found and res.scp_passes == 1 and res.rescued_passes == 0


def test_a_stall_solver_that_is_not_installed_is_refused_naming_the_field() -> None:
    with pytest.raises(RefineConfigError, match=r"RefineConfig\.stall_solver"):
        Refiner(RefineConfig(stall_solver="no-such-solver"))


def test_the_rescued_answer_holds_the_hard_rows_of_its_problem() -> None:
    """The rescue's answer is checked against the QP it solves (the same `accept_tolerance`
    as an OSQP answer), on the first-pass problem of the scene."""
    from refine.osqp_workspace import rescue

    cfg = RefineConfig()
    prob = build_problem(scenes.stopped_car_12m_plan_5mps(), cfg)
    z = rescue(prob, cfg)
    assert z is not None and z.shape == (prob.layout.n,)
    assert prob.max_hard_row_violation(z) <= cfg.accept_tolerance
