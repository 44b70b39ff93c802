"""`ppad demo` / `make demo`: the end-to-end job on the embedded demo world.

Generate the seeded demo world (a nuScenes v1.0-trainval dataroot), convert its train and val
splits with the devkit, summarise both caches; plan the val split with the shipped PPAD `tiny`
checkpoint (`checkpoints/ppad_tiny_demo.pt`, camera perception, trained on this world's train
split: `checkpoints/README.md`), refine every plan with the OSQP layer against the network's
own forecasts, and write the constraint-violation report (`ppad_opt.report`); train the
ego-MLP shortcut baseline, plan with it and with the `gt`, `constant-velocity` and
`go-straight` baselines; print one table of all of them, raw and refined (every convention and
detector, GT floor, kinematics, collisions with predicted agents, the refiner's statuses);
drive the val scenes in closed loop with `expert`, `pdm-closed`, `constant-velocity`, the
ego-MLP and PPAD raw and refined (`ppad_opt.jobs.demo_closedloop`), print that table, add the
closed-loop part to the report, and say where the report is.

Resumable: the world, each cache and the ego-MLP run are reused only when their completion
marker (`ppad_opt.stage_marker`; the run's own `DONE.json`, `learned.training.run_done`) records the
inputs this run would use, unless `overwrite`. A marker is removed before its stage starts and
written after its output is complete, so an interrupted stage is redone, never reused. Plans,
refinement, evaluation and report are recomputed every time.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ppad_opt.atomic import atomic_write_json
from ppad_opt.config import config_hash
from ppad_opt.data.cache import Cache, CacheError, open_cache
from ppad_opt.data.converter import convert
from ppad_opt.data.summary import dataset_summary, format_summary
from ppad_opt.plans.format import dataset_fingerprint
from ppad_opt.stage_marker import clear_marker, marker_matches, read_marker, write_marker
from ppad_opt.world.exporter import PROVENANCE_FILE
from ppad_opt.world.generate import generate_world
from ppad_opt.world.presets import DEMO
from ppad_opt.world.world_config import WorldConfig

if TYPE_CHECKING:
    from learned.training.train_config import TrainConfig


def stage_marker_path(output: Path) -> Path:
    """The completion marker of a stage whose output is `output`: `NAME.done.json` beside it."""
    return output.with_name(output.name + ".done.json")


def world_key(preset: WorldConfig, seed: int) -> dict[str, Any]:
    """What a generated world is made from: the preset's config hash and the seed."""
    return {"stage": "world", "preset_hash": config_hash(preset), "seed": seed}


def world_stage(
    dataroot: Path, preset: WorldConfig, seed: int, overwrite: bool = False, progress: bool = True
) -> bool:
    """Generate the world `preset`/`seed` at `dataroot` unless its marker matches (and the
    dataroot is there); returns whether it was generated."""
    marker, key = stage_marker_path(dataroot), world_key(preset, seed)
    if not overwrite and marker_matches(marker, key) and (dataroot / PROVENANCE_FILE).is_file():
        print(f"world: {dataroot} is up to date (seed {seed})")
        return False
    clear_marker(marker)
    stats = generate_world(preset, seed, dataroot, overwrite=True, progress=progress)
    write_marker(marker, key, {"samples": stats.samples, "scenes": stats.scenes})
    print(f"world: {stats.samples} samples in {stats.scenes} scenes, "
          f"{stats.samples_per_s:.1f} samples/s -> {dataroot}")  # fmt: skip
    return True


def cache_stage(
    dataroot: Path,
    world: dict[str, Any],
    version: str,
    split: str | None,
    cache_dir: Path,
    overwrite: bool = False,
    progress: bool = True,
) -> Cache:
    """Convert `split` of the world `world` (`world_key`) at `dataroot` into `cache_dir` unless
    its marker records that world, version and split and the cache still has the digest it
    was made with; returns the opened cache."""
    marker = stage_marker_path(cache_dir)
    key = {"stage": "cache", "world": world, "version": version, "split": split}
    if not overwrite and marker_matches(marker, key):
        made = read_marker(marker)
        try:
            cache: Cache | None = open_cache(cache_dir)
        except CacheError:
            cache = None
        digest = None if cache is None else dataset_fingerprint(cache.manifest).digest
        if cache is not None and made is not None and made["info"].get("digest") == digest:
            return cache
    clear_marker(marker)
    convert(dataroot, version, cache_dir, split=split, progress=progress, overwrite=True)
    cache = open_cache(cache_dir)
    info = {"digest": dataset_fingerprint(cache.manifest).digest, "samples": len(cache)}
    write_marker(marker, key, info)
    return cache


def run_demo(out: Path, seed: int = 0, overwrite: bool = False) -> int:
    """Run the demo into `out`; prints the summaries and returns the exit status."""
    dataroot = out / "world"
    world_stage(dataroot, DEMO, seed, overwrite)
    summaries = {}
    for split in ("train", "val"):
        cache_dir = out / "cache" / split
        cache = cache_stage(dataroot, world_key(DEMO, seed), DEMO.version, split, cache_dir,
                            overwrite)  # fmt: skip
        summary = dataset_summary(cache)
        summaries[split] = asdict(summary) | {"turn_fraction": summary.turn_fraction}
        print(format_summary(summary, title=f"demo {split} ({cache_dir})"))
    atomic_write_json(out / "summary.json", summaries, indent=2)
    print(f"summary written to {out / 'summary.json'}")
    _baselines(out, overwrite)
    return 0


REPO = Path(__file__).resolve().parents[2]
EGO_MLP_CONFIG = REPO / "configs" / "train" / "ego_mlp.yaml"
SHIPPED_CHECKPOINT = REPO / "checkpoints" / "ppad_tiny_demo.pt"


def ego_mlp_config(out: Path) -> TrainConfig:
    """`configs/train/ego_mlp.yaml` on the demo caches in `out`, writing to `out/ego_mlp`."""
    from learned.training.train_config import TrainConfig
    from ppad_opt.config import load_config

    return load_config(EGO_MLP_CONFIG, TrainConfig, [
        f"data.train_cache={out / 'cache' / 'train'}", f"data.val_cache={out / 'cache' / 'val'}",
        f"output_dir={out / 'ego_mlp'}",
    ])  # fmt: skip


def ego_mlp_stage(cfg: TrainConfig, overwrite: bool = False) -> Path:
    """Train the run `cfg` unless its `DONE.json` records this config and these caches (an
    interrupted or different run is replaced); returns its final checkpoint file."""
    from learned.training.run_done import finished_checkpoint
    from learned.training.trainer import train

    done = None if overwrite else finished_checkpoint(cfg)
    if done is not None:
        print(f"ego-mlp: {cfg.output_dir} is up to date ({done.name})")
        return done
    result = train(cfg, overwrite=cfg.output_dir.exists())
    print(f"ego-mlp: trained {result.step} steps in {result.wall_s:.1f} s -> {cfg.output_dir}")
    return result.checkpoint


def _baselines(out: Path, overwrite: bool) -> None:
    """Train the ego-MLP (if needed), plan val with every baseline, evaluate side by side."""
    from ppad_opt.evaluation.evaluate import evaluate
    from ppad_opt.evaluation.tables import compare_tables
    from ppad_opt.jobs.demo_closedloop import closedloop_stage, format_table
    from ppad_opt.jobs.plan import plan
    from ppad_opt.metrics.metrics_config import MetricsConfig
    from ppad_opt.planners import BASELINES, make_planner

    ego_mlp = ego_mlp_stage(ego_mlp_config(out), overwrite)
    val = open_cache(out / "cache" / "val")
    closed = closedloop_stage(out, ego_mlp, SHIPPED_CHECKPOINT, overwrite=overwrite)
    results = {"ppad": _ppad(out, val, out / "closedloop" / "ppad")}
    planners = {name: make_planner(name=name) for name in BASELINES}
    planners["ego-mlp"] = make_planner(checkpoint=ego_mlp)
    for name, planner in planners.items():
        plans = plan(val, planner, out / "plans" / f"{name}.jsonl", progress=False)
        results[name] = evaluate(val, plans, out / "eval" / name, MetricsConfig(), progress=False)
    print(compare_tables(results))
    print(f"plans: {out / 'plans'}; metrics.json and per_sample.csv per planner: {out / 'eval'}")
    print(format_table(closed))
    print(f"closed loop: {out / 'closedloop'} (a `ppad closedloop` folder per planner, table.md)")
    print(f"report (raw vs refined PPAD plans, open and closed loop): "
          f"{out / 'report' / 'summary.html'}")  # fmt: skip


def _ppad(out: Path, val: Any, closedloop: Path) -> Any:
    """Plan val with the shipped checkpoint, refine against its forecasts, write the report
    (with the closed-loop part of the run folder `closedloop`); returns the plans'
    `EvalResult` (`out/report/eval`)."""
    from ppad_opt.jobs.plan import plan
    from ppad_opt.jobs.refine import refine_plans
    from ppad_opt.planners import make_planner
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
    result = build_report(val, plans, out / "report", closedloop=closedloop).evaluation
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
