"""Throughput of the planning metrics: `bench_eval(records, plans, cfg) -> dict`.

Times `evaluate_sample` (all detectors, curb) + `PlanningAccumulator.add` (both conventions,
GT floor, slices) + `result()` over in-memory records, on one process. The issue's target:
6019 samples (nuScenes val size) in <= 20 s on the 2-core dev machine, peak RSS < 2 GB.

    python -m ppad_opt.metrics.bench --cache CACHE [--samples 6019]

repeats the cache's records up to `--samples`, evaluates a constant-velocity plan (the ego
velocity at t0 held for 3 s) and writes the result as JSON to stdout.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from collections.abc import Sequence

import numpy as np

from ppad_opt.metrics.aggregate import PlanningAccumulator
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.metrics.sample_metrics import evaluate_sample
from ppad_opt.types import SampleRecord

__all__ = ["EVAL_TARGET_SAMPLES", "EVAL_TARGET_SECONDS", "bench_eval", "constant_velocity_plan"]

EVAL_TARGET_SAMPLES = 6019  # nuScenes val keyframes
EVAL_TARGET_SECONDS = 20.0  # issue 3: all detectors, both conventions, 2-core machine
EVAL_TARGET_RSS_MB = 2048.0  # issue 3: memory stays under 2 GB


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def constant_velocity_plan(record: SampleRecord, cfg: MetricsConfig) -> np.ndarray:
    """(T, 2) the ego velocity at t0 (planning frame) held for T steps [m]."""
    steps = cfg.step_dt_s * np.arange(1, cfg.num_steps + 1)
    return steps[:, None] * np.asarray(record.ego_state.velocity_mps, float)[None, :]


def bench_eval(
    records: Sequence[SampleRecord], plans: Sequence[np.ndarray], cfg: MetricsConfig
) -> dict[str, float]:
    """Evaluate plans[i] (T, 2) on records[i]; returns samples, seconds (wall), cpu_seconds
    (this process), samples_per_s (wall), seconds_per_sample_ms, peak_rss_mb (process peak so
    far, including loading the records)."""
    if len(records) != len(plans):
        raise ValueError(f"bench_eval: {len(records)} records but {len(plans)} plans")
    acc = PlanningAccumulator(cfg)
    t0, c0 = time.perf_counter(), time.process_time()
    for record, plan in zip(records, plans, strict=True):
        acc.add(evaluate_sample(record, plan, cfg))
    acc.result()
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = len(records)
    return {
        "samples": float(n),
        "seconds": seconds,
        "cpu_seconds": cpu,
        "samples_per_s": n / seconds if seconds > 0 else float("inf"),
        "seconds_per_sample_ms": 1e3 * seconds / max(n, 1),
        "peak_rss_mb": _peak_rss_mb(),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry (see the module docstring)."""
    from ppad_opt.data.cache import open_cache

    p = argparse.ArgumentParser(prog="python -m ppad_opt.metrics.bench")
    p.add_argument("--cache", required=True, help="a converted cache directory")
    p.add_argument("--samples", type=int, default=EVAL_TARGET_SAMPLES)
    args = p.parse_args(argv)
    cfg = MetricsConfig()
    cache = open_cache(args.cache)
    base = [cache.record(i) for i in range(len(cache))]
    records = [base[i % len(base)] for i in range(args.samples)]
    plans = [constant_velocity_plan(r, cfg) for r in records]
    res = bench_eval(records, plans, cfg)
    res["distinct_records"] = float(len(base))
    res["target_seconds"] = EVAL_TARGET_SECONDS * res["samples"] / EVAL_TARGET_SAMPLES
    sys.stdout.write(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
