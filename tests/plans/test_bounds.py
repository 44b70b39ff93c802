"""Plans that parse but cannot be a driving scene: refused by `ppad eval` and `ppad refine`
with the sample and the field named (issue 13, cases 13-16).

Each case edits one record of a `gt` plans file of the tiny world at the JSON level, as a
hand-written or foreign file would carry it: a 1e30 waypoint, a step faster than 100 m/s, a
string "1.0" where a number belongs, a `refine_status` the refiner never writes, a forecast
box of negative size, a label 1.5 (read as 1 before).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ppad_opt.cli import main
from ppad_opt.data.cache import Cache
from ppad_opt.jobs.plan import plan
from ppad_opt.planners import GTPlanner
from ppad_opt.plans.format import PlansError, PlansHeader, read_plans, record_from_dict
from ppad_opt.plans.validation import validate_plans
from tests.planners.tiny_cache import convert_tiny_world
from tests.plans.records import forecasts, map_vectors

Record = dict[str, Any]
MAX_SPEED_MPS, MAX_POSITION_M = 100.0, 1000.0  # the bounds of the issue (README "The plans")
REFINER_STATUSES = ("solved", "solved inaccurate", "collision not avoided", "Solve_Succeeded",
                    "Solved_To_Acceptable_Level", "Feasible_Point_Found")  # fmt: skip


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("bounds") / "cache")


@pytest.fixture(scope="module")
def gt_lines(cache: Cache, tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    """The lines of a valid `gt` plans file of the cache (header first)."""
    path = plan(cache, GTPlanner(), tmp_path_factory.mktemp("gt") / "gt.jsonl", progress=False)
    return path.read_text().splitlines()


def _refined_all(records: list[Record]) -> None:
    """Every record refined (refined = raw plan, status "solved"): the refined checks apply."""
    for r in records:
        r["ego_plan_refined"], r["refine_status"] = r["ego_plan"], "solved"


def _knots_with_a_jump(jump_m: float) -> Record:
    """Knots at 0.1 s of a 4 m/s straight drive, every knot from 10 on `jump_m` further."""
    t = 0.1 * np.arange(31)
    xy = np.stack([np.zeros(31), 4.0 * t + np.where(np.arange(31) >= 10, jump_m, 0.0)], axis=1)
    v = np.tile([0.0, 4.0], (31, 1))
    return {"knot_dt_s": 0.1, "xy": xy.tolist(), "velocity_mps": v.tolist(),
            "accel_mps2": np.zeros((31, 2)).tolist()}  # fmt: skip


def _edit(records: list[Record], i: int, case: str) -> None:
    """Apply `case` to record i (others only where the case needs every record refined)."""
    r = records[i]
    plan_xy = [list(p) for p in r["ego_plan"]]
    if case == "waypoint_1e30":
        plan_xy[5] = [1e30, 0.0]
        r["ego_plan"] = plan_xy
    elif case == "step_over_100mps":  # 60 m in 0.5 s between waypoints 2 and 3, within 1 km
        r["ego_plan"] = [[x + 60.0 * (k >= 3), y] for k, (x, y) in enumerate(plan_xy)]
    elif case == "refined_waypoint_1e30":
        _refined_all(records)
        r["ego_plan_refined"] = [[0.0, 1e30], *plan_xy[1:]]
    elif case == "per_command_first_step_400mps":  # 200 m from the ego in the first 0.5 s
        r["ego_plans_per_command"] = [plan_xy, [[200.0, 0.0], *plan_xy[1:]], plan_xy]
    elif case == "knots_jump_11m_in_0p1s":
        _refined_all(records)
        r["refined_knots"] = _knots_with_a_jump(11.0)
    elif case == "forecast_mode_2km":
        fc = forecasts().to_dict()
        fc["modes_xy"][1][2][4] = [2000.0, 0.0]
        r["agent_forecasts"] = fc
    elif case == "map_point_5km":
        mv = map_vectors().to_dict()
        mv["points_m"][0][3] = [0.0, -5000.0]
        r["map_vectors"] = mv
    elif case == "string_coordinate":
        plan_xy[0][1] = "1.0"
        r["ego_plan"] = plan_xy
    elif case == "string_forecast_centre":
        fc = forecasts().to_dict()
        fc["center_m"][0][0] = "2"
        r["agent_forecasts"] = fc
    elif case == "fractional_label":
        fc = forecasts().to_dict()
        fc["label"] = [0, 1.5]
        r["agent_forecasts"] = fc
    elif case in ("status_banana", "status_empty_fallback"):
        _refined_all(records)
        r["refine_status"] = "banana" if case == "status_banana" else "fallback: "
    elif case == "refined_plan_without_status":
        _refined_all(records)
        del r["refine_status"]
    elif case in ("negative_box_width", "zero_box_length"):
        fc = forecasts().to_dict()
        fc["size_wlh_m"][1] = [-1.9, 4.5, 1.6] if case == "negative_box_width" else [1.9, 0, 1.6]
        r["agent_forecasts"] = fc
    else:
        raise AssertionError(case)


CASES: dict[str, tuple[str, str]] = {
    # name: (field named, fragment of the reason)
    "waypoint_1e30": ("ego_plan", "beyond the 1000 m plausibility bound"),
    "step_over_100mps": ("ego_plan", "step from point 2 to point 3 moves"),
    "refined_waypoint_1e30": ("ego_plan_refined", "beyond the 1000 m plausibility bound"),
    "per_command_first_step_400mps": ("ego_plans_per_command",
                                      "plan [1]: step from the ego (0, 0) to point 0 moves 200"),
    "knots_jump_11m_in_0p1s": ("refined_knots.xy", "step from point 9 to point 10 moves 11.4 m"),
    "forecast_mode_2km": ("agent_forecasts.modes_xy", "point [1, 2, 4] at (2000, 0) m"),
    "map_point_5km": ("map_vectors.points_m", "is 5000 m from the ego"),
    "string_coordinate": ("ego_plan", "'1.0' at index [0, 1] is a str, not a number"),
    "string_forecast_centre": ("agent_forecasts.center_m", "'2' at index [0, 0] is a str"),
    "fractional_label": ("agent_forecasts.label", "1.5 at index [1] is not a DetectionClass"),
    "status_banana": ("refine_status", "'banana' is not a refiner status"),
    "status_empty_fallback": ("refine_status", "'fallback: ' is not a refiner status"),
    "refined_plan_without_status": ("refine_status", "missing (ego_plan_refined needs one)"),
    "negative_box_width": ("agent_forecasts.size_wlh_m", "agent 1 has width -1.9 m"),
    "zero_box_length": ("agent_forecasts.size_wlh_m", "agent 1 has length 0 m"),
}  # fmt: skip


def _write_case(lines: list[str], case: str, i: int, path: Path) -> str:
    """The plans file `lines` with `case` applied to record i written to `path`; its token."""
    records = [json.loads(line) for line in lines[1:]]
    _edit(records, i, case)
    path.write_text("\n".join([lines[0], *(json.dumps(r) for r in records)]) + "\n")
    return str(records[i]["sample_token"])


@pytest.mark.parametrize("command", ["eval", "refine"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_implausible_plans_are_refused_naming_sample_and_field(
    cache: Cache, gt_lines: list[str], tmp_path: Path, capsys: Any, case: str, command: str
) -> None:
    field, reason = CASES[case]
    plans = tmp_path / "bad.jsonl"
    token = _write_case(gt_lines, case, 3, plans)
    out = tmp_path / ("out" if command == "eval" else "out.jsonl")
    argv = [command, "--data", str(cache.path), "--plans", str(plans), "--out", str(out)]
    assert main(argv) == 2, f"ppad {command} accepted {case}"
    err = capsys.readouterr().err
    assert f"sample {token!r}, field {field!r}" in err and reason in err, err
    assert not out.exists()


@pytest.mark.parametrize("case", sorted(CASES))
def test_skip_invalid_drops_exactly_the_implausible_sample(
    cache: Cache, gt_lines: list[str], tmp_path: Path, case: str
) -> None:
    plans = tmp_path / "bad.jsonl"
    token = _write_case(gt_lines, case, 3, plans)
    header, records = read_plans(plans)
    report = validate_plans(header, records, cache, skip_invalid=True)
    assert report.skipped == 1 and token not in {r.sample_token for r in report.records}
    assert any(p.sample_token == token and p.field == CASES[case][0] for p in report.problems)


def _straight(speed_mps: float) -> list[list[float]]:
    return [[0.0, speed_mps * 0.5 * k] for k in range(1, 7)]


@pytest.mark.parametrize(
    ("speed_mps", "map_y_m", "ok"),
    [(0.99 * MAX_SPEED_MPS, 0.999 * MAX_POSITION_M, True),
     (1.01 * MAX_SPEED_MPS, 0.999 * MAX_POSITION_M, False),
     (0.99 * MAX_SPEED_MPS, 1.001 * MAX_POSITION_M, False)],
)  # fmt: skip
def test_the_bounds_are_100_mps_and_1_km(
    cache: Cache, gt_lines: list[str], speed_mps: float, map_y_m: float, ok: bool
) -> None:
    """A straight plan at 99 m/s and a map point at 999 m are plausible; 101 m/s or 1001 m
    are not."""
    records = [json.loads(line) for line in gt_lines[1:]]
    records[0]["ego_plan"] = _straight(speed_mps)
    mv = map_vectors().to_dict()
    mv["points_m"][0][0] = [0.0, map_y_m]
    records[0]["map_vectors"] = mv
    header = PlansHeader.from_dict(json.loads(gt_lines[0]), "x")
    parsed = [record_from_dict(r, "x") for r in records]
    if ok:
        validate_plans(header, parsed, cache)
    else:
        with pytest.raises(PlansError, match="plausibility bound"):
            validate_plans(header, parsed, cache)


@pytest.mark.parametrize("status", [*REFINER_STATUSES, "fallback: osqp status 'error'"])
def test_every_status_the_refiner_writes_is_valid(
    cache: Cache, gt_lines: list[str], status: str
) -> None:
    records = [json.loads(line) for line in gt_lines[1:]]
    _refined_all(records)
    records[2]["refine_status"] = status
    header = PlansHeader.from_dict(json.loads(gt_lines[0]), "x")
    report = validate_plans(header, [record_from_dict(r, "x") for r in records], cache)
    assert report.records[2].refine_status == status
