"""A collision the refiner could not avoid never reads as a clean "solved" (issue 13, case 17;
issue 17 item 4: unavoidable ones apart).

Named scenes: a car forecast on top of the ego, standing or riding along with it at the ego's
5 m/s. The collision rows are soft, so the QP is solved and its answer meets every kinematic
limit: the plan is accepted (it is the best the limits allow) with the status "collision
unavoidable" (no brake / hold / accelerate escape clears the box), and `ppad refine` /
`ppad eval` / `ppad report` count it as such. A stopped car 12 m ahead with no collision rows
(collision_slots 0) is avoidable (braking clears it): "collision not avoided".
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.cli import main
from ppad_opt.plans.format import AgentForecasts, read_plans, write_plans
from refine import RefineConfig, RefineInput, Refiner
from tests.planners.tiny_cache import convert_tiny_world
from tests.refine import scenes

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
    """collision_slots 0: the QP has no collision rows and drives into the stopped car 12 m
    ahead; braking would have cleared it, so the status is "collision not avoided"."""
    inp = scenes.stopped_car_12m_plan_5mps()
    res = Refiner(RefineConfig(collision_slots=0)).refine(inp)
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
