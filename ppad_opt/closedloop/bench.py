"""`ppad bench closedloop`: CPU seconds per simulated second for each planner kind, on one core.

Kinds: the `constant-velocity` baseline, PPAD with oracle perception (a seed-0 untrained
`configs/train/ppad_oracle_tiny.yaml` network: the cost does not depend on the weights) and
PPAD with camera perception (the shipped `checkpoints/ppad_tiny_demo.pt`, live rendering), each
raw and refined (predicted obstacles). Each drives the same demo val scenarios, reactive;
process CPU time (`time.process_time`) with torch and OpenCV on one thread, split into the
planner call (building its live frames and rendering their images included), the
refiner and the rest (world step, recording, tracker). Building the
scenarios (re-simulating the scenes) is a one-time cost per scenario, reported apart.
Target (issue 15): camera PPAD with refinement <= 1 s of CPU per simulated second.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ppad_opt.atomic import atomic_write_json

__all__ = ["CAMERA_CHECKPOINT", "bench_closedloop", "format_closedloop_bench"]

REPO = Path(__file__).resolve().parents[2]
CAMERA_CHECKPOINT = REPO / "checkpoints" / "ppad_tiny_demo.pt"
ORACLE_CONFIG = REPO / "configs" / "train" / "ppad_oracle_tiny.yaml"
TARGET_CPU_PER_SIM_S = 1.0


@dataclass(frozen=True)
class KindCost:
    """One planner kind and variant: CPU seconds per simulated second, in all and by part."""

    kind: str
    variant: str
    simulated_s: float
    cpu_per_sim_s: float
    planner_per_sim_s: float
    refine_per_sim_s: float
    rest_per_sim_s: float


def _oracle_checkpoint(folder: Path) -> Path:
    """A seed-0 untrained oracle PPAD checkpoint (for its cost only)."""
    from learned.training.train_config import TrainConfig
    from learned.training.untrained import untrained_checkpoint
    from ppad_opt.config import load_config

    cfg = load_config(ORACLE_CONFIG, TrainConfig, [f"output_dir={folder}"])
    return untrained_checkpoint(cfg, folder)


def bench_closedloop(out: Path, scenarios: int = 2, cpu: int | None = None) -> dict[str, Any]:
    """Measure every kind on the first `scenarios` demo val scenarios; writes
    out/bench_closedloop.json and returns its content."""
    import cv2
    import torch

    from ppad_opt.closedloop.config import ClosedLoopConfig
    from ppad_opt.closedloop.context import LoopContext
    from ppad_opt.closedloop.loop_planners import make_loop_planner
    from ppad_opt.closedloop.planning_step import LoopRefiner
    from ppad_opt.closedloop.runner import drive
    from ppad_opt.closedloop.scenario import ScenarioWorld
    from ppad_opt.world.presets import DEMO
    from refine.config import RefineConfig
    from refine.factory import make_refiner

    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    cfg = ClosedLoopConfig()
    t0 = time.process_time()
    world = ScenarioWorld(DEMO, 0, cfg.start_keyframe, cfg.duration_s)
    chosen = [world.scenario(j) for j in range(min(scenarios, len(world)))]
    build_s = (time.process_time() - t0) / len(chosen)
    refiner = LoopRefiner(make_refiner(RefineConfig()), "predicted")
    costs: list[KindCost] = []
    with tempfile.TemporaryDirectory() as tmp:
        kinds = {
            "constant-velocity": make_loop_planner("constant-velocity"),
            "ppad-oracle (untrained)": make_loop_planner(checkpoint=_oracle_checkpoint(Path(tmp))),
            "ppad-camera": make_loop_planner(checkpoint=CAMERA_CHECKPOINT),
        }
        for kind, planner in kinds.items():
            data_cfg = planner.data_config
            ctx = LoopContext.build(
                world.road_map, DEMO, cfg, 0, cameras=bool(data_cfg and data_cfg.uses_images)
            )
            for variant, loop_refiner in (("raw", None), ("refined", refiner)):
                start = time.process_time()
                runs = [drive(s, planner, ctx, refiner=loop_refiner) for s in chosen]
                total = time.process_time() - start
                sim_s = sum(s.steps for s in chosen) * DEMO.sim_dt_s
                plan_s = sum(c.planner_s for r in runs for c in r.calls)
                refine_s = sum(c.refine_s for r in runs for c in r.calls)
                costs.append(
                    KindCost(
                        kind,
                        variant,
                        sim_s,
                        total / sim_s,
                        plan_s / sim_s,
                        refine_s / sim_s,
                        max(total - plan_s - refine_s, 0) / sim_s,
                    )
                )
    camera = next(c for c in costs if c.kind == "ppad-camera" and c.variant == "refined")
    result = {
        "scenarios": [s.name for s in chosen],
        "scenario_build_cpu_s": build_s,
        "cpu": cpu,
        "kinds": [asdict(c) for c in costs],
        "target_cpu_per_sim_s": TARGET_CPU_PER_SIM_S,
        "camera_refined_meets_target": camera.cpu_per_sim_s <= TARGET_CPU_PER_SIM_S,
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "bench_closedloop.json", result, indent=2)
    return result


def format_closedloop_bench(result: dict[str, Any]) -> str:
    """The console table of `bench_closedloop`."""
    lines = [
        f"ppad bench closedloop: {len(result['scenarios'])} demo val scenarios, reactive, one "
        f"thread; CPU seconds per simulated second (building a scenario: "
        f"{result['scenario_build_cpu_s']:.2f} s CPU once)",
        f"{'planner':<26}{'variant':>8}{'total':>8}{'planner':>9}{'refine':>8}{'rest':>7}",
    ]
    for k in result["kinds"]:
        lines.append(
            f"{k['kind']:<26}{k['variant']:>8}{k['cpu_per_sim_s']:>8.3f}"
            f"{k['planner_per_sim_s']:>9.3f}{k['refine_per_sim_s']:>8.3f}"
            f"{k['rest_per_sim_s']:>7.3f}"
        )
    ok = "yes" if result["camera_refined_meets_target"] else "NO"
    lines.append(f"target: camera PPAD refined <= {result['target_cpu_per_sim_s']:.1f} s/s: {ok}")
    return "\n".join(lines)
