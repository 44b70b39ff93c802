"""`ppad refine` end to end on the tiny world, and the refine config file.

Plans come from the constant-velocity baseline (no forecasts: `--obstacles predicted` gives
the refiner road boundaries only) and are refined against ground-truth futures with
`--obstacles gt`; the 2-process mode must give the same file as one process.
"""

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.cli import main
from ppad_opt.config import ConfigError, load_config
from ppad_opt.plans.format import read_plans
from refine import RefineConfig, RefineConfigError, make_refiner
from refine.backends.nlp_refiner import NlpRefiner
from refine.backends.qpsolvers_backend import QpsolversRefiner
from refine.solver import Refiner
from tests.refine import scenes

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "refine.yaml"


@pytest.fixture(scope="module")
def cv_plans(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(val cache, constant-velocity plans file) of the tiny world."""
    tmp = tmp_path_factory.mktemp("refine_cli")
    cache, plans = tmp / "val", tmp / "cv.jsonl"
    assert main(["convert", "--dataroot", str(tiny_world), "--version", "v1.0-mini",
                 "--out", str(cache), "--split", "val"]) == 0  # fmt: skip
    assert main(["plan", "--data", str(cache), "--planner", "constant-velocity",
                 "--out", str(plans)]) == 0  # fmt: skip
    return cache, plans


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_refine_gt_obstacles_writes_plans_and_report(cv_plans, tmp_path, capsys):
    cache, plans = cv_plans
    out = tmp_path / "refined.jsonl"
    assert main(["refine", "--plans", str(plans), "--data", str(cache), "--out", str(out),
                 "--obstacles", "gt", "--config", str(CONFIG)]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert "median" in printed and "fallback" in printed and str(out) in printed
    _, raw = read_plans(plans)
    _, refined = read_plans(out)
    assert [r.sample_token for r in refined] == [r.sample_token for r in raw]
    rows = _rows(out.with_suffix(".refine.csv"))
    assert len(rows) == len(refined)
    for rec, raw_rec, row in zip(refined, raw, rows, strict=True):
        assert rec.refine_status is not None and rec.ego_plan_refined.shape == (6, 2)
        assert row["sample_token"] == rec.sample_token
        assert 0 <= int(row["rescued_passes"]) <= int(row["scp_passes"])
        if row["found"] == "1":
            assert float(row["max_hard_row_violation"]) <= 1e-3
            assert rec.refine_status == row["status"]
        else:  # a fallback returns the learned plan unchanged, and says so
            assert rec.refine_status.startswith("fallback: ")
            np.testing.assert_array_equal(rec.ego_plan_refined, raw_rec.ego_plan)
    solved = [r for r in rows if r["found"] == "1"]
    assert len(solved) >= 0.9 * len(rows)
    # refinement against GT futures never leaves more SAT overlaps than the raw plan had
    assert sum(int(r["collision_knots_after"]) > 0 for r in solved) <= sum(
        int(r["collision_knots_before"]) > 0 for r in solved
    )
    assert all(int(r["fcl_hit_knots_after"]) >= 0 for r in solved)


def test_two_processes_give_the_same_file(cv_plans, tmp_path):
    cache, plans = cv_plans
    one, two = tmp_path / "one.jsonl", tmp_path / "two.jsonl"
    for out, workers in ((one, "1"), (two, "2")):
        assert main(["refine", "--plans", str(plans), "--data", str(cache), "--out", str(out),
                     "--workers", workers, "scp_passes=2"]) == 0  # fmt: skip
    # same statuses and plans; the floating point state of OSQP's factorisation differs in
    # the last bits between the first sample of a worker and the same sample later in a file
    _, a = read_plans(one)
    _, b = read_plans(two)
    assert [r.refine_status for r in a] == [r.refine_status for r in b]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x.ego_plan_refined, y.ego_plan_refined, rtol=0, atol=1e-9)
    keep = ("sample_token", "found", "status", "scp_passes", "collision_knots_after")
    rows = [
        [{k: r[k] for k in keep} for r in _rows(p.with_suffix(".refine.csv"))] for p in (one, two)
    ]
    assert rows[0] == rows[1]


def test_refine_rejects_a_foreign_plans_file_and_bad_overrides(cv_plans, tmp_path, capsys):
    cache, plans = cv_plans
    lines = plans.read_text().splitlines()
    header = json.loads(lines[0])
    header["dataset"] = "someone-else"
    bad = tmp_path / "foreign.jsonl"
    bad.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    out = tmp_path / "x.jsonl"
    assert main(["refine", "--plans", str(bad), "--data", str(cache), "--out", str(out)]) == 2
    assert not out.exists()
    assert main(["refine", "--plans", str(plans), "--data", str(cache), "--out", str(out),
                 "backend=gurobi"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "backend" in err and not out.exists()


def test_config_file_mirrors_the_defaults(tmp_path):
    assert load_config(CONFIG, RefineConfig) == RefineConfig()
    text = CONFIG.read_text()
    for f in dataclasses.fields(RefineConfig):
        assert f"\n{f.name}:" in text, f.name
    bad = tmp_path / "bad.yaml"
    bad.write_text(text + "max_speeed_mps: 3\n")
    with pytest.raises(ConfigError, match="max_speeed_mps"):
        load_config(bad, RefineConfig)
    with pytest.raises(RefineConfigError, match="scp_passes"):
        RefineConfig(scp_passes=9)


def test_make_refiner_picks_the_backend():
    assert type(make_refiner(RefineConfig())) is Refiner
    assert isinstance(make_refiner(RefineConfig(backend="qpsolvers")), QpsolversRefiner)
    assert isinstance(make_refiner(RefineConfig(backend="nlp")), NlpRefiner)


def test_every_backend_brakes_for_a_stopped_car():
    """5 m/s straight at a car stopped 12 m ahead: every backend stops short of it."""
    inp = scenes.stopped_car_12m_plan_5mps()  # car 4.5 m long: its rear at 9.75 m
    for backend in ("osqp", "qpsolvers", "nlp"):
        res = make_refiner(RefineConfig(backend=backend)).refine(inp)
        assert res.found, (backend, res.fallback_reason)
        assert res.violations_before.collision_knots > 0
        assert res.violations_after.collision_knots == 0, backend
        # the footprint front (LiDAR + 0.5 + 2.042 m) stays behind the car's rear (9.75 m)
        assert res.xy[:, 1].max() + 0.5 + 4.084 / 2 <= 9.75 + 1e-3, backend
        assert not res.violations_after.kinematics.any_violation, backend


def test_fcl_report_puts_exact_checks_in_both_violation_reports():
    """The stopped car 12 m ahead: fcl sees the learned plan hit it and the refined one clear."""
    inp = scenes.stopped_car_12m_plan_5mps()  # car 4.5 m long: its rear at 9.75 m
    plain = Refiner(RefineConfig()).refine(inp)
    assert plain.violations_before.exact is None and plain.fcl_time_s == 0.0
    res = Refiner(RefineConfig(fcl_report=True)).refine(inp)
    before, after = res.violations_before.exact, res.violations_after.exact
    assert before is not None and after is not None and res.fcl_time_s > 0
    assert before.hit_knots == res.violations_before.collision_knots > 0
    # the footprint front (0.5 + 2.042 m ahead) meets the car's rear (9.75 m) at 7.208 / 5 s
    assert before.first_contact_s == pytest.approx(7.208 / 5.0, abs=2e-3)
    assert after.hit_knots == 0 and after.swept_intervals == 0 and after.min_distance_m > 0
    np.testing.assert_array_equal(res.xy, plain.xy)


def test_a_time_limit_that_cannot_be_met_falls_back_with_its_status():
    """OSQP's wall-clock limit (off by default: it would make answers load-dependent)."""
    inp = scenes.stopped_car_12m_plan_5mps()
    res = Refiner(RefineConfig(time_limit_s=1e-6)).refine(inp)
    assert not res.found and res.status == "run time limit reached"
    assert "run time limit reached" in res.fallback_reason
    np.testing.assert_array_equal(res.plan_xy, inp.plan_xy)


def test_plan_with_refine_writes_raw_and_refined_plans_in_one_file(cv_plans, tmp_path, capsys):
    cache, raw_plans = cv_plans
    out = tmp_path / "cv_refined.jsonl"
    assert main(["plan", "--data", str(cache), "--planner", "constant-velocity",
                 "--out", str(out), "--refine"]) == 0  # fmt: skip
    assert "refined" in capsys.readouterr().out
    _, raw = read_plans(raw_plans)
    _, both = read_plans(out)
    assert [r.sample_token for r in both] == [r.sample_token for r in raw]
    for rec, raw_rec in zip(both, raw, strict=True):
        np.testing.assert_array_equal(rec.ego_plan, raw_rec.ego_plan)
        assert rec.refine_status is not None and rec.ego_plan_refined.shape == (6, 2)
    assert len(_rows(out.with_suffix(".refine.csv"))) == len(both)


def test_predicted_obstacles_weigh_modes_by_the_detection_score(cv_plans):
    """P(agent) x P(mode): a 5 % detection's modes fall below agent_score_threshold."""
    from ppad_opt.data.cache import open_cache
    from ppad_opt.jobs.refine import refine_input
    from ppad_opt.plans.format import AgentForecasts

    cache, plans = cv_plans
    _, records = read_plans(plans)
    c = open_cache(cache)
    fc = AgentForecasts(
        center_m=np.array([[0.0, 10.0, 0.0], [2.0, 5.0, 0.0]]),
        size_wlh_m=np.ones((2, 3)),
        yaw_rad=np.zeros(2),
        label=np.zeros(2, dtype=np.int64),
        modes_xy=np.zeros((2, 2, 6, 2)),
        scores=np.array([[0.5, 0.5], [0.9, 0.1]]),
        detection_score=np.array([1.0, 0.05]),
    )
    inp = refine_input(
        c.record(0), dataclasses.replace(records[0], agent_forecasts=fc), "predicted"
    )
    np.testing.assert_allclose(inp.agent_scores, [[0.5, 0.5], [0.045, 0.005]])
    assert (inp.agent_scores >= RefineConfig().agent_score_threshold).sum() == 2


def test_eval_of_refined_plans_reports_what_refinement_changed(cv_plans, tmp_path):
    """Accepted plans carry the refiner's knots; `ppad eval` re-checks them there and finds no
    kinematic violation; statuses, fallbacks, times and L2 shifts add up per sample."""
    from ppad_opt.evaluation.evaluate import evaluate
    from ppad_opt.evaluation.tables import format_tables
    from ppad_opt.metrics.metrics_config import MetricsConfig

    cache, plans = cv_plans
    out = tmp_path / "refined.jsonl"
    assert main(["refine", "--plans", str(plans), "--data", str(cache), "--out", str(out),
                 "--obstacles", "gt"]) == 0  # fmt: skip
    _, records = read_plans(out)
    for rec in records:
        fallback = rec.refine_status.startswith("fallback: ")
        assert (rec.refined_knots is None) == fallback
        if not fallback:  # the 0.5 s plan is the knots' resampling
            np.testing.assert_allclose(rec.refined_knots.xy[5::5], rec.ego_plan_refined)
    res = evaluate(cache, out, tmp_path / "eval", MetricsConfig(), progress=False)
    r = res.metrics["refine"]
    assert r["samples"] == len(records) == sum(r["status_counts"].values())
    assert r["accepted"] == sum(k is not None for k in (x.refined_knots for x in records))
    assert r["fallback_rate"] == pytest.approx(r["fallbacks"] / r["samples"])
    assert r["kinematics_accepted"]["samples"] == r["accepted"]
    assert r["kinematics_accepted"]["violating"] == 0
    # times come from the refine CSV next to the plans, into timing.json, not metrics.json
    ms = res.timing["refine_ms"]
    assert ms["samples"] == len(records) and ms["median"] > 0 and "refine_ms" not in r
    shifts = [float(np.linalg.norm(x.ego_plan_refined - x.ego_plan, axis=-1).mean())
              for x in records]  # fmt: skip
    assert r["l2_shift_m"]["all"]["mean"] == pytest.approx(float(np.mean(shifts)))
    assert r["l2_shift_m"]["all"]["max"] == pytest.approx(max(shifts))
    assert "predicted_collision" not in res.metrics  # constant-velocity makes no forecasts
    table = format_tables(res)
    assert "refinement of constant-velocity" in table and "L2 shift" in table
    assert max(len(line) for line in table.splitlines()) <= 100
