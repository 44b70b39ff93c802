"""`ppad bench refine` (refine/bench.py, ppad_opt/jobs/bench.py) on the tiny world's val split.

The numbers are not checked against the targets here (that is the bench's job), only that a
run finishes, writes its JSON and CSV, reports finite numbers and prints every target.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.cli import main
from ppad_opt.data.cache import open_cache
from ppad_opt.data.converter import convert
from refine import RefineConfig
from refine.bench import (
    BENCH_TARGETS,
    RefineBenchResult,
    bench_inputs,
    format_refine_bench,
    run_refine_bench,
)


@pytest.fixture(scope="module")
def tiny_val_cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench_refine") / "val"
    convert(tiny_world, "v1.0-mini", out, split="val", progress=False)
    return out


@pytest.fixture(scope="module")
def bench_run(tiny_val_cache: Path, tmp_path_factory: pytest.TempPathFactory):
    cache = open_cache(tiny_val_cache)
    records = [cache.record(i) for i in range(len(cache))]
    inputs = bench_inputs(records, 10, seed=3)
    out = tmp_path_factory.mktemp("bench_refine_out")
    cores = os.sched_getaffinity(0)
    res = run_refine_bench(inputs, RefineConfig(), nlp_samples=1, cpu=min(cores),
                           progress=False, out_dir=out)  # fmt: skip
    assert os.sched_getaffinity(0) == cores  # the pin is undone afterwards
    return inputs, res, out


def test_bench_inputs_cycle_records_with_new_noise(tiny_val_cache: Path):
    cache = open_cache(tiny_val_cache)
    records = [cache.record(i) for i in range(len(cache))]
    usable = [r for r in records if r.fut_valid]
    inputs = bench_inputs(records, 2 * len(usable) + 1)
    assert len(inputs) == 2 * len(usable) + 1
    first, again = inputs[0], inputs[len(usable)]
    assert first.sample_token.split("#")[0] == again.sample_token.split("#")[0]
    assert first.sample_token != again.sample_token
    assert not np.allclose(first.plan_xy, again.plan_xy)
    gt = np.asarray(usable[0].ego_future.xy)
    assert np.abs(first.plan_xy - gt).max() > 0  # noisy, not the GT itself
    with pytest.raises(ValueError, match="complete GT future"):
        bench_inputs([r for r in records if not r.fut_valid], 3)


def test_run_refine_bench_finishes_with_finite_numbers(bench_run):
    inputs, res, _ = bench_run
    assert isinstance(res, RefineBenchResult)
    s = res.summary
    assert s.samples == len(res.samples) == len(inputs) == 10
    assert s.cpu == min(os.sched_getaffinity(0))
    assert sum(s.status_counts.values()) == 10 and s.solved == sum(r.found for r in res.samples)
    names = {t.name for t in s.timings}
    assert {"refiner", "osqp-bare", "qpsolvers-osqp", "ipopt", "nlp"} <= names
    for t in s.timings:
        assert t.samples > 0 and math.isfinite(t.median_ms) and t.p95_ms >= t.median_ms > 0
    rates = [s.fallback_rate, s.kinematic_before, s.kinematic_after, s.collision_sat_before,
             s.collision_sat_after, s.collision_fcl_before, s.collision_fcl_after,
             s.collision_fcl_swept_before, s.collision_fcl_swept_after]  # fmt: skip
    assert all(0.0 <= r <= 1.0 for r in rates)
    for value in (s.ratio_to_bare_osqp, s.ratio_qpsolvers_osqp, s.ratio_ipopt):
        assert math.isfinite(value) and value > 0
    assert s.solved > 0 and s.objective_gap_samples > 0
    assert 0.0 <= s.objective_gap_share <= 1.0 and 0.0 <= s.hard_violation_after <= 1.0
    assert {c.name for c in s.checks} == set(BENCH_TARGETS) - {"objective_gap"}
    for r in res.samples:
        assert r.refine_ms > 0 and r.solvers, r.sample_token
        if r.found:
            assert math.isfinite(r.objective) and r.objective >= 0
        # fcl at the knots never misses what SAT finds (touching only adds), and swept >= knots
        assert r.collision_before.fcl >= r.collision_before.sat
        assert r.collision_after.fcl_swept >= r.collision_after.fcl
    assert res.samples[0].nlp is not None and all(r.nlp is None for r in res.samples[1:])


def test_run_refine_bench_writes_json_and_csv(bench_run):
    _, res, out = bench_run
    doc = json.loads((out / "bench_refine.json").read_text())  # strict JSON: NaN -> null
    assert doc["summary"]["samples"] == 10 and doc["targets"] == BENCH_TARGETS
    assert doc["config"]["scp_passes"] == res.config.scp_passes
    assert not list(out.glob(".*tmp*"))  # atomic writes leave no temporary siblings
    with open(out / "bench_refine_samples.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 10
    assert {"sample_token", "refine_ms", "osqp-bare.ms", "ipopt.objective", "objective_gap",
            "collision_fcl_swept_after"} <= set(rows[0])  # fmt: skip
    assert all(float(r["refine_ms"]) > 0 for r in rows)


def test_a_core_outside_the_affinity_is_refused_by_name(tiny_val_cache: Path):
    cache = open_cache(tiny_val_cache)
    inputs = bench_inputs([cache.record(i) for i in range(len(cache))], 1)
    with pytest.raises(ValueError, match="cpu 100000"):
        run_refine_bench(inputs, cpu=100000, progress=False)


def test_table_names_every_target_with_a_mark(bench_run):
    _, res, _ = bench_run
    table = format_refine_bench(res)
    for needle in ("median ms", "Refiner / bare osqp", "qpsolvers-osqp / Refiner",
                   "ipopt / Refiner", "objective within 1.0% of ipopt", "fallback rate",
                   "hard-row violation", "kinematic violation before -> after",
                   "fcl continuous", "<= 3", "<= 1.5", ">= 99.0%", "targets met"):  # fmt: skip
        assert needle in table, needle
    marks = sum(line.rstrip().endswith((" yes", " NO")) for line in table.splitlines())
    assert marks == len(res.summary.checks)


def test_ppad_bench_refine_prints_the_table_and_the_files(
    tiny_val_cache: Path, tmp_path: Path, capsys
):
    out = tmp_path / "bench"
    code = main(["bench", "refine", "--data", str(tiny_val_cache), "--samples", "4",
                 "--out", str(out), "--nlp-samples", "0"])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert "ppad bench refine: 4 samples" in text and "targets met" in text
    assert str(out / "bench_refine.json") in text and (out / "bench_refine_samples.csv").exists()


def test_bench_reports_the_one_pass_share_and_the_excess_between_knots(bench_run):
    """The share of samples accepted in one SCP pass, and the worst kinematic excess of the
    accepted trajectories sampled every 10 ms, with a piqp row among the solvers."""
    _, res, _ = bench_run
    s = res.summary
    solved = [r for r in res.samples if r.found]
    assert s.one_pass_share == sum(r.found and r.scp_passes == 1 for r in res.samples) / s.samples
    assert all(math.isfinite(r.between_knot_excess) and r.between_knot_excess >= 0 for r in solved)
    assert all(math.isnan(r.between_knot_excess) for r in res.samples if not r.found)
    assert s.between_knot_excess_max == max(r.between_knot_excess for r in solved)
    assert s.timing("qpsolvers-piqp") is not None
    text = format_refine_bench(res)
    assert "solved in one SCP pass" in text and "between knots (every 10 ms)" in text
    passes = sum(r.scp_passes for r in res.samples)
    assert s.rescued_pass_share == sum(r.rescued_passes for r in res.samples) / passes
    assert s.rescued_sample_share == sum(r.rescued_passes > 0 for r in res.samples) / s.samples
    assert "solved by the stall solver" in text and "then piqp" in text
