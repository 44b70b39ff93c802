"""A collision the refiner could not avoid never reads as a clean "solved" (issue 13, case 17;
issue 17 item 4: unavoidable ones apart), and the escapes that decide it (`refine.unavoidable`).

Named scenes: a car forecast on top of the ego, standing or riding along with it at the ego's
5 m/s. The collision rows are soft, so the QP is solved and its answer meets every kinematic
limit: the plan is accepted (it is the best the limits allow) with the status "collision
unavoidable" (no escape clears the box), and `ppad refine` / `ppad eval` / `ppad report` count
it as such. A stopped car 12 m ahead with no collision rows (collision_slots 0) is avoidable
(braking clears it): "collision not avoided". A stopped car 18 m ahead at 10 m/s is inside the
braking distance: only a swerve clears it, on an open road, not in a 4 m wide lane; the
escape passes follow the swerve. Every escape meets the kinematic limits at its knots. A
creeping ego whose single pass breaks the curvature limit gets a pass along the brake
instead of a fallback, with or without a car on it.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from ppad_opt.cli import main
from ppad_opt.kinematics import check_kinematics, dense_from_states
from ppad_opt.plans.format import AgentForecasts, read_plans, write_plans
from refine import RefineConfig, RefineInput, Refiner
from refine.agents import agent_knots
from refine.checks import (
    agent_overlap,
    boundary_crossing_knots,
    ego_footprints,
    footprint_centres,
)
from refine.problem import Linearisation, prepare_sample, relinearise
from refine.reference import initial_accel
from refine.unavoidable import Escape, clear_escape, escapes, no_escape
from tests.planners.tiny_cache import convert_tiny_world
from tests.refine import scenes
from tests.refine.test_fuzz import inputs

STATUS = "collision unavoidable"


def car_riding_on_the_ego_5mps() -> RefineInput:
    """5 m/s straight; a car centred on the ego footprint (0.5 m ahead of the LiDAR) moving
    with it at 5 m/s: every knot 1..30 of the plan overlaps it."""
    car = scenes.stopped_agent(0.0, scenes.EGO_AHEAD_M)
    car["agent_xy"] = scenes._xy(0.0, scenes.EGO_AHEAD_M + 5.0 * scenes.T_S)[None, None]
    return scenes.straight(5.0, sample_token="car_riding_on_the_ego_5mps", **car)


def car_standing_on_the_ego_plan_5mps() -> RefineInput:
    """5 m/s straight; a car standing on the ego footprint at t = 0."""
    car = scenes.stopped_agent(0.0, scenes.EGO_AHEAD_M)
    return scenes.straight(5.0, sample_token="car_standing_on_the_ego_5mps", **car)


@pytest.mark.parametrize("scene", [car_riding_on_the_ego_5mps, car_standing_on_the_ego_plan_5mps])
def test_an_agent_on_the_ego_is_reported_as_a_collision_unavoidable(scene) -> None:
    inp = scene()
    res = Refiner(RefineConfig()).refine(inp)
    # independent of the refiner's checks: the returned knots still overlap the car's box
    # (`overlap_knots` takes the box where it stands at t = 0: the riding car's motion, 5 m/s
    # along y, is taken off the ego's positions instead; the heading is the ego's own)
    car_moves = 5.0 if scene is car_riding_on_the_ego_5mps else 0.0
    relative_xy = res.xy - np.stack([0.0 * res.t_s, car_moves * res.t_s], axis=1)
    assert scenes.overlap_knots(relative_xy, res.velocity_mps, inp) > 0
    assert res.violations_after.collision_knots > 0
    assert res.status == STATUS, (res.status, res.pass_statuses)
    # accepted: the refined plan is returned, meets every kinematic limit, and used the slack
    assert res.found and res.fallback_reason is None
    assert not res.violations_after.kinematics.any_violation
    assert res.slack_used > 0
    assert set(res.pass_statuses) <= {"solved", "solved inaccurate"}


def test_an_avoidable_collision_left_without_rows_is_not_avoided() -> None:
    """collision_slots 0 and no escape pass: the QP has no collision rows and drives into the
    stopped car 12 m ahead; braking would have cleared it, so the status is "collision not
    avoided"."""
    inp = scenes.stopped_car_12m_plan_5mps()
    res = Refiner(RefineConfig(collision_slots=0, escape_passes=0)).refine(inp)
    assert res.found and res.violations_after.collision_knots > 0
    assert scenes.overlap_knots(res.xy, res.velocity_mps, inp) > 0
    assert res.status == "collision not avoided"


def test_an_avoidable_collision_stays_solved() -> None:
    """The stopped car 12 m ahead: the refiner brakes clear of it, status "solved"."""
    res = Refiner(RefineConfig()).refine(scenes.stopped_car_12m_plan_5mps())
    assert res.found and res.violations_after.collision_knots == 0
    assert res.status == "solved"


def _riding_forecast(plan_xy: np.ndarray) -> AgentForecasts:
    """One car (1.9 x 4.5 m) centred on the ego footprint that follows the plan exactly."""
    ahead = np.array([0.0, scenes.EGO_AHEAD_M])
    return AgentForecasts(
        center_m=np.array([[0.0, scenes.EGO_AHEAD_M, 0.0]]),
        size_wlh_m=np.array([[1.9, 4.5, 1.6]]),
        yaw_rad=np.array([np.pi / 2]),
        label=np.zeros(1, dtype=np.int64),
        modes_xy=(np.asarray(plan_xy) + ahead)[None, None],
        scores=np.ones((1, 1)),
        detection_score=np.ones(1),
    )


def test_refine_eval_and_report_count_a_collision_unavoidable(
    tiny_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Sample 0 of the tiny val split gets a forecast riding on its plan: the plans file, the
    console, metrics.json and the report all say "collision unavoidable" for it."""
    from ppad_opt.report import build_report

    cache = convert_tiny_world(tiny_world, tmp_path / "val", "mini_val")
    raw = tmp_path / "cv.jsonl"
    assert main(["plan", "--data", str(cache.path), "--planner", "constant-velocity",
                 "--out", str(raw)]) == 0  # fmt: skip
    header, records = read_plans(raw)
    moving = max(range(len(records)), key=lambda i: float(np.abs(records[i].ego_plan).max()))
    rec = records[moving]
    records[moving] = dataclasses.replace(rec, agent_forecasts=_riding_forecast(rec.ego_plan))
    plans = write_plans(tmp_path / "riding.jsonl", header, records)
    out = tmp_path / "refined.jsonl"
    capsys.readouterr()
    assert main(["refine", "--data", str(cache.path), "--plans", str(plans),
                 "--out", str(out)]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    _, refined = read_plans(out)
    statuses = [r.refine_status for r in refined]
    assert statuses[moving] == STATUS and statuses.count(STATUS) == 1, statuses
    assert refined[moving].refined_knots is not None  # accepted: the refiner's knots are kept
    assert f"1 {STATUS}" in printed, printed

    report = build_report(cache, out, tmp_path / "report", worst=0, progress=False, camera=False)
    r = report.evaluation.metrics["refine"]
    assert r["status_counts"][STATUS] == 1 and r["collision_unavoidable"] == 1
    assert r["collision_not_avoided"] == 0
    assert r["accepted"] == len(refined) - r["fallbacks"]
    summary = report.markdown.read_text()
    assert f"| {STATUS} | 1 |" in summary
    assert "1 colliding with one no plan can escape: collision unavoidable" in summary
    metrics = json.loads((tmp_path / "report" / "eval" / "metrics.json").read_text())["refine"]
    assert metrics["collision_unavoidable"] == 1 and metrics["collision_not_avoided"] == 0


# --- the escapes

CFG = RefineConfig()
ESCAPES = 19  # 3 straight + 4 longitudinal targets x 2 sides x (steer, steer and straighten)
LANE_CURBS = np.array([[[-2.0, -10.0], [-2.0, 60.0]], [[2.0, -10.0], [2.0, 60.0]]])


def stopped_car_18m_open_road_10mps() -> RefineInput:
    """10 m/s straight at a car standing 18 m ahead (rear at 15.75 m), no road boundaries. A
    jerk-limited stop takes about 15.15 m (0.48 s ramp to 3.93 m/s^2: 4.69 m, then 9.05^2 /
    7.86 = 10.42 m), so the footprint front (2.54 m ahead) ends at 17.7 m: braking, holding and
    accelerating all hit it; swerving left or right (1.9 m of offset) passes it."""
    return straight_at_car(sample_token="stopped_car_18m_open_road_10mps")


def stopped_car_18m_narrow_lane_10mps() -> RefineInput:
    """The same in a 4 m wide lane: curbs at x = +-2 m, 1.075 m beside the footprint, and
    1.075 m of offset is not enough to pass the car (1.9 m): no escape."""
    return straight_at_car(boundaries_xy=LANE_CURBS, sample_token="stopped_car_18m_narrow_lane")


def straight_at_car(**fields) -> RefineInput:
    """10 m/s straight through a car standing 18 m ahead."""
    return scenes.straight(10.0, **scenes.stopped_agent(0.0, 18.0), **fields)


def hits_car(esc: Escape, inp: RefineInput) -> bool:
    """Independent of `refine.checks`: the footprint overlaps the standing car at a knot."""
    return scenes.overlap_knots(esc.xy, esc.velocity, inp) > 0


def test_a_car_inside_the_braking_distance_is_escaped_by_a_swerve() -> None:
    inp = stopped_car_18m_open_road_10mps()
    agents = agent_knots(inp, CFG)
    all_escapes = escapes(inp, CFG)
    assert [e.name for e in all_escapes[:3]] == ["brake", "hold", "accelerate"]
    assert all(hits_car(e, inp) for e in all_escapes[:3])
    assert 14.7 < all_escapes[0].xy[-1, 1] < 15.6  # the stop of the docstring
    esc = clear_escape(inp, agents, CFG)
    assert esc is not None and esc.steers and esc.name == "brake+left", esc
    assert not hits_car(esc, inp)
    assert esc.xy[-1, 0] < -1.9  # passed it on the left
    assert not no_escape(inp, agents, CFG)


def test_a_swerve_off_the_road_is_no_escape() -> None:
    inp = stopped_car_18m_narrow_lane_10mps()
    agents = agent_knots(inp, CFG)
    open_inp = stopped_car_18m_open_road_10mps()
    open_road = clear_escape(open_inp, agent_knots(open_inp, CFG), CFG)
    assert open_road is not None
    fp = ego_footprints(open_road.xy, open_road.heading, CFG)
    assert boundary_crossing_knots(fp, inp.boundary_segments) > 0  # it crosses a curb
    assert clear_escape(inp, agents, CFG) is None
    assert no_escape(inp, agents, CFG)
    for esc in escapes(inp, CFG):  # each escape hits the car, or steers across a curb
        fp = ego_footprints(esc.xy, esc.heading, CFG)
        assert hits_car(esc, inp) or boundary_crossing_knots(fp, inp.boundary_segments) > 0


@pytest.mark.parametrize(
    ("scene", "status"),
    [(stopped_car_18m_open_road_10mps, "collision not avoided"),
     (stopped_car_18m_narrow_lane_10mps, "collision unavoidable")],
)  # fmt: skip
def test_the_refiner_reports_a_swerve_escape(scene, status: str) -> None:
    """collision_slots 0 and no escape pass: the QP drives into the car; a swerve would have
    cleared it on the open road (the refiner's failure), not in the narrow lane."""
    inp = scene()
    res = Refiner(RefineConfig(collision_slots=0, escape_passes=0)).refine(inp)
    assert res.found and scenes.overlap_knots(res.xy, res.velocity_mps, inp) > 0
    assert res.status == status, (res.status, res.pass_statuses)


A0_MPS2 = [None, (0.0, 0.0), (-3.0, 0.0), (3.0, 0.0), (0.0, -3.0), (0.0, 2.0), (2.0, -3.0)]


@pytest.mark.parametrize("a0", A0_MPS2)
@pytest.mark.parametrize("speed", [0.0, 0.5, 3.0, 8.0, 15.0])
def test_every_escape_meets_the_kinematic_limits(speed: float, a0) -> None:
    """a0: planning frame (ego heading +y: x = -lateral, lateral 3 m/s^2 left is (-3, 0))."""
    inp = RefineInput(np.zeros((6, 2)), [0.0, speed], a0)
    all_escapes = escapes(inp, CFG)
    assert len(all_escapes) == ESCAPES  # none left out
    assert len({e.name for e in all_escapes}) == ESCAPES
    for esc in all_escapes:
        dense = dense_from_states(esc.xy, esc.velocity, esc.accel, CFG.knot_dt_s)
        report = check_kinematics(dense, CFG.limits)
        assert not report.any_violation, (esc.name, report.excess)
        np.testing.assert_array_equal(esc.xy[0], [0.0, 0.0])
        np.testing.assert_array_equal(esc.velocity[0], inp.ego_velocity_mps)
        np.testing.assert_allclose(esc.accel[0], initial_accel(inp, CFG), atol=1e-12)
        np.testing.assert_allclose(esc.heading, scenes.held_heading(esc.velocity), atol=1e-9)
        speeds = np.hypot(esc.velocity[:, 0], esc.velocity[:, 1])
        forward = (np.diff(esc.xy, axis=0) * esc.velocity[1:]).sum(-1)
        assert (forward >= -1e-9).all(), esc.name  # never reverses
        if esc.name == "brake" and speed <= 8.0:
            assert speeds[-1] == 0.0
        if not esc.steers and a0 is not None and a0[0] == 0.0:
            np.testing.assert_allclose(esc.xy[:, 0], 0.0, atol=1e-9)  # straight ahead


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(inp=inputs())
def test_clear_escape_is_the_first_escape_the_checks_clear(inp: RefineInput) -> None:
    """Random scenes: the batched tests of `clear_escape` agree with `agent_overlap`
    (knots 0..K-1) and `boundary_crossing_knots` (steering escapes) one escape at a time."""
    agents = agent_knots(inp, CFG)
    expected = None
    for esc in escapes(inp, CFG):
        centre = footprint_centres(esc.xy, esc.heading, CFG)
        hit = agent_overlap(centre, esc.heading, agents, CFG, first_knot=0)[0] > 0
        if esc.steers and not hit:
            fp = ego_footprints(esc.xy, esc.heading, CFG)
            hit = boundary_crossing_knots(fp, inp.boundary_segments) > 0
        if not hit:
            expected = esc.name
            break
    got = clear_escape(inp, agents, CFG)
    assert (got and got.name) == expected


def test_the_escape_pass_clears_a_car_the_rows_left_out() -> None:
    """collision_slots 0 (no collision rows at all): the SCP passes drive into the stopped car
    12 m ahead; the pass linearised along the first clear escape (braking) stays within the
    trust region of it and stops short of the car: "solved", one pass more than without it,
    checked by the independent SAT at every knot."""
    inp = scenes.stopped_car_12m_plan_5mps()
    without = Refiner(RefineConfig(collision_slots=0, escape_passes=0)).refine(inp)
    res = Refiner(RefineConfig(collision_slots=0)).refine(inp)
    assert scenes.overlap_knots(without.xy, without.velocity_mps, inp) > 0
    assert res.found and res.status == "solved", (res.status, res.pass_statuses)
    assert scenes.overlap_knots(res.xy, res.velocity_mps, inp) == 0
    assert res.scp_passes == without.scp_passes + 1
    assert not res.violations_after.kinematics.any_violation


def test_the_escape_passes_follow_a_swerve_past_a_car_inside_the_braking_distance() -> None:
    """The car standing 18 m ahead at 10 m/s on the open road: the SCP passes brake into it;
    the passes from the first clear escape (brake+left) at its own speeds clear it, but the
    first one's answer brakes past the deceleration limit (its rows follow the escape's
    heading): one escape pass reads "collision not avoided", the default three "solved",
    passed on the left within every limit (the independent SAT and kinematic check)."""
    inp = stopped_car_18m_open_road_10mps()
    one = Refiner(RefineConfig(escape_passes=1)).refine(inp)
    assert one.status == "collision not avoided", (one.status, one.pass_statuses)
    res = Refiner(RefineConfig()).refine(inp)
    assert res.found and res.status == "solved", (res.status, res.pass_statuses)
    assert scenes.overlap_knots(res.xy, res.velocity_mps, inp) == 0
    assert not check_kinematics(scenes.states_dense(res), CFG.limits).any_violation
    assert res.xy[-1, 0] < -1.9  # passed on the left


def zigzag_crawl_from_rest(**fields) -> RefineInput:
    """The ego creeping at 0.045 m/s; a noisy learned plan stepping back and forth within
    1.6 m (bench sample 241's): any turn at a crawl is a large curvature."""
    plan = [[-0.02, 0.62], [0.03, -0.23], [0.17, 0.54], [0.08, 0.61], [-0.1, 0.82], [0.37, 1.52]]
    return RefineInput(np.array(plan), (0.0, 0.045), (0.0, -0.035),
                       sample_token="zigzag_crawl_from_rest", **fields)  # fmt: skip


@pytest.mark.parametrize("on_ego", [False, True], ids=["no agents", "a car on the ego"])
def test_no_feasible_pass_is_followed_by_a_pass_along_the_brake(on_ego) -> None:
    """One SCP pass (scp_passes 1) breaks the curvature limit: without escape passes the
    learned plan comes back (a fallback). With them the pass from the braking escape meets
    every limit: "solved" without agents, "collision unavoidable" with a car on the ego (no
    escape clear), not a fallback."""
    inp = zigzag_crawl_from_rest(**(scenes.stopped_agent(0.0, scenes.EGO_AHEAD_M) if on_ego
                                    else {}))  # fmt: skip
    without = Refiner(RefineConfig(scp_passes=1, escape_passes=0)).refine(inp)
    assert not without.found and "curvature" in without.fallback_reason
    res = Refiner(RefineConfig(scp_passes=1)).refine(inp)
    want = STATUS if on_ego else "solved"
    assert res.found and res.status == want, (res.status, res.fallback_reason)
    assert res.scp_passes == 2
    assert not check_kinematics(scenes.states_dense(res), CFG.limits).any_violation


@pytest.mark.parametrize("own_speed", [False, True])
def test_an_escape_meets_its_own_lateral_rows(own_speed: bool) -> None:
    """The swerve past the car 18 m ahead, as a linearisation with the trust region: at the
    SCP passes' reduced speed (scp_speed_factor) its own lateral acceleration breaks the
    lateral rows; at its own speeds (`Linearisation.own_speed`, the escape passes) it meets
    them, so the pass can follow it."""
    inp = stopped_car_18m_open_road_10mps()
    prep = prepare_sample(inp, CFG)
    esc = clear_escape(inp, prep.agents, CFG)
    assert esc is not None and esc.name == "brake+left"
    prob = relinearise(prep, Linearisation(esc.xy, esc.velocity, True, own_speed=own_speed))
    lay = prob.layout
    z = np.zeros(lay.n)
    z[lay.p], z[lay.v], z[lay.a] = esc.xy.T, esc.velocity.T, esc.accel.T
    rows = lay.rows["lat_accel"]
    az = lay.matvec_A(prob.A_data, z)[rows]
    excess = np.maximum(np.maximum(prob.l[rows] - az, az - prob.u[rows]), 0.0).max()
    assert (excess < 1e-9) if own_speed else (excess > 0.1), excess


def queue_gap_at_half_throttle(**fields) -> RefineInput:
    """The ego at rest in a 4 m lane (curbs at x = +-2 m); a car standing 12.25 m ahead (its
    rear 10 m ahead, 7.46 m from the ego's front) and one forecast to drive at 3 m/s from
    8 m behind straight through the ego's place. Holding (or braking) is hit from behind
    after about 1.4 s; full throttle (2.33 m/s^2) covers about 10 m in 3 s and runs into the
    car ahead; half throttle covers about 5 m (the rear car, 3 t - 5.75 m behind the ego's
    tail at -1.54 m + 0.58 t^2, never reaches it) and stops short of the car ahead; the curbs
    leave no room for a swerve at a crawl."""
    ahead, behind = scenes.stopped_agent(0.0, 12.25), scenes.stopped_agent(0.0, -8.0)
    behind["agent_xy"] = scenes._xy(0.0, -8.0 + 3.0 * scenes.T_S)[None, None]
    agents = {key: np.concatenate([np.asarray(ahead[key]), np.asarray(behind[key])])
              for key in ahead}  # fmt: skip
    return RefineInput(np.zeros((6, 2)), [0.0, 0.0], [0.0, 0.0], boundaries_xy=LANE_CURBS,
                       sample_token="queue_gap_at_half_throttle", **agents, **fields)  # fmt: skip


def _queue_overlaps(xy: np.ndarray, velocity: np.ndarray, t_s: np.ndarray) -> tuple[int, int]:
    """Knots where the footprint overlaps the car ahead / the car from behind (independent of
    `refine.checks`: the rear car's motion, 3 m/s along y, taken off the ego's positions)."""
    inp = queue_gap_at_half_throttle()
    behind = xy - np.stack([0.0 * t_s, 3.0 * t_s], axis=1)
    return (scenes.overlap_knots(xy, velocity, inp, agent=0),
            scenes.overlap_knots(behind, velocity, inp, agent=1))  # fmt: skip


def test_a_gap_only_half_throttle_reaches_is_found_by_the_grid_escapes() -> None:
    """The named escapes all collide; the grid family's first clear one is straight at half
    the acceleration limit (the docstring's numbers), so the collision is not unavoidable."""
    inp = queue_gap_at_half_throttle()
    agents = agent_knots(inp, CFG)
    t_s = CFG.knot_dt_s * np.arange(CFG.num_knots)
    named = dataclasses.replace(CFG, escape_grid=0)
    for esc in escapes(inp, CFG):  # each hits a car, or steers across a curb
        fp = ego_footprints(esc.xy, esc.heading, CFG)
        off_road = esc.steers and boundary_crossing_knots(fp, inp.boundary_segments) > 0
        assert off_road or sum(_queue_overlaps(esc.xy, esc.velocity, t_s)) > 0, esc.name
    assert clear_escape(inp, agents, named) is None
    esc = clear_escape(inp, agents, CFG)
    assert esc is not None and esc.name.startswith("grid lon +0.50 lat +0.00"), esc
    assert _queue_overlaps(esc.xy, esc.velocity, t_s) == (0, 0)
    # without collision rows the QP stays at rest: the named escapes alone call that
    # unavoidable, the grid calls it the refiner's failure; with them it is avoided
    rowless = {"collision_slots": 0, "escape_passes": 0}
    assert Refiner(dataclasses.replace(named, **rowless)).refine(inp).status == STATUS
    res = Refiner(dataclasses.replace(CFG, **rowless)).refine(inp)
    assert res.status == "collision not avoided", (res.status, res.pass_statuses)
    res = Refiner(CFG).refine(inp)
    assert res.status == "solved" and _queue_overlaps(res.xy, res.velocity_mps, t_s) == (0, 0)
