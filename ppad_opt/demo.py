"""`ppad demo` / `make demo`: the end-to-end job on the embedded demo world.

Generate the seeded demo world (a nuScenes v1.0-trainval dataroot), convert its train and val
splits with the devkit, summarise both caches; plan the val split with the shipped PPAD `tiny`
checkpoint (`checkpoints/ppad_tiny_demo.pt`, camera perception, trained on this world's train
split: `checkpoints/README.md`), refine every plan with the OSQP layer against the network's
own forecasts, and write the constraint-violation report (`ppad_opt.report`); train the
ego-MLP shortcut baseline, plan with it and with the `gt`, `constant-velocity` and
`go-straight` baselines; print one table of all of them, raw and refined (every convention and
detector, GT floor, kinematics, collisions with predicted agents, the refiner's statuses),
and where the report is. The world, caches and the ego-MLP checkpoint are reused when they
exist (resumable), unless `overwrite`; plans, refinement, evaluation and report are recomputed.
"""

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ppad_opt.atomic import atomic_write_json
from ppad_opt.config import config_hash
from ppad_opt.data.cache import CacheError, open_cache
from ppad_opt.data.converter import convert
from ppad_opt.data.summary import dataset_summary, format_summary
from ppad_opt.world.generate import generate_world
from ppad_opt.world.presets import DEMO


def _world_is_current(dataroot: Path, seed: int) -> bool:
    meta = dataroot / "ppad_world.json"
    if not meta.exists():
        return False
    info = json.loads(meta.read_text())
    return bool(f"/{config_hash(DEMO)}/{seed}" in str(info.get("namespace", "")))


def run_demo(out: Path, seed: int = 0, overwrite: bool = False) -> int:
    """Run the demo into `out`; prints the summaries and returns the exit status."""
    dataroot = out / "world"
    new_world = overwrite or not _world_is_current(dataroot, seed)
    if new_world:
        stats = generate_world(DEMO, seed, dataroot, overwrite=True)
        print(f"world: {stats.samples} samples in {stats.scenes} scenes, "
              f"{stats.samples_per_s:.1f} samples/s -> {dataroot}")  # fmt: skip
    else:
        print(f"world: {dataroot} is up to date (seed {seed})")
    summaries = {}
    for split in ("train", "val"):
        cache_dir = out / "cache" / split
        try:
            cache = open_cache(cache_dir)
            fresh = new_world
        except CacheError:
            fresh = True
        if fresh:
            convert(dataroot, DEMO.version, cache_dir, split=split, overwrite=True)
            cache = open_cache(cache_dir)
        summary = dataset_summary(cache)
        summaries[split] = asdict(summary) | {"turn_fraction": summary.turn_fraction}
        print(format_summary(summary, title=f"demo {split} ({cache_dir})"))
    atomic_write_json(out / "summary.json", summaries, indent=2)
    print(f"summary written to {out / 'summary.json'}")
    _baselines(out, retrain=new_world or overwrite)
    return 0


REPO = Path(__file__).resolve().parents[1]
EGO_MLP_CONFIG = REPO / "configs" / "train" / "ego_mlp.yaml"
SHIPPED_CHECKPOINT = REPO / "checkpoints" / "ppad_tiny_demo.pt"


def _baselines(out: Path, retrain: bool) -> None:
    """Train the ego-MLP (if needed), plan val with every baseline, evaluate side by side."""
    import shutil

    from learned.train_config import TrainConfig
    from learned.trainer import train
    from ppad_opt.config import apply_overrides, load_config
    from ppad_opt.eval_report import compare_tables
    from ppad_opt.evaluate import evaluate
    from ppad_opt.metrics.metrics_config import MetricsConfig
    from ppad_opt.pipeline import plan
    from ppad_opt.planners import BASELINES, make_planner

    run_dir = out / "ego_mlp"
    if retrain or not (run_dir / "checkpoints" / "latest").exists():
        shutil.rmtree(run_dir, ignore_errors=True)
        cfg = apply_overrides(
            load_config(EGO_MLP_CONFIG, TrainConfig),
            [f"data.train_cache={out / 'cache' / 'train'}",
             f"data.val_cache={out / 'cache' / 'val'}", f"output_dir={run_dir}"],
        )  # fmt: skip
        result = train(cfg)
        print(f"ego-mlp: trained {result.step} steps in {result.wall_s:.1f} s -> {run_dir}")
    val = open_cache(out / "cache" / "val")
    results = {"ppad": _ppad(out, val)}
    planners = {name: make_planner(name=name) for name in BASELINES}
    planners["ego-mlp"] = make_planner(checkpoint=run_dir)
    for name, planner in planners.items():
        plans = plan(val, planner, out / "plans" / f"{name}.jsonl", progress=False)
        results[name] = evaluate(val, plans, out / "eval" / name, MetricsConfig(), progress=False)
    print(compare_tables(results))
    print(f"plans: {out / 'plans'}; metrics.json and per_sample.csv per planner: {out / 'eval'}")
    print(f"report (raw vs refined PPAD plans): {out / 'report' / 'summary.html'}")


def _ppad(out: Path, val: Any) -> Any:
    """Plan val with the shipped checkpoint, refine against its forecasts, write the report;
    returns the plans' `EvalResult` (`out/report/eval`)."""
    from ppad_opt.pipeline import plan
    from ppad_opt.planners import make_planner
    from ppad_opt.refine_pipeline import refine_plans
    from ppad_opt.report import build_report
    from refine.config import RefineConfig

    if not SHIPPED_CHECKPOINT.is_file():
        raise FileNotFoundError(
            f"the shipped PPAD checkpoint {SHIPPED_CHECKPOINT} is missing (a partial checkout?); "
            "checkpoints/README.md says how it was trained"
        )
    plans = plan(val, make_planner(checkpoint=SHIPPED_CHECKPOINT), out / "plans" / "ppad.jsonl")
    s = refine_plans(val, plans, plans, RefineConfig(), "predicted", workers=1)
    print(f"ppad: refined {s.samples} plans, median {s.median_ms:.1f} ms per sample, fallback "
          f"{100 * s.fallback_rate:.1f}%")  # fmt: skip
    result = build_report(val, plans, out / "report").evaluation
    _perception_floor(out, val)
    return result


def _perception_floor(out: Path, val: Any) -> None:
    """Print what the ground truth itself scores as predictions (1, 1, 1, 0 by construction
    of the metrics): the scale for the checkpoint's perception numbers in the table."""
    from ppad_opt.metrics.perception_eval import (
        gt_attributes,
        gt_perception_records,
        perception_metrics,
    )

    idx = list(range(len(val)))
    gt = perception_metrics(val, list(zip(idx, gt_perception_records(val, idx), strict=True)),
                            out / "perception_gt", attributes=gt_attributes(val, idx))  # fmt: skip
    if gt is None or gt.detection is None or gt.map_ap is None:
        return
    m = gt.to_dict()["motion"]["vehicle"]
    print(f"perception of the GT itself (the ceiling): NDS {gt.detection.nds:.3f}, mAP "
          f"{gt.detection.mean_ap:.3f}, map mAP {gt.map_ap.mean_ap:.3f}, vehicle minADE "
          f"{m['min_ade_m']:.3f} m")  # fmt: skip
