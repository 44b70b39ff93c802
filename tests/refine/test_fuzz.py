"""Fuzzing `Refiner.refine` and `RefineInput` (hypothesis, derandomized).

Random plans (speed, turn, noise, jumps), 0..8 agents x 1..6 modes with random scores and
sizes and NaN forecast steps, 0..4 boundary polylines with NaN points. The contract checked on
every result: no exception, a status string, the documented shapes, found iff no fallback
reason, and for found results the QP's hard rows within 1e-3, knot 0 at the ego state and every
kinematic limit met (re-checked here from the returned states).
Structure comes from hypothesis, values from a numpy generator seeded by it (fast examples).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ppad_opt.kinematics import KinematicLimits, check_kinematics, dense_from_states
from refine import RefineConfig, RefineInput, RefineInputError, Refiner, RefineResult
from tests.refine import scenes

CFG = RefineConfig()
K, T = CFG.num_knots, CFG.num_waypoints
FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def check_contract(inp: RefineInput, result: RefineResult, cfg: RefineConfig = CFG) -> None:
    """The documented promises of `Refiner.refine` (module docstring)."""
    assert isinstance(result.status, str) and result.status
    assert result.t_s.shape == (K,)
    for arr in (result.xy, result.velocity_mps, result.accel_mps2):
        assert arr.shape == (K, 2)
    assert result.plan_xy.shape == (T, 2)
    assert result.found == (result.fallback_reason is None)
    if not result.found:
        assert isinstance(result.fallback_reason, str) and result.fallback_reason
        np.testing.assert_array_equal(result.plan_xy, inp.plan_xy)
        return
    for arr in (result.xy, result.velocity_mps, result.accel_mps2):
        assert np.isfinite(arr).all()
    np.testing.assert_array_equal(result.plan_xy, result.xy[5::5])
    assert scenes.hard_row_violation(result) <= 1e-3
    assert scenes.start_error(inp, result, cfg) <= 1e-6
    if cfg.kinematic_fallback:  # accepted = kinematically feasible, re-checked from the states
        dense = dense_from_states(result.xy, result.velocity_mps, result.accel_mps2, cfg.knot_dt_s)
        report = check_kinematics(dense, cfg.limits)
        assert not report.any_violation, {q: v for q, v in report.excess.items() if v > 0}


# --- random inputs


@st.composite
def plans(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(plan (6, 2), ego velocity (2,), ego accel (2,) or None): an arc at a random speed and
    turn rate, with optional waypoint noise and an optional jump from some waypoint on."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    speed = draw(st.sampled_from([0.0, 0.3, 2.0, 5.0, 9.0, 14.0, 20.0]))
    yaw_rate = draw(st.sampled_from([0.0, 0.05, -0.2, 0.6, -1.5]))
    heading = np.pi / 2 + yaw_rate * scenes.T_S
    accel = draw(st.sampled_from([0.0, 1.0, -2.0]))
    dist = np.maximum(speed * scenes.T_S + 0.5 * accel * scenes.T_S**2, 0.0)
    plan = np.stack([np.cos(heading), np.sin(heading)], 1) * dist[:, None]
    if draw(st.booleans()):
        plan += rng.normal(0.0, draw(st.sampled_from([0.05, 0.5, 3.0])), plan.shape)
    if draw(st.booleans()):
        plan[draw(st.integers(0, T - 1)) :] += rng.uniform(-10.0, 10.0, 2)
    v0 = speed * np.array([0.0, 1.0]) + (rng.normal(0.0, 1.0, 2) if draw(st.booleans()) else 0.0)
    a0_noise = draw(st.sampled_from([None, 0.0, 0.3, 2.0]))  # None: no measured a0
    a0 = None if a0_noise is None else np.array([0.0, accel]) + rng.normal(0.0, a0_noise + 1e-9, 2)
    return plan, v0, a0


@st.composite
def agents(draw: st.DrawFn, near_ego: bool = False) -> dict:
    """RefineInput agent fields: 0..8 agents x 1..6 modes, NaN steps, optional current poses."""
    a = draw(st.integers(1 if near_ego else 0, 8))
    m = draw(st.integers(1, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if near_ego:
        start = rng.uniform([-1.5, -1.0], [1.5, 2.5], (a, 1, 1, 2))
    else:
        start = rng.uniform([-20.0, -10.0], [20.0, 45.0], (a, 1, 1, 2))
    vel = rng.uniform(-10.0, 10.0, (a, m, 1, 2)) * rng.integers(0, 2, (a, m, 1, 1))
    xy = start + vel * scenes.T_S[None, None, :, None]
    yaw = rng.uniform(-2 * np.pi, 2 * np.pi, (a, m, 1)) + np.zeros((a, m, T))
    sizes = rng.uniform(0.0, 12.0, (a, 2))
    scores = rng.uniform(0.0, 1.0, (a, m))
    if draw(st.booleans()):  # forecast steps that do not exist
        gone = rng.uniform(size=(a, m, T)) < 0.3
        xy[gone] = np.nan
        yaw[rng.uniform(size=(a, m, T)) < 0.1] = np.nan
        scores[rng.uniform(size=(a, m)) < 0.2] = np.nan
    fields = dict(agent_xy=xy, agent_yaw_rad=yaw, agent_size_lw_m=sizes, agent_scores=scores)
    if draw(st.booleans()):
        fields["agent_current_xy"] = start[:, 0, 0]
        fields["agent_current_yaw_rad"] = yaw[:, 0, 0]
    return fields


@st.composite
def boundaries(draw: st.DrawFn) -> np.ndarray:
    """(B, P, 2) random polylines, B = 0..4, P = 2..6, some points NaN or repeated."""
    b, p = draw(st.integers(0, 4)), draw(st.integers(2, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pts = rng.uniform([-8.0, -10.0], [8.0, 50.0], (b, 1, 2)) + np.cumsum(
        rng.normal(0.0, 6.0, (b, p, 2)), axis=1
    )
    if b and draw(st.booleans()):
        pts[rng.uniform(size=(b, p)) < 0.2] = np.nan
        pts[:, -1] = pts[:, -2]  # a zero-length segment
    return pts


@st.composite
def inputs(draw: st.DrawFn) -> RefineInput:
    """A random valid `RefineInput` (plan, agents, boundaries)."""
    plan, v0, a0 = draw(plans())
    return RefineInput(plan, v0, a0, boundaries_xy=draw(boundaries()), **draw(agents()))


# --- never raises, keeps the contract


@FUZZ
@given(inp=inputs())
def test_random_input_keeps_the_contract(inp: RefineInput):
    """Any valid input: no exception, right shapes, found results within the hard rows."""
    check_contract(inp, Refiner(CFG).refine(inp))


@settings(FUZZ, max_examples=15)
@given(batch=st.lists(inputs(), min_size=3, max_size=3))
def test_warm_refiner_keeps_the_contract(batch: list[RefineInput]):
    """One reused `Refiner` over a sequence of random inputs (warm starts across samples)."""
    warm = Refiner(CFG)
    for inp in batch:
        check_contract(inp, warm.refine(inp))


@FUZZ
@given(
    plan=plans(),
    where=st.sampled_from(["plan_xy", "ego_velocity_mps", "ego_accel_mps2"]),
    index=st.integers(0, 2 * T - 1),
    bad=st.sampled_from([math.nan, math.inf, -math.inf]),
)
def test_non_finite_plan_or_ego_state_is_invalid_input(plan, where, index, bad):
    """A NaN/inf waypoint, ego velocity or acceleration: fallback with status invalid_input."""
    xy, v0, a0 = (np.array(x, dtype=float) for x in (plan[0], plan[1], np.zeros(2)))
    arr = {"plan_xy": xy, "ego_velocity_mps": v0, "ego_accel_mps2": a0}[where]
    arr.reshape(-1)[index % arr.size] = bad
    inp = RefineInput(xy, v0, a0)
    result = Refiner(CFG).refine(inp)
    check_contract(inp, result)
    assert not result.found
    assert result.status == "invalid_input"


@FUZZ
@given(plan=plans(), fields=agents(near_ego=True))
def test_agents_on_top_of_the_ego_keep_the_contract(plan, fields):
    """Agents overlapping the ego footprint at t = 0 (no collision-free answer may exist)."""
    inp = RefineInput(*plan, **fields)
    check_contract(inp, Refiner(CFG).refine(inp))


@FUZZ
@given(
    plan=plans(),
    max_speed=st.sampled_from([0.1, 2.0, 8.0]),
    max_decel=st.sampled_from([0.01, 0.1, 2.0]),
    max_accel=st.sampled_from([0.01, 1.0]),
    max_jerk=st.sampled_from([0.01, 1.0, 8.37]),
)
def test_infeasible_limits_fall_back_or_solve(plan, max_speed, max_decel, max_accel, max_jerk):
    """Limits the ego state cannot meet (e.g. 10 m/s now, 2 m/s allowed, no braking)."""
    limits = KinematicLimits(
        max_speed_mps=max_speed,
        max_decel_mps2=max_decel,
        max_accel_mps2=max_accel,
        max_jerk_mps3=max_jerk,
    )
    inp = RefineInput(*plan)
    cfg = RefineConfig(limits=limits)
    check_contract(inp, Refiner(cfg).refine(inp), cfg)


@pytest.mark.parametrize("a0", [(0.0, 0.0), None, (0.0, -3.0)])
def test_speeding_with_no_brakes_keeps_the_contract(a0):
    """10 m/s with a 2 m/s limit and 0.1 m/s^2 of braking: knot 1 cannot be under 2 m/s."""
    limits = KinematicLimits(max_speed_mps=2.0, max_decel_mps2=0.1)
    plan = scenes.straight(10.0).plan_xy
    inp = RefineInput(plan, [0.0, 10.0], a0)
    cfg = RefineConfig(limits=limits)
    check_contract(inp, Refiner(cfg).refine(inp), cfg)


@pytest.mark.parametrize(
    ("m", "t"), [(1, 0), (1, 6), (3, 6), (6, 2)], ids=["default", "one_mode", "3_modes", "2_steps"]
)
def test_empty_agent_set_is_the_same_as_no_agents(m: int, t: int):
    """A = 0 with any mode / step count gives the no-agent answer."""
    base = scenes.stopped_car_12m_plan_5mps()
    empty = RefineInput(
        base.plan_xy,
        base.ego_velocity_mps,
        base.ego_accel_mps2,
        agent_xy=np.zeros((0, m, t, 2)),
        agent_yaw_rad=np.zeros((0, m, t)),
        agent_size_lw_m=np.zeros((0, 2)),
        agent_scores=np.zeros((0, m)),
    )
    got = Refiner(CFG).refine(empty)
    want = Refiner(CFG).refine(scenes.straight(5.0))
    check_contract(empty, got)
    assert got.found and np.array_equal(got.xy, want.xy)


# --- malformed shapes


def _good() -> dict:
    inp = scenes.pedestrian_crossing_ahead()
    return {
        f: getattr(inp, f)
        for f in (
            "plan_xy",
            "ego_velocity_mps",
            "ego_accel_mps2",
            "agent_xy",
            "agent_yaw_rad",
            "agent_size_lw_m",
            "agent_scores",
            "agent_current_xy",
            "agent_current_yaw_rad",
            "boundaries_xy",
        )
    }


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("plan_xy", np.zeros((6, 3))),
        ("plan_xy", np.zeros(12)),
        ("plan_xy", np.zeros((0, 2))),
        ("ego_velocity_mps", np.zeros(3)),
        ("ego_accel_mps2", np.zeros((2, 1))),
        ("agent_xy", np.zeros((1, 1, 6))),
        ("agent_xy", np.zeros((1, 1, 5, 2))),
        ("agent_yaw_rad", np.zeros((1, 2, 6))),
        ("agent_size_lw_m", np.zeros((2, 2))),
        ("agent_scores", np.zeros((1, 3))),
        ("agent_current_xy", np.zeros((1, 3))),
        ("agent_current_yaw_rad", np.zeros(2)),
        ("boundaries_xy", np.zeros((2, 1, 2))),
        ("boundaries_xy", np.zeros((2, 3))),
        ("plan_xy", [["a", "b"]] * 6),
    ],
)
def test_wrong_shape_raises_refine_input_error_naming_the_field(field: str, bad):
    """Construction fails with RefineInputError whose message names the field."""
    with pytest.raises(RefineInputError, match=f"RefineInput.{field}"):
        RefineInput(**{**_good(), field: bad})


def test_plan_of_the_wrong_length_raises_refine_input_error():
    """5 waypoints for a 6-waypoint config: `refine` raises RefineInputError naming plan_xy."""
    inp = RefineInput(np.zeros((5, 2)), [0.0, 0.0])
    with pytest.raises(RefineInputError, match="plan_xy"):
        Refiner(CFG).refine(inp)
