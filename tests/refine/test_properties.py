"""Refinement properties on tiny named scenes (issue 4 "Must show"; scenes in `scenes.py`).

Each property is checked independently of `refine`'s own reports where possible: kinematics
re-derived from the returned states, collisions by SAT against the stopped box, hard rows
recomputed from the returned QP with the variables rebuilt from the returned arrays.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from ppad_opt.kinematics import check_kinematics, densify
from refine import RefineConfig, RefineInput, Refiner, RefineResult
from tests.refine import scenes

CFG = RefineConfig()
ALL = scenes.VARIED_SCENES


@functools.cache
def refined(name: str) -> tuple[RefineInput, RefineResult]:
    """Scene `name` and its result from a fresh default `Refiner` (cached per session)."""
    inp = ALL[name]()
    return inp, Refiner(CFG).refine(inp)


def solved(name: str) -> tuple[RefineInput, RefineResult]:
    """`refined(name)`, skipping the test when the refiner fell back (no solution to check)."""
    inp, result = refined(name)
    if not result.found:
        pytest.skip(f"{name}: fell back ({result.fallback_reason})")
    return inp, result


# --- 1. a plan that already satisfies everything comes back unchanged


@pytest.mark.parametrize("name", sorted(scenes.FEASIBLE_SCENES))
def test_feasible_plan_comes_back_within_1cm(name: str):
    """Within every limit and clear of agents and curbs: refined = densified plan +- 1 cm."""
    inp, result = refined(name)
    reference = densify(inp.plan_xy, inp.ego_velocity_mps, CFG.plan_dt_s, CFG.knot_dt_s)
    assert not check_kinematics(reference, CFG.limits).any_violation  # the scene is feasible
    assert not result.violations_before.any_violation
    assert result.found, result.fallback_reason
    assert np.abs(result.xy - reference.xy).max() <= 0.01
    assert np.abs(result.plan_xy - inp.plan_xy).max() <= 0.01


def test_standing_still_stays_at_the_origin():
    """0 m/s with every waypoint at the origin: every knot at rest at (0, 0)."""
    _, result = refined("standing_still")
    assert result.found
    for arr in (result.xy, result.velocity_mps, result.accel_mps2):
        assert np.abs(arr).max() <= 1e-6


# --- 2. solved results satisfy every hard row


@pytest.mark.parametrize("name", sorted(ALL))
def test_solved_result_satisfies_every_hard_row(name: str):
    """Hard rows of the returned QP, on the returned states, hold within 1e-3 row units."""
    _, result = solved(name)
    assert scenes.hard_row_violation(result) <= 1e-3
    assert result.max_hard_row_violation <= 1e-3


def test_every_varied_scene_is_solved():
    """Every named scene has a feasible answer, so none falls back."""
    fell_back = {n: refined(n)[1].fallback_reason for n in ALL if not refined(n)[1].found}
    assert not fell_back


# --- 3. driving through a stopped car is braked or steered clear


@pytest.mark.parametrize("name", sorted(scenes.STOPPED_CAR_SCENES))
def test_plan_through_stopped_car_is_braked_or_steered_clear(name: str):
    """The input plan overlaps the box; the refined trajectory overlaps it at no knot."""
    inp, result = refined(name)
    reference = densify(inp.plan_xy, inp.ego_velocity_mps, CFG.plan_dt_s, CFG.knot_dt_s)
    assert scenes.overlap_knots(reference.xy, reference.velocity, inp) > 0
    assert result.found, result.fallback_reason
    assert scenes.overlap_knots(result.xy, result.velocity_mps, inp) == 0
    assert result.violations_after.collision_knots == 0  # refine's report agrees


def test_braking_for_stopped_car_stays_behind_it():
    """Braking for the car at 12 m never passes it: the footprint front stays behind 9.75 m."""
    _, result = refined("stopped_car_12m_plan_5mps")
    assert result.found
    front = result.xy[:, 1] + scenes.EGO_AHEAD_M + 0.5 * scenes.EGO_LENGTH_M
    assert front.max() < 12.0 - 0.5 * scenes.CAR_LW_M[0]
    assert (result.velocity_mps[:, 1] >= -1e-3).all()  # no reversing


def test_swerve_past_parked_car_goes_left():
    """The car 1.8 m right overlaps by 0.075 m: passing it means moving left (x < 0)."""
    _, result = refined("parked_car_1p8m_right_plan_5mps")
    assert result.found
    reach = 0.5 * (scenes.CAR_LW_M[0] + scenes.EGO_LENGTH_M)  # longitudinal overlap
    at_car = np.abs(result.xy[:, 1] + scenes.EGO_AHEAD_M - 12.0) < reach
    assert result.xy[at_car, 0].max() < 1.8 - 0.95 - 0.5 * scenes.EGO_WIDTH_M


# --- 4. impossible jumps are made feasible


@pytest.mark.parametrize("name", sorted(scenes.JUMP_SCENES))
def test_impossible_jump_is_made_kinematically_feasible(name: str):
    """The densified plan breaks limits; the refined states (re-derived) break none."""
    inp, result = refined(name)
    reference = densify(inp.plan_xy, inp.ego_velocity_mps, CFG.plan_dt_s, CFG.knot_dt_s)
    assert check_kinematics(reference, CFG.limits).any_violation
    assert result.found, result.fallback_reason
    after = check_kinematics(scenes.states_dense(result), CFG.limits)
    assert not after.any_violation, {q: e for q, e in after.excess.items() if e > 0}
    kin = result.violations_after.kinematics
    assert kin is not None and not kin.any_violation


def test_lateral_jump_is_followed_towards_the_shifted_waypoints():
    """The refined plan still heads for the waypoints 8 m right, not straight on."""
    _, result = refined("lateral_jump_8m_at_1p5s")
    assert result.found
    assert result.plan_xy[-1, 0] > 4.0
    assert np.all(np.diff(result.plan_xy[:, 0]) > -1e-3)


# --- 5. the refined plan starts at the current ego state


@pytest.mark.parametrize("name", sorted(ALL))
def test_solved_result_starts_at_the_ego_state(name: str):
    """xy[0] = (0, 0), velocity[0] = ego velocity, accel[0] = the ego accel (0 if None) as far
    as the car can do it (`scenes.possible_accel`: a car at rest does not brake), to 1e-6."""
    inp, result = solved(name)
    assert scenes.start_error(inp, result) <= 1e-6


# --- 6. determinism


@pytest.mark.parametrize("name", sorted(ALL))
def test_same_input_through_fresh_refiners_is_identical(name: str):
    """Two fresh `Refiner`s on the same input give bit-identical results."""
    a, b = (Refiner(CFG).refine(ALL[name]()) for _ in range(2))
    for field in ("xy", "velocity_mps", "accel_mps2", "plan_xy"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert (a.found, a.status, a.pass_statuses) == (b.found, b.status, b.pass_statuses)
    assert np.array_equal(a.objective, b.objective, equal_nan=True)


def test_warm_refiner_matches_fresh_ones():
    """One `Refiner` reused over every scene (twice) answers as fresh ones do, bit for bit: a
    result depends on its input only, not on the samples solved before it (a closed loop
    drives its scenarios on whichever worker is free, after any others)."""
    warm = Refiner(CFG)
    for name in [*sorted(ALL), *sorted(ALL)]:
        inp, fresh = refined(name)
        got = warm.refine(inp)
        for field in ("xy", "velocity_mps", "accel_mps2", "plan_xy"):
            assert np.array_equal(getattr(got, field), getattr(fresh, field)), (name, field)
        assert (got.found, got.status, got.pass_statuses) == (
            fresh.found, fresh.status, fresh.pass_statuses), name  # fmt: skip
