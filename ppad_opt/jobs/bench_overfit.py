"""`ppad bench overfit`: can the camera chain learn? Overfit one demo scene and score it.

A network that cannot fit the 40 frames it trains on has a bug in its chain (a projection, a
frame, a matching cost, a loss scale), and one that can is ready for a real training run.
The benchmark writes a one-scene world with the demo preset's rendering and map
(`OVERFIT_WORLD`), converts it, and trains the camera `tiny` config (`OVERFIT_CONFIG`) on it
with train = val (`data.allow_train_on_val`), constant learning rate after warm-up
(`schedule.min_lr_ratio=1`, so training in chunks equals one run; `--resume` is exact), until
`minutes` of training time are spent or both targets are met. After every `eval_every` steps
it plans the same frames with the checkpoint and scores detection (nuScenes mAP, NDS), the
map (Chamfer mAP) and the motion of matched agents (minADE, EPA): the curve.

Targets (issue 18): detection mAP >= 0.5 and map mAP >= 0.5 within 30 minutes on 2 cores.
The detection target is read on the boxes the network can see, over the classes the frames
have: the devkit's mAP of these 40 frames is capped far below 1 by construction, since its
class ranges (30-50 m) take in boxes outside the +-15 x +-30 m BEV the network perceives (and
is trained on), and it counts a class without GT as AP 0, while one scene holds only some of
the 10 classes inside that area (`detection_eval.DetectionResult.mean_ap_present`). All three
numbers are in the curve: `detection_map` (devkit), `detection_map_in_patch` (devkit on the
boxes inside the BEV) and `detection_map_seen` (the latter over the classes with GT there).

Files under `out`: `overfit/` (world, cache, run, plans and evaluations per point),
`bench_overfit.json` (settings, the curve, whether and when the targets were met),
`bench_overfit_curve.csv` and `bench_overfit_curve.png`.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from ppad_opt.atomic import atomic_write_json, atomic_write_text, csv_text

__all__ = ["OVERFIT_CONFIG", "TARGETS", "bench_overfit", "format_overfit"]

OVERFIT_CONFIG = Path("configs/train/ppad_tiny.yaml")
TARGETS = {"detection_map_seen": 0.5, "map_map": 0.5}
_OVERRIDES = (
    "data.allow_train_on_val=true",
    "schedule.min_lr_ratio=1.0",
    "schedule.max_epochs=null",
    "logging.val_every=0",
    "logging.checkpoint_every=0",
    "logging.progress=false",
    "logging.tensorboard=false",
)


def _world(out: Path, progress: bool) -> Path:
    """The one-scene world converted to a cache under out (generated once, then reused)."""
    from ppad_opt.data.cache import CacheError, open_cache
    from ppad_opt.data.converter import convert
    from ppad_opt.world.generate import generate_world
    from ppad_opt.world.presets import DEMO

    cache = out / "cache"
    try:
        open_cache(cache)
        return cache
    except CacheError:
        pass
    cfg = replace(DEMO, name="bench-overfit", num_train_scenes=1, num_val_scenes=0)
    generate_world(cfg, 0, out / "world", overwrite=True, progress=progress)
    convert(out / "world", cfg.version, cache, split="train", overwrite=True, progress=progress)
    return cache


def _score(cache_dir: Path, checkpoint: Path, out: Path) -> dict[str, Any]:
    """Plan the cache with the checkpoint and score its perception on the same frames."""
    from ppad_opt.data.cache import open_cache
    from ppad_opt.evaluation.evaluate import evaluate
    from ppad_opt.jobs.plan import plan
    from ppad_opt.metrics.metrics_config import MetricsConfig
    from ppad_opt.planners import make_planner

    cache = open_cache(cache_dir)
    plans = plan(cache, make_planner(checkpoint=checkpoint), out / "plans.jsonl", progress=False)
    ev = evaluate(cache, plans, out / "eval", MetricsConfig(), progress=False)
    p = ev.perception
    det = None if p is None else p.detection
    patch = None if p is None else p.detection_in_patch
    mp = None if p is None else p.map_ap
    veh = None if p is None or p.motion is None else p.motion.get("vehicle")

    def num(x: float | None) -> float | None:
        return None if x is None or math.isnan(x) else float(x)

    return {
        "detection_map": num(None if det is None else det.mean_ap),
        "detection_nds": num(None if det is None else det.nds),
        "detection_map_in_patch": num(None if patch is None else patch.mean_ap),
        "detection_map_seen": num(None if patch is None else patch.mean_ap_present),
        "map_map": num(None if mp is None else mp.mean_ap),
        "vehicle_min_ade_m": num(None if veh is None else veh.min_ade_m),
        "vehicle_epa": num(None if veh is None else veh.epa),
        "vehicle_matched": 0 if veh is None else int(veh.ade_agents),
        "plan_l2_m": num(ev.metrics["convention"]["stp3"]["raw"]["l2"]["avg"]),
    }


def _met(point: dict[str, Any]) -> bool:
    return all((point[k] or 0.0) >= v for k, v in TARGETS.items())


def bench_overfit(
    out: Path,
    minutes: float = 30.0,
    eval_every: int = 200,
    overrides: tuple[str, ...] = (),
    progress: bool = True,
) -> dict[str, Any]:
    """Run the benchmark into `out` (module docstring); returns what bench_overfit.json holds.

    overrides: `dotted.key=value` changes to the config (after the benchmark's own)."""
    from learned.training.train_config import TrainConfig
    from learned.training.trainer import train
    from ppad_opt.config import load_config

    if minutes <= 0 or eval_every < 1:
        raise ValueError(
            f"--minutes must be > 0 and --eval-every >= 1, got {minutes}, {eval_every}"
        )
    work = out / "overfit"
    cache = _world(work, progress)
    base = [f"data.train_cache={cache}", f"data.val_cache={cache}", f"output_dir={work / 'run'}"]
    curve: list[dict[str, Any]] = []
    train_s, t0, step = 0.0, time.perf_counter(), 0
    reached: dict[str, Any] | None = None
    while train_s < 60.0 * minutes:
        step += eval_every
        steps = [*base, *_OVERRIDES, f"schedule.max_steps={step}", *overrides]
        cfg = load_config(OVERFIT_CONFIG, TrainConfig, steps)
        result = train(cfg, resume=step > eval_every, overwrite=step == eval_every)
        train_s += result.wall_s
        point = {"step": step, "train_s": train_s, "elapsed_s": time.perf_counter() - t0,
                 "loss": result.history[-1].loss if result.history else None,
                 **_score(cache, result.checkpoint, work / f"step_{step:06d}")}  # fmt: skip
        curve.append(point)
        if progress:
            print(format_point(point))
        if _met(point):
            reached = point
            break
    summary = {
        "config": str(OVERFIT_CONFIG),
        "overrides": [*_OVERRIDES, *overrides],
        "frames": _frames(cache),
        "minutes": minutes,
        "eval_every": eval_every,
        "targets": TARGETS,
        "reached": reached is not None,
        "reached_at": reached,
        "curve": curve,
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "bench_overfit.json", summary, indent=2)
    atomic_write_text(out / "bench_overfit_curve.csv", csv_text(curve))
    _plot(curve, out / "bench_overfit_curve.png")
    return summary


def _frames(cache: Path) -> int:
    from ppad_opt.data.cache import open_cache

    return len(open_cache(cache))


def format_point(p: dict[str, Any]) -> str:
    """One line of the curve."""

    def f(x: float | None, d: int = 3) -> str:
        return "-" if x is None else f"{x:.{d}f}"

    return (f"step {p['step']:>5} ({p['train_s'] / 60:5.1f} min training): loss {f(p['loss'])}, "
            f"detection mAP {f(p['detection_map'])} NDS {f(p['detection_nds'])} (in the BEV "
            f"{f(p['detection_map_in_patch'])}, its classes {f(p['detection_map_seen'])}), map mAP "
            f"{f(p['map_map'])}, vehicle minADE {f(p['vehicle_min_ade_m'])} m "
            f"({p['vehicle_matched']} matched), plan L2 {f(p['plan_l2_m'])} m")  # fmt: skip


def format_overfit(s: dict[str, Any]) -> str:
    """The console summary: the targets and where they were met (or not)."""
    last = s["curve"][-1]
    head = (f"ppad bench overfit: {s['frames']} frames of one demo-preset scene, "
            f"{s['config']}, train = val")  # fmt: skip
    goal = ", ".join(f"{k} >= {v}" for k, v in s["targets"].items())
    if s["reached"]:
        at = s["reached_at"]
        verdict = (f"targets ({goal}) met at step {at['step']} after {at['train_s'] / 60:.1f} "
                   f"min of training (limit {s['minutes']:g})")  # fmt: skip
    else:
        verdict = (f"targets ({goal}) NOT met within {s['minutes']:g} min of training; last: "
                   f"step {last['step']}")  # fmt: skip
    return "\n".join([head, *(format_point(p) for p in s["curve"]), verdict])


def _plot(curve: list[dict[str, Any]], path: Path) -> None:
    """Detection mAP, map mAP (left axis) and vehicle minADE (right axis) against steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [p["step"] for p in curve]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key, label in (("detection_map", "detection mAP (devkit)"),
                       ("detection_map_seen", "detection mAP (in the BEV, its classes)"),
                       ("map_map", "map mAP")):  # fmt: skip
        ax.plot(steps, [p[key] if p[key] is not None else math.nan for p in curve], "o-",
                label=label)  # fmt: skip
    ax.axhline(0.5, color="grey", linestyle=":", label="target 0.5")
    ax.set_xlabel("optimizer step")
    ax.set_ylim(0, 1)
    ax.legend(loc="upper left")
    right = ax.twinx()
    ade = [p["vehicle_min_ade_m"] if p["vehicle_min_ade_m"] is not None else math.nan
           for p in curve]  # fmt: skip
    right.plot(steps, ade, "s--", color="tab:red", label="vehicle minADE [m]")
    right.set_ylabel("minADE [m]")
    right.legend(loc="upper right")
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)
