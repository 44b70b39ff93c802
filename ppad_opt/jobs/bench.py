"""`ppad bench ...`: benchmarks that print measured rates next to their targets.

`ppad bench refine`: the refine layer against bare OSQP, qpsolvers and ipopt (refine/bench.py).

`ppad bench closedloop`: CPU seconds per simulated second of each planner kind in the closed
loop (ppad_opt/closedloop/bench.py).

`ppad bench overfit`: the camera chain overfitting one demo scene (jobs/bench_overfit.py).

`ppad bench model`: the learned network (learned/bench/attention.py, learned/bench/network.py,
learned/bench/arithmetic.py): deformable attention through `grid_sample` against its per-point
loop reference, the `tiny` network's latency (iterative / one-shot) and training rate, the
arithmetic of both networks' stages, the `paper` network's size.

Timings are wall-clock on this process with OpenCV limited to one thread, so "one core"
targets are measured as such; machines are noisy, so compare numbers from one run.

Each benchmark writes its own files under `out` (`bench_outputs`, which `ppad bench` refuses
to replace without `--overwrite`); the bench preset's cache built there is shared and reused.
"""

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import cv2

from ppad_opt.atomic import atomic_write_json

if TYPE_CHECKING:
    from refine.bench import RefineBenchResult

WORLD_TARGET_SAMPLES_PER_S = 5.0  # issue: demo-size world, 6 cameras, one core
CONVERT_TARGET_SAMPLES_PER_S = 50.0  # issue: conversion without decoding images


BENCH_OUTPUTS = {  # benchmark -> (files, folders) it writes under --out
    "data": (("bench_data.json",), ("world", "cache")),
    "eval": (("bench_eval.json", "cv.jsonl"), ("eval",)),
    "refine": (("bench_refine.json", "bench_refine_samples.csv"), ()),
    "model": (("bench_model.json",), ()),
    "closedloop": (("bench_closedloop.json",), ()),
    "overfit": (
        ("bench_overfit.json", "bench_overfit_curve.csv", "bench_overfit_curve.png"),
        ("overfit",),
    ),
}


def bench_outputs(what: str, out: Path) -> list[tuple[Path, Literal["file", "dir"]]]:
    """The files and folders benchmark `what` writes under `out` (its scratch world and cache
    included; not the shared bench cache of `bench_cache`)."""
    if what not in BENCH_OUTPUTS:
        raise ValueError(f"unknown benchmark {what!r}: expected one of {sorted(BENCH_OUTPUTS)}")
    files, folders = BENCH_OUTPUTS[what]
    return [(out / f, "file") for f in files] + [(out / d, "dir") for d in folders]


def bench_data(out: Path, scenes: int) -> dict[str, float]:
    """World generation and conversion throughput on `scenes` demo-size val scenes (written
    to out/world and out/cache, replacing them; nothing else under `out` is touched)."""
    from dataclasses import replace

    from ppad_opt.data.converter import convert
    from ppad_opt.world.generate import generate_world
    from ppad_opt.world.presets import DEMO

    cv2.setNumThreads(1)
    cfg = replace(DEMO, name="bench-data", num_train_scenes=0, num_val_scenes=scenes)
    dataroot, cache = out / "world", out / "cache"
    world = generate_world(cfg, 0, dataroot, overwrite=True, progress=False)
    t0 = time.perf_counter()
    stats = convert(dataroot, cfg.version, cache, progress=False, overwrite=True)
    convert_s = time.perf_counter() - t0
    return {
        "samples": world.samples,
        "world_simulate_s": world.simulate_s,
        "world_export_s": world.export_s,
        "world_samples_per_s": world.samples_per_s,
        "convert_s": convert_s,
        "convert_load_s": stats.load_seconds,
        "convert_samples_per_s": stats.samples_per_s,
        "convert_samples_per_s_after_load": stats.convert_samples_per_s,
    }


EVAL_TARGET_SAMPLES = 6019  # nuScenes val keyframes
EVAL_TARGET_SECONDS = 20.0  # issue: all detectors, both conventions, this 2-core machine


def bench_cache(out: Path) -> Path:
    """The `bench` preset's val split as a cache under out/ (generated once, then reused)."""
    from ppad_opt.data.cache import CacheError, open_cache
    from ppad_opt.data.converter import convert
    from ppad_opt.world.generate import generate_world
    from ppad_opt.world.presets import BENCH

    cache = out / "bench_val_cache"
    try:
        open_cache(cache)
        return cache
    except CacheError:
        pass
    world = out / "bench_world"
    generate_world(BENCH, 0, world, overwrite=True, progress=True)
    convert(world, BENCH.version, cache, split="val", overwrite=True)
    return cache


def bench_eval_all(out: Path, data: Path | None, samples: int) -> dict[str, float]:
    """Metrics core on `samples` records (the cache repeated), then the whole `ppad eval`
    path (plans file, validation, metrics, kinematics, metrics.json/CSV) on the cache."""
    from ppad_opt.data.cache import open_cache
    from ppad_opt.evaluation.evaluate import evaluate
    from ppad_opt.jobs.plan import plan
    from ppad_opt.metrics.bench import bench_eval, constant_velocity_plan
    from ppad_opt.metrics.metrics_config import MetricsConfig
    from ppad_opt.planners import make_planner

    cfg = MetricsConfig()
    cache = open_cache(data if data is not None else bench_cache(out))
    t0 = time.perf_counter()
    base = [cache.record(i) for i in range(len(cache))]
    load_s = time.perf_counter() - t0
    records = [base[i % len(base)] for i in range(samples)]
    core = bench_eval(records, [constant_velocity_plan(r, cfg) for r in records], cfg)
    plans = plan(cache, make_planner(name="constant-velocity"), out / "cv.jsonl", progress=False)
    t1 = time.perf_counter()
    evaluate(cache, plans, out / "eval", cfg, progress=False)
    full_s = time.perf_counter() - t1
    return core | {
        "distinct_records": float(len(base)),
        "record_decode_ms": 1e3 * load_s / max(len(base), 1),
        "full_eval_samples": float(len(cache)),
        "full_eval_s": full_s,
        "full_eval_samples_per_s": len(cache) / full_s,
    }


REFINE_BENCH_SAMPLES = 300  # issue 4: the refine bench's default sample count
REFINE_BENCH_NLP_SAMPLES = 10  # the bicycle NLP is ~100x slower: only the first few samples


def bench_refine_all(
    out: Path, data: Path | None, samples: int, cpu: int | None, nlp_samples: int
) -> "RefineBenchResult":
    """`refine.bench.run_refine_bench` on `samples` noisy-plan inputs made from the records
    of `data` (default: the bench preset's val cache, built once under out/; records cycle
    with new noise), pinned to core `cpu`; writes bench_refine.json + bench_refine_samples.csv
    into out/."""
    from ppad_opt.data.cache import open_cache
    from refine.bench import bench_inputs, run_refine_bench
    from refine.config import RefineConfig

    cache = open_cache(data if data is not None else bench_cache(out))
    records = [cache.record(i) for i in range(len(cache))]
    inputs = bench_inputs(records, samples)
    return run_refine_bench(
        inputs, RefineConfig(), nlp_samples=nlp_samples, cpu=cpu, progress=True, out_dir=out
    )


MODEL_BENCH_SMALL = Path("configs/train/ppad_tiny.yaml")  # issue: latency and rate of `tiny`
MODEL_BENCH_LARGE = Path("configs/train/ppad_paper.yaml")  # issue: size of `paper`


def _bench_model(out: Path) -> int:
    """`ppad bench model`: deformable attention against its loop reference, then the `tiny`
    network's latency (iterative vs one-shot) and training rate and the `paper` network's
    size (learned/bench/attention.py, learned/bench/network.py)."""
    from dataclasses import asdict

    from learned.bench.attention import bench_deformable_attention, format_deformable_bench
    from learned.bench.network import bench_network, format_network_bench, network_record
    from learned.training.train_config import TrainConfig
    from ppad_opt.config import load_config

    deformable = bench_deformable_attention()
    print(format_deformable_bench(deformable))
    small = load_config(MODEL_BENCH_SMALL, TrainConfig)
    large = load_config(MODEL_BENCH_LARGE, TrainConfig)
    network = bench_network(small, large, MODEL_BENCH_SMALL.stem, MODEL_BENCH_LARGE.stem)
    print(format_network_bench(network))
    out.mkdir(parents=True, exist_ok=True)
    result = {"deformable_attention": asdict(deformable), "network": network_record(network)}
    atomic_write_json(out / "bench_model.json", result, indent=2)
    print(f"results: {out / 'bench_model.json'}")
    return 0


def run_bench(what: str, out: Path, args: argparse.Namespace) -> int:
    samples = getattr(args, "samples", None)
    if what == "refine":
        from refine.bench import format_refine_bench

        refined = bench_refine_all(
            out,
            getattr(args, "data", None),
            REFINE_BENCH_SAMPLES if samples is None else samples,
            getattr(args, "cpu", None),
            getattr(args, "nlp_samples", REFINE_BENCH_NLP_SAMPLES),
        )
        print(format_refine_bench(refined))
        print(f"results: {out / 'bench_refine.json'}, {out / 'bench_refine_samples.csv'}")
        return 0
    if what == "model":
        return _bench_model(out)
    if what == "overfit":
        from ppad_opt.jobs.bench_overfit import bench_overfit, format_overfit

        summary = bench_overfit(out, args.minutes, args.eval_every, tuple(args.overrides))
        print(format_overfit(summary))
        print(f"results: {out / 'bench_overfit.json'}, {out / 'bench_overfit_curve.png'}")
        return 0
    if what == "closedloop":
        from ppad_opt.closedloop.bench import bench_closedloop, format_closedloop_bench

        scenes = getattr(args, "scenes", None)
        result = bench_closedloop(out, scenes or 2, getattr(args, "cpu", None))
        print(format_closedloop_bench(result))
        print(f"results: {out / 'bench_closedloop.json'}")
        return 0
    if what == "eval":
        res = bench_eval_all(out, args.data, EVAL_TARGET_SAMPLES if samples is None else samples)
        target = EVAL_TARGET_SECONDS * res["samples"] / EVAL_TARGET_SAMPLES
        print(f"ppad bench eval: {int(res['samples'])} samples ({int(res['distinct_records'])} "
              "distinct bench-preset records repeated), detectors grid, grid_uniad, box + curb, "
              "conventions stp3 + uniad")  # fmt: skip
        print(f"metrics: {res['seconds']:.1f} s wall ({res['samples_per_s']:.0f} samples/s, "
              f"{res['cpu_seconds']:.1f} s CPU), target <= {target:.0f} s: "
              f"{'yes' if res['seconds'] <= target else 'NO'}; peak memory "
              f"{res['peak_rss_mb']:.0f} MB (target < 2048)")  # fmt: skip
        print(f"whole `ppad eval` path incl. plans I/O, validation, kinematics, files: "
              f"{res['full_eval_samples_per_s']:.0f} samples/s on "
              f"{int(res['full_eval_samples'])} samples; cache record decoding "
              f"{res['record_decode_ms']:.2f} ms/record")  # fmt: skip
        atomic_write_json(out / "bench_eval.json", res, indent=2)
        print(f"results: {out / 'bench_eval.json'}")
        return 0
    if what != "data":
        raise ValueError(f"unknown benchmark {what!r}")
    res = bench_data(out, args.scenes)
    rows = [
        ("world generation (sim + 6 cams + lidar + export)", res["world_samples_per_s"],
         WORLD_TARGET_SAMPLES_PER_S),
        ("conversion (devkit -> cache, incl. loading)", res["convert_samples_per_s"],
         CONVERT_TARGET_SAMPLES_PER_S),
    ]  # fmt: skip
    print(f"ppad bench data: {int(res['samples'])} demo-size keyframe samples")
    print(f"{'stage':<52}{'samples/s':>10}{'target':>8}  ok")
    for name, rate, target in rows:
        print(f"{name:<52}{rate:>10.1f}{target:>8.0f}  {'yes' if rate >= target else 'NO'}")
    print(
        f"world: simulate {res['world_simulate_s']:.1f} s, "
        f"render+export {res['world_export_s']:.1f} s;"
        f" conversion: {res['convert_s']:.1f} s of which loading {res['convert_load_s']:.1f} s"
    )
    atomic_write_json(out / "bench_data.json", res, indent=2)
    print(f"results: {out / 'bench_data.json'}")
    return 0
