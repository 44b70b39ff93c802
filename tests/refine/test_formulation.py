"""The formulation defects of issue 17, each shown on a named scene whose answer follows by hand.

Planning frame: x right, y forward [m]; the ego at (0, 0) heading +y. Every check recomputes
what it asserts from the result arrays (positions, velocities, accelerations at the knots),
never from the refiner's own report; where a defect made the old refiner fall back or collide,
the docstring says what it did (measured on the parent commit).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ppad_opt.boxes import rect_corners, sat_overlap
from refine import RefineConfig, RefineInput, Refiner
from refine.agents import select_slots
from refine.between_knots import between_knot_excess
from refine.boundary_rows import fill_boundary_rows
from refine.layout import layout_for
from refine.problem import build_problem, first_linearisation, prepare_sample, relinearise
from refine.reference import frames
from refine.result import LazyReport
from tests.refine import scenes

T_S = scenes.T_S
CFG = RefineConfig()


def _box_track(center_xy: np.ndarray, yaw: float) -> dict:
    """RefineInput agent fields of one car (4.5 x 1.9 m) at `center_xy` (6, 2) [m] at the
    waypoint times, its current pose extrapolated back linearly, one mode with score 1."""
    current = 2.0 * center_xy[0] - center_xy[1]
    return dict(
        agent_xy=center_xy[None, None],
        agent_yaw_rad=np.full((1, 1, 6), yaw),
        agent_size_lw_m=[list(scenes.CAR_LW_M)],
        agent_scores=[[1.0]],
        agent_current_xy=[current],
        agent_current_yaw_rad=[yaw],
    )


def _stack(*agents: dict) -> dict:
    """Agent fields of several one-mode agents."""
    return {
        key: np.concatenate([np.asarray(a[key], dtype=float) for a in agents]) for key in agents[0]
    }


def _overlap_knots(res, center: np.ndarray, yaw: np.ndarray) -> list[int]:
    """Knots where the ego footprint (centre 0.5 m ahead along the velocity, +y when slower
    than 0.5 m/s) overlaps a 4.5 x 1.9 m box at `center` (K, 2) / `yaw` (K,)."""
    heading = scenes.held_heading(res.velocity_mps)
    ahead = scenes.EGO_AHEAD_M * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    ego = rect_corners(res.xy + ahead, scenes.EGO_LENGTH_M, scenes.EGO_WIDTH_M, heading)
    box = rect_corners(center, *scenes.CAR_LW_M, yaw)
    return np.nonzero(sat_overlap(ego, box) > 0)[0].tolist()


def _curvature(res, min_speed_mps: float = 0.1) -> np.ndarray:
    """(K,) |kappa| [1/m] of the result's knot states, 0 below `min_speed_mps`."""
    v, a = res.velocity_mps, res.accel_mps2
    speed = np.hypot(v[:, 0], v[:, 1])
    cross = np.abs(v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0])
    return np.where(speed >= min_speed_mps, cross / np.maximum(speed, 1e-9) ** 3, 0.0)


def _first_jerk(res) -> float:
    return float(np.hypot(*(res.accel_mps2[1] - res.accel_mps2[0])) / 0.1)


# --- defect 1: collision slots follow the answer


def crossing_car_behind_a_braking_stop() -> RefineInput:
    """5 m/s straight at car A stopped 16 m ahead; car P parked beside the lane at (3.3, 2);
    car B crossing left to right at 6 m/s along y = 8, at x = 0 at t = 2.7 s. The plan
    (5 m/s on) hits A only: it is past B's lane (footprint rear 9 m at 2.1 s) before B
    arrives (its side reaches the footprint at 2.17 s). A braking stop for A is later in B's
    lane, so the answer must stop before y = 4.5 (B passes in front). With 2 slots the pass
    along the plan takes A and P (nearest), not B."""
    a = _box_track(np.tile([0.0, 16.0], (6, 1)), np.pi / 2)
    p = _box_track(np.tile([3.3, 2.0], (6, 1)), np.pi / 2)
    b = _box_track(np.stack([6.0 * (T_S - 2.7), np.full(6, 8.0)], axis=1), 0.0)
    return scenes.straight(5.0, sample_token="crossing_car_behind_a_braking_stop",
                           **_stack(a, p, b))  # fmt: skip


def test_slots_are_chosen_again_along_each_answer() -> None:
    """The first pass's slots (along the plan) are A and P; its answer stops for A in B's
    path. The next pass gives B a slot (the pairs an answer ran into come first) and the
    final answer is clear of all three cars (independent SAT at every knot)."""
    inp, cfg = crossing_car_behind_a_braking_stop(), replace(CFG, collision_slots=2)
    prep = prepare_sample(inp, cfg)
    lin = first_linearisation(prep)
    t, _ = frames(np.full(cfg.num_knots, np.pi / 2))
    first, _ = select_slots(prep.agents, lin.xy + cfg.ego_center_ahead_m * t, cfg)
    assert sorted(first.tolist()) == [0, 1]  # A and P along the plan, not B
    alone = replace(cfg, scp_passes=1, kinematic_fallback=False, escape_passes=0)
    one = Refiner(alone).refine(inp)
    b_center = np.stack([6.0 * (one.t_s - 2.7), np.full(one.t_s.shape, 8.0)], axis=1)
    assert _overlap_knots(one, b_center, np.zeros(cfg.num_knots))  # pass 1 runs into B
    res = Refiner(cfg).refine(inp)
    assert res.status == "solved" and res.scp_passes > 1
    assert 2 in res.problem.slot_agent.tolist()
    t_s = res.t_s
    assert not _overlap_knots(res, b_center, np.zeros(cfg.num_knots))
    assert not _overlap_knots(res, np.tile([0.0, 16.0], (31, 1)), np.full(31, np.pi / 2))
    assert not _overlap_knots(res, np.tile([3.3, 2.0], (31, 1)), np.full(31, np.pi / 2))
    assert t_s.shape == (31,)


def test_pairs_an_answer_overlapped_get_slots_first() -> None:
    """`select_slots` with a priority mask: the prioritised far pair is slotted even when
    nearer pairs fill every slot."""
    inp = crossing_car_behind_a_braking_stop()
    prep = prepare_sample(inp, CFG)
    cfg = replace(CFG, collision_slots=1)
    ego = first_linearisation(prep).xy
    near, _ = select_slots(prep.agents, ego, cfg)
    priority = np.zeros((3, 1), dtype=bool)
    priority[2, 0] = True
    chosen, _ = select_slots(prep.agents, ego, cfg, priority)
    assert near.tolist() != [2] and chosen.tolist() == [2]


# --- defect 2: one slack per slot and knot


def slower_car_overlapping_the_ego_5mps() -> RefineInput:
    """5 m/s straight; a car centred 3 m ahead moving at 4 m/s: its rear (0.75 + 4 t) is
    behind the footprint front (2.54 m + margin) at first, so the first knots cannot clear
    it; braking at 4 m/s^2 opens the gap 2 t^2 - t - 2.1 > 0 from about 1.3 s on."""
    car = _box_track(np.stack([np.zeros(6), 3.0 + 4.0 * T_S], axis=1), np.pi / 2)
    car["agent_current_xy"] = [[0.0, 3.0]]
    return scenes.straight(5.0, sample_token="slower_car_overlapping_the_ego_5mps", **car)


def test_a_knot_that_needs_slack_relaxes_only_itself() -> None:
    """With one slack per slot (shared by all 30 knots) the old refiner overlapped the car at
    all 31 knots (the slack sized for knot 1 relaxed the rest for free). Now the overlap
    ends where braking can clear it, and the later knots stay clear."""
    inp = slower_car_overlapping_the_ego_5mps()
    res = Refiner(CFG).refine(inp)
    car = np.stack([np.zeros(31), 3.0 + 4.0 * res.t_s], axis=1)
    hit = _overlap_knots(res, car, np.full(31, np.pi / 2))
    assert hit and hit == list(range(hit[-1] + 1))  # the early knots only
    assert hit[-1] <= 20 and res.found
    assert res.status == "collision unavoidable"  # every escape starts inside the car


# --- defect 3: the best feasible pass is kept


def test_the_best_kinematically_feasible_pass_is_returned(monkeypatch) -> None:
    """Passes whose checks read: feasible with 3 collision knots, infeasible with 0, feasible
    with 5, infeasible, ...: the first one comes back (fewest collisions among the feasible
    passes), not the last accepted one, not the escape passes' and not a fallback."""
    from refine import solver as solver_mod

    inp = scenes.straight_5mps_no_agents()
    refiner = Refiner(CFG)
    plan = iter([(3, False), (0, True), (5, False), (0, True), (5, False), (0, True)] * 2)
    real = solver_mod.check_pass
    seen: list[int] = []

    def scripted(prob, z, status, status_val, before, agents, inp_, cfg):
        step, why = real(prob, z, status, status_val, before, agents, inp_, cfg)
        knots, broken = next(plan)
        report = replace(step.report, collision_knots=knots,
                         colliding_pairs=np.ones((0, 1), dtype=bool))  # fmt: skip
        if broken:
            kin = report.kinematics
            kin = replace(kin, violating_knots={**kin.violating_knots, "jerk": 1})
            report = replace(report, kinematics=kin)
        seen.append(knots)
        return replace(step, report=report), why

    monkeypatch.setattr(solver_mod, "check_pass", scripted)
    res = refiner.refine(inp)
    assert res.found and res.violations_after.collision_knots == 3
    assert len(seen) == res.scp_passes == 3 + CFG.escape_passes  # SCP stalls, then escapes


# --- defect 4: the first jerk row is hard, the pinned a_0 is one the car can have


def test_a_noisy_lateral_a0_is_clipped_not_a_fallback() -> None:
    """5 m/s straight with a measured lateral a_0 = 6 m/s^2 (past every lateral limit). The
    old refiner's softened first jerk took 36 m/s^3 and every pass failed the re-check (a
    fallback after 8 passes). Now a_0's lateral part is clipped to what the yaw-rate limit
    allows at 5 m/s and the plan is solved in one pass, its first jerk within the limit."""
    inp = RefineInput(scenes._xy(0.0, 5.0 * T_S), [0.0, 5.0], [6.0, 0.0])
    res = Refiner(CFG).refine(inp)
    assert res.found and res.scp_passes == 1
    assert abs(res.accel_mps2[0, 0]) <= 0.97 * 0.95 * 5.0 + 1e-9
    assert _first_jerk(res) <= CFG.limits.max_jerk_mps3
    assert scenes.start_error(inp, res) <= 1e-6


def test_hard_braking_at_a_crawl_is_released_within_the_jerk_limit() -> None:
    """0.5 m/s with a measured a_0 = -4 m/s^2: a jerk-limited release from -4 loses 1 m/s, more
    than the car has, so the pinned a_0 is the braking a release can end at standstill
    (a^2 / 2j <= v). The old refiner fell back after 8 passes (first jerk 21 m/s^3)."""
    inp = RefineInput(np.tile([0.0, 0.3], (6, 1)), [0.0, 0.5], [0.0, -4.0])
    res = Refiner(CFG).refine(inp)
    assert res.found and res.scp_passes == 1
    assert _first_jerk(res) <= CFG.limits.max_jerk_mps3
    assert np.hypot(*res.velocity_mps.T).min() >= 0.0 and res.velocity_mps[:, 1].min() >= -1e-6
    assert res.accel_mps2[0, 1] == pytest.approx(scenes.possible_accel(inp, CFG.limits, 0.03)[1])


# --- defect 5: the no-reversing row points where the car can go


def test_a_first_waypoint_behind_a_slow_ego_is_no_infeasible_row() -> None:
    """1 m/s forward; the plan's first waypoint 0.2 m behind, then creeping forward. The old
    first pass bounded the speed along the plan's backward heading at knot 1: primal
    infeasible, a fallback. The heading is now limited to what the car can turn to."""
    plan = np.array([[0.0, -0.2], [0.0, 0.3], [0.0, 0.8], [0.0, 1.3], [0.0, 1.8], [0.0, 2.3]])
    res = Refiner(CFG).refine(RefineInput(plan, [0.0, 1.0], [0.0, 0.0]))
    assert res.found and res.status == "solved"
    assert res.velocity_mps[:, 1].min() >= -1e-6  # never backwards


# --- defect 6: the yaw-rate rows are exact


@pytest.mark.parametrize(("radius_m", "speed_mps", "accel_mps2"),
                         [(5.0, 5.0, -1.0), (4.0, 5.5, -2.0), (6.0, 6.0, -2.5)])  # fmt: skip
def test_a_braking_turn_meets_the_yaw_rate_limit_in_the_first_pass(
    radius_m: float, speed_mps: float, accel_mps2: float
) -> None:
    """Circles past the yaw-rate limit (v / r >= 1 rad/s) while braking: the old first pass
    bounded a_lat at the plan's speed and reached 1.06 - 1.63 rad/s. |n . a| <= omega t . v
    holds at whatever speed the answer has."""
    s = speed_mps * T_S + 0.5 * accel_mps2 * T_S**2
    th = s / radius_m
    plan = np.stack([-radius_m * (1 - np.cos(th)), radius_m * np.sin(th)], axis=1)
    inp = RefineInput(plan, [0.0, speed_mps], [0.0, accel_mps2])
    res = Refiner(replace(CFG, scp_passes=1, kinematic_fallback=False)).refine(inp)
    v, a = res.velocity_mps, res.accel_mps2
    speed = np.hypot(v[:, 0], v[:, 1])
    yaw_rate = np.abs(v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / np.maximum(speed, 0.5) ** 2
    assert res.found and yaw_rate.max() <= CFG.limits.max_yaw_rate_rps


def test_yaw_rate_rows_read_normal_accel_against_speed() -> None:
    """Each knot's two rows are +-n . a - (1 - margin) omega t . v <= 0 (n, t along the
    linearisation heading; the first pass's margin)."""
    prob = build_problem(scenes.gentle_left_arc_r50_5mps(), CFG)
    lay = prob.layout
    rows = lay.rows["yaw_rate"]
    a = prob.A.tocsr()[rows]
    k = 7  # a knot
    t = np.array([np.cos(prob.heading[k]), np.sin(prob.heading[k])])
    n = np.array([-t[1], t[0]])
    w = (1.0 - CFG.first_pass_row_margin) * CFG.limits.max_yaw_rate_rps
    for side, sign in enumerate((1.0, -1.0)):
        row = a[side * (lay.num_knots - 1) + k - 1]
        got = row[0, [lay.a[0, k], lay.a[1, k], lay.v[0, k], lay.v[1, k]]].toarray()[0]
        np.testing.assert_allclose(got, np.concatenate([sign * n, -w * t]), atol=1e-12)
    assert (prob.u[rows] == 0.0).all() and np.isneginf(prob.l[rows]).all()


# --- defect 7: the stopping tail is one equality row; a corner keeps both segments


def test_a_zero_heading_cone_is_one_equality_row() -> None:
    """A stop from 2 m/s (the whole plan slower than 1.5 m/s after the first knots): the
    tail's cone rows are n . v = 0 (l = u = 0) with the opposite one-sided row inactive."""
    plan = np.array([[0.0, 0.9], [0.0, 1.4], [0.0, 1.6], [0.0, 1.65], [0.0, 1.65], [0.0, 1.65]])
    prep = prepare_sample(RefineInput(plan, [0.0, 2.0], [0.0, -2.0]), CFG)
    prob = relinearise(prep, None)
    rows, k1 = prob.layout.rows["heading"], CFG.num_knots - 1
    plus, minus = slice(rows.start, rows.start + k1), slice(rows.start + k1, rows.stop)
    tail = prob.l[plus] == 0.0
    assert tail.sum() >= 10 and tail[-1]
    np.testing.assert_array_equal(prob.u[plus][tail], 0.0)
    assert np.isneginf(prob.l[minus][tail]).all() and np.isposinf(prob.u[minus][tail]).all()


def test_a_corner_gets_a_row_for_each_of_its_segments() -> None:
    """A kerb along x = 1.6 turning away along y = 7.2 (a corner at (1.6, 7.2)): a knot near
    the corner holds both segments on its right side (the old layout kept the nearest only,
    so an answer pushed off one could cross the other)."""
    layout = layout_for(CFG.num_knots, CFG.collision_slots, 2)
    k = CFG.num_knots
    xy = np.stack([np.zeros(k), np.linspace(0.0, 9.0, k)], axis=1)
    heading = np.full(k, np.pi / 2)
    coo = np.zeros(layout.A_indices.shape[0])
    lo, up = np.zeros(layout.m), np.zeros(layout.m)
    inp = RefineInput(np.zeros((6, 2)), [0.0, 0.0],
                      boundaries_xy=[[[1.6, -10.0], [1.6, 7.2], [20.0, 7.2]]])  # fmt: skip
    fill_boundary_rows(coo, lo, up, layout, inp.boundary_segments, xy, heading, CFG)
    rows = layout.rows["boundary"]
    active = np.isfinite(lo[rows]).reshape(2, 2, k - 1)  # (side, row, knot)
    near_corner = int(np.argmin(np.abs(xy[1:, 1] + 0.5 - 7.2)))  # knot - 1
    assert active[1, :, near_corner].all()  # right side: both segments


# --- defect 8: curvature at a crawl, and between the knots


def test_a_creeping_sharp_turn_keeps_the_curvature_limit() -> None:
    """0.3 m/s on a circle of radius 1 m (kappa = 1 /m). Below 0.5 m/s the old lateral rows
    allowed 0.05 m/s^2, a curvature of 1.3 /m at this speed; now every knot moving at
    0.1 m/s or more keeps |kappa| <= 0.2 /m."""
    th = 0.3 * T_S
    plan = np.stack([-(1 - np.cos(th)), np.sin(th)], axis=1)
    res = Refiner(CFG).refine(RefineInput(plan, [0.0, 0.3], [0.0, 0.0]))
    assert res.found
    assert _curvature(res).max() <= CFG.limits.max_curvature_per_m * (1 + 1e-6)


def test_a_turn_from_rest_keeps_every_limit_between_the_knots() -> None:
    """From rest at 1 m/s^2 on a circle of radius 4 m (kappa 0.25 > 0.2): the speed crosses
    0.5 m/s (where the checked curvature starts) inside an interval. The old answer turned at
    2.1 /m; now the curvature stays within the limit at the knots (from 0.1 m/s on) and every
    10 ms between them."""
    s = 0.5 * T_S**2
    th = s / 4.0
    plan = np.stack([-4.0 * (1 - np.cos(th)), 4.0 * np.sin(th)], axis=1)
    res = Refiner(CFG).refine(RefineInput(plan, [0.0, 0.0], [0.0, 0.0]))
    assert res.found
    assert _curvature(res).max() <= CFG.limits.max_curvature_per_m * (1 + 1e-6)
    excess = between_knot_excess(res.xy, res.velocity_mps, res.accel_mps2, 0.1, CFG.limits)
    assert excess == 0.0


# --- defect 9: no refactorisation and no report the answer does not need


def test_rho_is_reset_only_after_adaptive_rho_moved_it(monkeypatch) -> None:
    """A sample whose solve left rho where it started costs no rho reset (each reset
    refactorises the KKT matrix); one whose solve moved it gets one."""
    refiner = Refiner(CFG)
    refiner.refine(scenes.straight_5mps_no_agents())
    workspace = refiner._workspace
    calls: list[dict] = []
    real = type(workspace.solver).update_settings

    def spy(self, **kw):
        calls.append(kw)
        return real(self, **kw)

    monkeypatch.setattr(type(workspace.solver), "update_settings", spy)
    moved = workspace.rho_moved
    refiner.refine(scenes.straight_5mps_no_agents())
    assert any("rho" in c for c in calls) == moved


def test_the_learned_plans_report_is_computed_only_when_read() -> None:
    """`violations_before` is deferred: a solved sample does not pay for it until asked."""
    res = Refiner(CFG).refine(scenes.straight_5mps_no_agents())
    assert isinstance(res.before_report, LazyReport) and res.before_report._value is None
    assert res.violations_before.collision_knots == 0
    assert res.before_report._value is not None


# --- item 2: no re-solve at a tighter eps once the hard rows hold


class _ScriptedSolver:
    """Stands in for `osqp.OSQP` in `solve_to_rows`: returns the scripted answers in turn and
    records each solve's tolerances."""

    def __init__(self, answers: list[np.ndarray], cfg: RefineConfig) -> None:
        self.answers, self.eps = list(answers), [cfg.eps_rel]
        self.seen: list[float] = []

    def solve(self, raise_error: bool = False):
        from types import SimpleNamespace

        self.seen.append(self.eps[-1])
        info = SimpleNamespace(status_val=1, iter=25, status="solved", status_polish=-1)
        return SimpleNamespace(x=self.answers.pop(0), info=info)

    def update_settings(self, eps_abs: float, eps_rel: float) -> None:
        self.eps.append(eps_rel)


def test_a_solve_is_continued_at_a_tighter_eps_only_while_a_hard_row_is_missed() -> None:
    """An unpolished answer whose hard rows hold is kept (one solve); one that misses a row by
    more than accept_tolerance is continued at eps / 10 (then eps / 100) until one holds."""
    from refine.osqp_workspace import solve_to_rows
    from tests.refine.scenes import solution_vector

    res = Refiner(CFG).refine(scenes.straight_5mps_no_agents())
    prob, good = res.problem, solution_vector(res)
    bad = good.copy()
    bad[prob.layout.v[1, 10]] += 0.1  # breaks the dynamics rows by 0.1
    solver = _ScriptedSolver([good], CFG)
    _, iters = solve_to_rows(solver, prob, CFG)
    assert solver.seen == [CFG.eps_rel] and iters == 25
    solver = _ScriptedSolver([bad, bad, good], CFG)
    _, iters = solve_to_rows(solver, prob, CFG)
    assert solver.seen == [CFG.eps_rel, 0.1 * CFG.eps_rel, 0.01 * CFG.eps_rel] and iters == 75
