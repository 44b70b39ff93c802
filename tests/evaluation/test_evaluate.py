"""`evaluate` end to end on the tiny world: plan -> eval for the baselines, hand-derivable
numbers, the metrics.json schema, per_sample.csv, skip-invalid counts, tables, and a 2-process
torchrun evaluation that writes byte-identical files to a 1-process one."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.data.cache import Cache
from ppad_opt.evaluation.evaluate import (
    METRICS_FILE,
    PER_SAMPLE_FILE,
    TIMING_FILE,
    EvalResult,
    evaluate,
)
from ppad_opt.evaluation.tables import compare_tables, format_tables
from ppad_opt.jobs.plan import plan, plans_header
from ppad_opt.metrics.metrics_config import DETECTORS, MetricsConfig
from ppad_opt.planners import BASELINES, GTPlanner
from ppad_opt.plans.format import PlanRecord, PlansError, read_plans, write_plans
from tests.planners.tiny_cache import convert_tiny_world

CFG = MetricsConfig()
HORIZONS = {"1s", "2s", "3s", "avg"}
BLOCK = {"samples", "l2", *(f"collision_{d}" for d in DETECTORS), "curb"}
TOP = {"metric_version", "convention", "gt_floor", "flags", "samples", "slices", "kinematics",
       "plans", "config"}  # fmt: skip
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("eval") / "cache")


@pytest.fixture(scope="module")
def plans_dir(cache: Cache, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plans")
    for name, cls in BASELINES.items():
        plan(cache, cls(), out / f"{name}.jsonl", progress=False)
    return out


@pytest.fixture(scope="module")
def results(cache: Cache, plans_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("results")
    return {
        name: evaluate(cache, plans_dir / f"{name}.jsonl", out / name, CFG, progress=False)
        for name in BASELINES
    }


def shifted_plans(cache: Cache, path: Path, refined_offset: tuple[float, float] | None) -> Path:
    """GT plans + (1, 0) m as the raw plan, optionally GT + `refined_offset` as the refined."""
    planner = GTPlanner()
    records = []
    for r in planner.plan_cache(cache, range(len(cache))):
        refined = None if refined_offset is None else r.ego_plan + np.array(refined_offset)
        shifted = r.ego_plan + np.array([1.0, 0.0])
        records.append(
            dataclasses.replace(
                r, ego_plan=shifted, ego_plan_refined=refined, refine_status="solved"
            )
        )
    return write_plans(path, plans_header(cache, planner), records)


def test_gt_plans_score_zero_l2_and_zero_collision(results: dict[str, EvalResult]) -> None:
    m = results["gt"].metrics
    for conv in ("stp3", "uniad"):
        raw = m["convention"][conv]["raw"]
        assert raw["l2"] == dict.fromkeys(HORIZONS, 0.0)
        for key in BLOCK - {"samples", "l2"}:
            assert raw[key] == dict.fromkeys(HORIZONS, 0.0), (conv, key)


def test_constant_velocity_l2_by_hand(cache: Cache, results: dict[str, EvalResult]) -> None:
    per_sample = []
    for i in range(len(cache)):
        r = cache.record(i)
        if r.fut_valid:
            t = 0.5 * np.arange(1, 7)[:, None]
            per_sample.append(
                np.linalg.norm(r.ego_state.velocity_mps * t - r.ego_future.xy, axis=1)
            )
    errors = np.array(per_sample)  # (N_valid, 6)
    l2 = results["constant-velocity"].metrics["convention"]["stp3"]["raw"]["l2"]
    for k, n in (("1s", 2), ("2s", 4), ("3s", 6)):
        assert l2[k] == pytest.approx(errors[:, :n].mean(axis=1).mean(), rel=1e-12)
    assert l2["3s"] > 0.5


def test_metrics_json_schema(results: dict[str, EvalResult]) -> None:
    res = results["constant-velocity"]
    on_disk = json.loads((res.out_dir / METRICS_FILE).read_text())
    assert on_disk == json.loads(json.dumps(res.metrics))
    assert set(on_disk) == TOP
    for conv in ("stp3", "uniad"):
        assert set(on_disk["convention"][conv]) == {"raw"}
        block = on_disk["convention"][conv]["raw"]
        assert set(block) == BLOCK
        assert all(set(block[k]) == HORIZONS for k in BLOCK - {"samples"})
        assert set(on_disk["gt_floor"][conv]) == BLOCK - {"l2"}
    assert set(on_disk["flags"]) == {"ego_status_in_bev", "ego_status_in_planner", "command_source"}
    assert on_disk["flags"]["ego_status_in_planner"] is True
    assert set(on_disk["samples"]) == {"evaluated", "fut_valid", "skipped", "skipped_reasons",
                                       "ignored_records", "refine_status"}  # fmt: skip
    assert on_disk["samples"]["evaluated"] == 20 and on_disk["samples"]["skipped"] == 0
    assert on_disk["convention"]["uniad"]["raw"]["samples"] == 20
    assert on_disk["convention"]["stp3"]["raw"]["samples"] == on_disk["samples"]["fut_valid"]
    assert "command:left" in on_disk["slices"] and "speed:0-5" in on_disk["slices"]
    assert set(on_disk["kinematics"]) == {"raw"}
    kin = on_disk["kinematics"]["raw"]
    assert set(kin) == {"samples", "knot_dt_s", "limits", "any_violation_rate", "quantities",
                        "fut_valid"}  # fmt: skip
    assert set(kin["fut_valid"]) == {"samples", "any_violation_rate", "quantities"}
    assert kin["fut_valid"]["samples"] == on_disk["samples"]["fut_valid"]
    assert "seconds" not in json.dumps(on_disk)
    assert set(json.loads((res.out_dir / TIMING_FILE).read_text())) == {
        "seconds", "samples_per_s", "world_size", "distributed_init_s"}  # fmt: skip


def test_per_sample_csv_has_one_row_per_sample(cache: Cache, results: dict) -> None:
    with open(results["gt"].out_dir / PER_SAMPLE_FILE, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(cache)
    assert [r["sample_token"] for r in rows] == list(cache.tokens)
    assert {r["plan"] for r in rows} == {"raw"}
    row = rows[0]
    for col in ("scene", "frame", "command", "speed_mps", "fut_valid", "l2_1", "l2_6",
                "col_grid_1", "col_box_6", "gt_col_grid_uniad_3", "curb_2",
                "kin_any_violation", "kin_jerk_violated"):  # fmt: skip
        assert col in row, col
    assert row["command"] in {"left", "right", "straight"}


def test_raw_and_refined_side_by_side(cache: Cache, tmp_path: Path) -> None:
    path = shifted_plans(cache, tmp_path / "p.jsonl", refined_offset=(0.0, 0.0))
    res = evaluate(cache, path, tmp_path / "out", CFG, progress=False)
    stp3 = res.metrics["convention"]["stp3"]
    assert stp3["raw"]["l2"] == pytest.approx(dict.fromkeys(HORIZONS, 1.0), abs=1e-12)
    assert stp3["refined"]["l2"] == dict.fromkeys(HORIZONS, 0.0)
    # uniad at step n averages over all samples with masked (0) steps without GT
    valid = np.array([cache.record(i).ego_future.valid for i in range(len(cache))])
    uniad = res.metrics["convention"]["uniad"]["raw"]["l2"]
    assert uniad["3s"] == pytest.approx(valid[:, 5].mean(), abs=1e-12)
    assert res.metrics["samples"]["refine_status"] == {"solved": len(cache)}
    assert set(res.metrics["kinematics"]) == {"raw", "refined"}
    with open(tmp_path / "out" / PER_SAMPLE_FILE, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * len(cache)
    assert [r["plan"] for r in rows[:2]] == ["raw", "refined"]
    table = format_tables(res)
    assert "gt (refined)" in table


def test_invalid_plans_refused_or_skipped_and_counted(cache: Cache, tmp_path: Path) -> None:
    header, records = read_plans(shifted_plans(cache, tmp_path / "ok.jsonl", None))
    bad = records[4].ego_plan.copy()
    bad[0, 0] = np.nan
    records[4] = dataclasses.replace(records[4], ego_plan=bad)
    records = records[:10] + records[11:]
    path = write_plans(tmp_path / "bad.jsonl", header, records)
    with pytest.raises(PlansError, match=rf"sample '{cache.tokens[4]}', field 'ego_plan'"):
        evaluate(cache, path, tmp_path / "out", CFG, progress=False)
    assert not (tmp_path / "out").exists()
    res = evaluate(cache, path, tmp_path / "out", CFG, skip_invalid=True, progress=False)
    s = res.metrics["samples"]
    assert (s["evaluated"], s["skipped"]) == (len(cache) - 2, 2)
    assert s["skipped_reasons"] == {"ego_plan: non_finite": 1, "sample_token: missing": 1}
    assert res.metrics["convention"]["uniad"]["raw"]["samples"] == len(cache) - 2
    assert "2 skipped" in format_tables(res)


def test_nothing_valid_is_an_error(cache: Cache, tmp_path: Path) -> None:
    header, records = read_plans(shifted_plans(cache, tmp_path / "ok.jsonl", None))
    records = [dataclasses.replace(r, ego_plan=np.zeros((2, 2))) for r in records]
    path = write_plans(tmp_path / "bad.jsonl", header, records)
    with pytest.raises(PlansError, match="no valid plans"):
        evaluate(cache, path, tmp_path / "out", CFG, skip_invalid=True, progress=False)


def test_tables(results: dict[str, EvalResult]) -> None:
    table = compare_tables(results)
    for text in ("stp3", "uniad", "ST-P3 / VAD / PPAD", "UniAD", "GT floor", "grid_uniad",
                 "box", "curb", "L2", "ego_status_in_planner=True", "command_source=none",
                 "kinematic violations", *BASELINES):  # fmt: skip
        assert text in table, text
    assert table.count("GT floor") == 4  # one row per collision / curb block, one dataset
    one = format_tables(results["gt"])
    assert "constant-velocity" not in one and "20 samples" in one
    assert max(len(line) for line in table.splitlines()) <= 100


def test_two_process_torchrun_equals_one_process(cache: Cache, tmp_path: Path) -> None:
    path = shifted_plans(cache, tmp_path / "p.jsonl", refined_offset=(0.3, -0.2))
    evaluate(cache, path, tmp_path / "one", CFG, progress=False)
    script = tmp_path / "run_eval.py"
    script.write_text(
        textwrap.dedent("""
        import sys
        from pathlib import Path
        from ppad_opt.evaluation.evaluate import evaluate
        from ppad_opt.metrics.metrics_config import MetricsConfig
        res = evaluate(sys.argv[1], sys.argv[2], sys.argv[3], MetricsConfig(), progress=False)
        assert res.world_size == 2, res.world_size
        n = res.metrics["samples"]["evaluated"]
        Path(sys.argv[3], f"rank{res.rank}.txt").write_text(f"{n}")
    """)
    )
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    env["PYTHONPATH"] = str(REPO)
    env["OMP_NUM_THREADS"] = "1"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(script), str(cache.path), str(path), str(tmp_path / "two")]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, check=False)
    assert out.returncode == 0, out.stdout + out.stderr
    for rank in (0, 1):  # every rank returns the gathered result
        assert (tmp_path / "two" / f"rank{rank}.txt").read_text() == str(len(cache))
    for name in (METRICS_FILE, PER_SAMPLE_FILE):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    assert json.loads((tmp_path / "two" / TIMING_FILE).read_text())["world_size"] == 2


def test_plan_record_type_is_what_eval_reads(plans_dir: Path) -> None:
    _, records = read_plans(plans_dir / "go-straight.jsonl")
    assert all(isinstance(r, PlanRecord) and r.ego_plan.shape == (6, 2) for r in records)
