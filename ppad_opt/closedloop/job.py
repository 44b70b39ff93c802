"""`ppad closedloop`: drive every val scenario of a world with one planner, score, write.

Scenarios run in order, in this process or split over `workers` spawned processes (each builds
the world, the live-frame builder and the planner once), or under `torchrun` rank r drives the
scenarios r, r + N, ... and rank 0 writes; the results are gathered in scenario order, so the
result files do not depend on the number of workers or processes. Wall times (planner calls)
go to `calls.csv` only: every other file is a pure function of the inputs and the seed.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import signal
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from ppad_opt.atomic import atomic_directory, csv_text
from ppad_opt.closedloop.config import ClosedLoopConfig
from ppad_opt.closedloop.context import LoopContext
from ppad_opt.closedloop.loop_planners import LoopPlanner, make_loop_planner
from ppad_opt.closedloop.metrics import RoadIndex, ScenarioMetrics, aggregate, score_scenario
from ppad_opt.closedloop.npz import write_npz
from ppad_opt.closedloop.planning_step import LoopRefiner
from ppad_opt.closedloop.runner import ScenarioRun, drive
from ppad_opt.closedloop.scenario import Scenario, ScenarioWorld
from ppad_opt.closedloop.threads import single_threaded_numerics
from ppad_opt.config import to_dict
from ppad_opt.jobs.distributed import TorchrunGroup, launched_distributed
from ppad_opt.world.presets import preset

__all__ = ["ClosedLoopJob", "ScenarioResult", "run_job", "run_scenarios", "write_results"]

SCHEMA = 1


@dataclass(frozen=True)
class ClosedLoopJob:
    """world_preset / seed: the world; planner / checkpoint: exactly one; reactive: the agents
    react (else they replay the reference run); cfg: how scenarios are driven; refine: also
    drive the `refined` variant (every plan refined, against `obstacles`) with `refine_config`
    (a `refine.config.RefineConfig`; None: its defaults)."""

    world_preset: str
    seed: int = 0
    planner: str | None = None
    checkpoint: str | None = None
    reactive: bool = True
    cfg: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)
    refine: bool = False
    obstacles: Literal["predicted", "gt"] = "predicted"
    refine_config: Any = None
    scenarios: tuple[int, ...] | None = None  # val scene indices (default: all)


@dataclass(frozen=True)
class ScenarioResult:
    """One scenario: its runs and metrics per variant (`raw`, ...)."""

    index: int
    name: str
    runs: dict[str, ScenarioRun]
    metrics: dict[str, ScenarioMetrics]


class _Worker:
    """What one process needs: the world, the live-frame builder, the road index, the planner."""

    def __init__(self, job: ClosedLoopJob) -> None:
        single_threaded_numerics(torch_too=job.checkpoint is not None)
        self.job = job
        cfg = job.cfg
        self.world = ScenarioWorld(
            preset(job.world_preset), job.seed, cfg.start_keyframe, cfg.duration_s
        )
        self.planner: LoopPlanner = make_loop_planner(job.planner, job.checkpoint)
        data_cfg = self.planner.data_config
        self.ctx = LoopContext.build(
            self.world.road_map,
            self.world.cfg,
            cfg,
            job.seed,
            cameras=bool(data_cfg and data_cfg.uses_images),
        )
        self.road = RoadIndex.from_road_map(self.world.road_map)
        self._scenarios: dict[int, Scenario] = {}
        self.refiner: LoopRefiner | None = None
        if job.refine:
            from refine.config import RefineConfig
            from refine.factory import make_refiner

            refine_cfg = job.refine_config if job.refine_config is not None else RefineConfig()
            self.refiner = LoopRefiner(make_refiner(refine_cfg), job.obstacles)

    def check_network(self, j: int) -> None:
        """One planning call on scenario j's first live frame: a network that cannot plan on
        this world's frames (another camera rig, another input layout) is a clear error here
        rather than a planner failure at every call."""
        from ppad_opt.closedloop.frames import LiveFrames
        from ppad_opt.closedloop.live_log import LiveLog
        from ppad_opt.closedloop.route import Route

        scenario = self._scenario(j)
        frames = LiveFrames(
            self.ctx,
            LiveLog(scenario.history, 0),
            scenario,
            Route(scenario.reference.ego.xy[: scenario.steps + 1]),
        )
        planner, data_cfg = self.planner, self.planner.data_config
        try:
            queue, valid = frames.queue(scenario.start_step, planner.queue_length)
            images = frames.images(queue, data_cfg) if data_cfg and data_cfg.uses_images else None
            planner.plan(queue, valid, images)
        except Exception as err:
            raise ValueError(
                f"--checkpoint {self.job.checkpoint}: the network cannot plan on the live frames "
                f"of world preset {self.job.world_preset!r}: {type(err).__name__}: {err}"
            ) from err

    def _scenario(self, j: int) -> Scenario:
        if j not in self._scenarios:
            self._scenarios = {j: self.world.scenario(j)}  # keep one: a scenario is large
        return self._scenarios[j]

    def run(self, j: int) -> ScenarioResult:
        scenario = self._scenario(j)
        runs = {"raw": drive(scenario, self.planner, self.ctx, reactive=self.job.reactive)}
        if self.refiner is not None:
            runs["refined"] = drive(
                scenario, self.planner, self.ctx, self.job.reactive, refiner=self.refiner
            )
        metrics = {
            v: score_scenario(run.trace, self.road, self.job.cfg.metrics) for v, run in runs.items()
        }
        return ScenarioResult(j, scenario.name, runs, metrics)


_WORKER: _Worker | None = None


def _init_worker(job: ClosedLoopJob) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's
    global _WORKER
    _WORKER = _Worker(job)


def _run_in_worker(j: int) -> ScenarioResult:
    assert _WORKER is not None
    return _WORKER.run(j)


def run_scenarios(
    job: ClosedLoopJob, workers: int = 1, progress: bool = True
) -> tuple[list[ScenarioResult], str]:
    """Every scenario's result, in scenario order, and the planner's name."""
    first = _Worker(job)
    indices = list(job.scenarios) if job.scenarios is not None else list(range(len(first.world)))
    for j in indices:
        if not 0 <= j < len(first.world):
            raise ValueError(f"scenario {j}: the world has {len(first.world)} val scenes")
    if job.checkpoint is not None and indices:
        first.check_network(indices[0])
    group = TorchrunGroup() if launched_distributed() else None
    if group is not None:
        try:
            local = [first.run(j) for j in indices[group.rank :: group.world_size]]
            gathered = sorted(group.gather(local), key=lambda r: r.index)
        finally:
            group.close()
        return gathered, first.planner.name
    bar = tqdm(total=len(indices), desc="closed loop", unit="scenario", disable=not progress)
    results: list[ScenarioResult] = []
    if workers <= 1 or len(indices) <= 1:
        for j in indices:
            results.append(first.run(j))
            bar.update(1)
    else:
        with mp.get_context("spawn").Pool(min(workers, len(indices)), _init_worker, (job,)) as pool:
            for result in pool.imap(_run_in_worker, indices):
                results.append(result)
                bar.update(1)
    bar.close()
    return results, first.planner.name


def _summary(results: Sequence[ScenarioResult], variant: str) -> dict[str, Any]:
    out: dict[str, Any] = dict(aggregate([r.metrics[variant] for r in results]))
    runs = [r.runs[variant] for r in results]
    out["planner_calls"] = sum(len(run.calls) for run in runs)
    out["planner_failures"] = sum(run.planner_failures for run in runs)
    statuses = Counter(c.refine_status for run in runs for c in run.calls if c.refine_status)
    if statuses:
        out["refine_status_counts"] = dict(sorted(statuses.items()))
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()
    }


def _trajectory_arrays(run: ScenarioRun) -> dict[str, Any]:
    tr = run.trace
    return {
        "ego_xy": tr.ego.xy,
        "ego_yaw": tr.ego.yaw,
        "ego_speed_mps": tr.ego.speed_mps,
        "ego_accel_mps2": tr.ego.accel_mps2,
        "ego_steer_rad": tr.ego.steer_rad,
        "expert_xy": tr.expert.xy,
        "expert_yaw": tr.expert.yaw,
        "agent_xy": tr.agents.xy,
        "agent_yaw": tr.agents.yaw,
        "agent_speed_mps": tr.agents.speed_mps,
        "agent_present": tr.agents.present,
        "agent_size_wlh_m": tr.agents.size_wlh_m,
        "agent_static": tr.agents.static,
        "agent_category": np.asarray(tr.agents.category),
        "route_xy": tr.route_xy,
        "junction": tr.junction.junction,
        "junction_granted": tr.junction.granted,
        "dt_s": np.float64(tr.ego.dt_s),
    }


def summary_json(
    job: ClosedLoopJob, results: Sequence[ScenarioResult], planner: str
) -> dict[str, Any]:
    """closedloop.json's content."""
    variants = list(results[0].runs) if results else ["raw"]
    return {
        "schema": SCHEMA,
        "world": {"preset": job.world_preset, "seed": job.seed},
        "planner": planner,
        "privileged": planner == "expert",
        "agents": "reactive" if job.reactive else "non-reactive (replay of the reference run)",
        "refine": None
        if not job.refine
        else {
            "obstacles": job.obstacles
            if job.obstacles == "predicted"
            else "gt (the agents' true futures: an upper bound)",
            "config": to_dict(job.refine_config) if job.refine_config is not None else "defaults",
        },
        "config": to_dict(job.cfg),
        "scenarios": [r.name for r in results],
        "variants": {v: _summary(results, v) for v in variants},
    }


def write_results(
    out: Path, job: ClosedLoopJob, results: Sequence[ScenarioResult], planner: str, overwrite: bool
) -> dict[str, Any]:
    """closedloop.json, per_scenario.csv, calls.csv and trajectories/*.npz under `out`
    (built aside and swapped in whole)."""
    summary = summary_json(job, results, planner)
    rows, calls = [], []
    for r in results:
        for variant, metrics in r.metrics.items():
            run = r.runs[variant]
            rows.append(
                {
                    "scenario": r.name,
                    "variant": variant,
                    **metrics.as_row(),
                    "planner_calls": len(run.calls),
                    "planner_failures": run.planner_failures,
                }
            )
            for c in run.calls:
                calls.append(
                    {
                        "scenario": r.name,
                        "variant": variant,
                        "step": c.step,
                        "status": c.status,
                        "planner_ms": round(1e3 * c.planner_s, 3),
                        "refine_status": c.refine_status or "",
                        "refine_ms": round(1e3 * c.refine_s, 3),
                    }
                )
    with atomic_directory(out, overwrite=overwrite) as tmp:
        (tmp / "closedloop.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
        (tmp / "per_scenario.csv").write_text(csv_text(rows))
        (tmp / "calls.csv").write_text(csv_text(calls))
        (tmp / "trajectories").mkdir()
        for r in results:
            for variant, run in r.runs.items():
                write_npz(tmp / "trajectories" / f"{r.name}_{variant}.npz", _trajectory_arrays(run))
    return summary


def run_job(
    job: ClosedLoopJob, out: Path, workers: int = 1, overwrite: bool = False, progress: bool = True
) -> dict[str, Any]:
    """Drive, score and write (module docstring); closedloop.json's content."""
    if out.exists() and not overwrite:
        raise FileExistsError(f"--out: {out} already exists (--overwrite replaces it)")
    results, planner = run_scenarios(job, workers, progress)
    if int(os.environ.get("RANK", "0")) != 0:
        return summary_json(job, results, planner)  # rank 0 writes
    return write_results(out, job, results, planner, overwrite)
