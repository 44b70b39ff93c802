"""`ppad bench ...`: benchmarks that print measured rates next to their targets.

Timings are wall-clock on this process with OpenCV limited to one thread, so "one core"
targets are measured as such; machines are noisy, so compare numbers from one run.
"""

import argparse
import shutil
import time
from pathlib import Path

import cv2

from ppad_opt.atomic import atomic_write_json

WORLD_TARGET_SAMPLES_PER_S = 5.0  # issue: demo-size world, 6 cameras, one core
CONVERT_TARGET_SAMPLES_PER_S = 50.0  # issue: conversion without decoding images


def bench_data(out: Path, scenes: int) -> dict[str, float]:
    """World generation and conversion throughput on `scenes` demo-size val scenes."""
    from dataclasses import replace

    from ppad_opt.data.converter import convert
    from ppad_opt.world.generate import generate_world
    from ppad_opt.world.presets import DEMO

    cv2.setNumThreads(1)
    cfg = replace(DEMO, name="bench-data", num_train_scenes=0, num_val_scenes=scenes)
    dataroot, cache = out / "world", out / "cache"
    shutil.rmtree(out, ignore_errors=True)
    world = generate_world(cfg, 0, dataroot, progress=False)
    t0 = time.perf_counter()
    stats = convert(dataroot, cfg.version, cache, progress=False)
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


def run_bench(what: str, out: Path, args: argparse.Namespace) -> int:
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
