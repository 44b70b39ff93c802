"""End to end on the converted tiny world: the oracle scores zero, a naive planner does not."""

import json
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.data.cache import open_cache
from ppad_opt.data.converter import convert
from ppad_opt.metrics import (
    DETECTORS,
    MetricsConfig,
    PlanningAccumulator,
    evaluate_plans,
    sample_row,
)
from ppad_opt.metrics.bench import bench_eval, constant_velocity_plan

CFG = MetricsConfig()


@pytest.mark.slow
def test_tiny_world_cache_end_to_end(tiny_world: Path, tmp_path: Path):
    convert(tiny_world, "v1.0-mini", tmp_path / "cache", progress=False)
    cache = open_cache(tmp_path / "cache")
    records = [cache.record(i) for i in range(len(cache))]
    gt_acc, cv_acc = PlanningAccumulator(CFG), PlanningAccumulator(CFG)
    for r in records:
        gt_plan = np.where(r.ego_future.valid[:, None], r.ego_future.xy, 0.0)
        gt_m, cv_m = evaluate_plans(r, [gt_plan, constant_velocity_plan(r, CFG)], CFG)
        gt_acc.add(gt_m)
        cv_acc.add(cv_m)
        assert set(sample_row(gt_m)) == set(sample_row(cv_m))
    gt, cv = gt_acc.result(), cv_acc.result()
    n_valid = sum(r.fut_valid for r in records)
    assert 0 < n_valid < len(records)  # the tiny world has partial futures at scene ends
    assert gt.conventions["stp3"].samples == n_valid
    assert gt.conventions["uniad"].samples == len(records)
    for conv in ("stp3", "uniad"):
        res = gt.conventions[conv]
        assert all(v == 0 for v in res.l2.values())
        assert all(v == 0 for d in DETECTORS for v in res.collision[d].values())
        # the constant-velocity plan drifts from the expert
        assert cv.conventions[conv].l2["3s"] > 0
        assert cv.gt_floor == gt.gt_floor  # the floor depends on the GT only
    # frames are consistent: the expert does not drive through the exact GT boxes
    assert gt.gt_floor["stp3"]["box"]["avg"] < 0.02
    json.dumps(cv.to_dict(), allow_nan=False)
    stats = bench_eval(records, [constant_velocity_plan(r, CFG) for r in records], CFG)
    assert stats["samples"] == len(records) and stats["samples_per_s"] > 0
