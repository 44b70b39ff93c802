"""`evaluate`: planning metrics of a plans file on a cache, written as metrics.json + CSV.

Every sample that passes `validate_plans` is scored by `ppad_opt.evaluation.samples.evaluate_one`
(its raw plan and, when the plans carry them, its refined one); `PlanningAccumulator` then
aggregates both conventions, the GT floor and the slices, and `metrics_json` adds the
kinematics, the refinement summary and the collisions with predicted agents.

Distributed (`torchrun --nproc_per_node N`, RANK / WORLD_SIZE set): rank r evaluates the
validated samples at positions r, r + N, ...; the per-sample results are gathered to every rank
(gloo `all_gather_object`), sorted by cache index and aggregated in that order, so the numbers
are the same as in one process, to the last bit; rank 0 writes the files. torch is imported only
on that path.

Files in `out_dir` (each written atomically): `metrics.json` (the schema in `metrics_json`;
nothing time- or machine-dependent), `per_sample.csv` (one row per sample and plan kind) and
`timing.json` (wall time and samples/s, kept apart so metrics.json is reproducible).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ppad_opt.atomic import atomic_write_json, atomic_write_text
from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.evaluation.samples import (
    METRIC_VERSION,
    PLAN_KINDS,
    SampleEval,
    evaluate_one,
    kinematics_summary,
    metrics_json,
    per_sample_csv,
    refine_times_of,
)
from ppad_opt.jobs.distributed import TorchrunGroup, launched_distributed
from ppad_opt.metrics.aggregate import PlanningAccumulator, PlanningResult
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.metrics.refine_effect import refine_times
from ppad_opt.plans.format import PlansError, PlansHeader, read_plans
from ppad_opt.plans.validation import ValidationReport, validate_plans

__all__ = [
    "METRICS_FILE",
    "METRIC_VERSION",
    "PER_SAMPLE_FILE",
    "PLAN_KINDS",
    "TIMING_FILE",
    "EvalResult",
    "SampleEval",
    "evaluate",
    "evaluate_one",
    "kinematics_summary",
]

METRICS_FILE = "metrics.json"
PER_SAMPLE_FILE = "per_sample.csv"
TIMING_FILE = "timing.json"


@dataclass(frozen=True)
class EvalResult:
    """The outcome of `evaluate` (identical on every rank of a distributed run).

    name: the producing planner; planning / kinematics: plan kind -> aggregate; metrics: the
    content of metrics.json; files: what rank 0 wrote; seconds: wall time of the evaluation
    [s]; world_size / rank: of this process (the CLI prints on rank 0 only); samples: the
    per-sample results in cache order (`ppad report` reads them); perception: the
    `perception_eval.PerceptionResult` of the plans' detections, map and forecasts (None when
    they carry none), also under "perception" in metrics.json; timing: the content of
    timing.json (wall time; the refiner's times per sample when its CSV is next to the plans).
    """

    name: str
    header: PlansHeader
    validation: ValidationReport
    planning: dict[str, PlanningResult]
    kinematics: dict[str, dict[str, Any]]
    metrics: dict[str, Any]
    out_dir: Path
    seconds: float
    world_size: int
    rank: int
    samples: tuple[SampleEval, ...] = ()
    perception: Any = None
    timing: dict[str, Any] = field(default_factory=dict)

    @property
    def kinds(self) -> tuple[str, ...]:
        """Plan kinds evaluated, "raw" first."""
        return tuple(k for k in PLAN_KINDS if k in self.planning)

    @property
    def samples_per_s(self) -> float:
        n = self.metrics["samples"]["evaluated"]
        return n / self.seconds if self.seconds > 0 else float("nan")


# ----------------------------------------------------------------------------- distribution


def _perception(cache: Cache, validation: ValidationReport, out_dir: Path) -> Any:
    """Table 3's detection / map / motion scores of the validated records, or None when they
    carry no perception (`perception_eval`; the devkit, imported only then, writes its files
    under out_dir / "perception" on every rank: the same bytes)."""
    records = validation.records
    if not any(r.agent_forecasts is not None or r.map_vectors is not None for r in records):
        return None
    from ppad_opt.metrics.perception_eval import perception_metrics

    pairs = list(zip(validation.indices, records, strict=True))
    return perception_metrics(cache, pairs, out_dir / "perception")


# ----------------------------------------------------------------------------- evaluate


def evaluate(
    cache: Cache | str | Path,
    plans_path: str | Path,
    out_dir: str | Path,
    cfg: MetricsConfig,
    skip_invalid: bool = False,
    progress: bool = True,
) -> EvalResult:
    """Evaluate the plans file `plans_path` on `cache` and write the results to `out_dir`.

    Raises PlansError (a ValueError naming sample and field) for plans of another dataset, and,
    unless `skip_invalid`, for missing, unknown, duplicate, misshapen or non-finite plans.
    Under torchrun (WORLD_SIZE > 1) the work is sharded (module docstring).
    """
    start = time.perf_counter()
    if not isinstance(cache, Cache):
        cache = open_cache(cache)
    data = Path(plans_path).read_bytes()
    header, records = read_plans(plans_path)
    validation = validate_plans(header, records, cache, skip_invalid=skip_invalid)
    if not validation.indices:
        raise PlansError(
            f"{plans_path}: no valid plans to evaluate ({validation.skipped} samples skipped: "
            f"{validation.skipped_reasons})",
            validation.problems,
        )
    t_dist = time.perf_counter()
    dist = TorchrunGroup() if launched_distributed() else None
    dist_init_s = time.perf_counter() - t_dist
    rank, world = (dist.rank, dist.world_size) if dist else (0, 1)
    try:
        todo = list(zip(validation.indices, validation.records, strict=True))[rank::world]
        bar = tqdm(todo, desc=f"eval {header.producer.planner}", unit="sample",
                   disable=not progress or rank != 0)  # fmt: skip
        local = []
        for i, plans in bar:
            scene = str(cache.scenes[int(cache.scene_index[i])]["name"])
            local.append(evaluate_one(i, scene, cache.record(i), plans, cfg))
        evals = sorted(dist.gather(local) if dist else local, key=lambda s: s.index)
        times = refine_times_of(plans_path) if validation.has_refined else {}
        if times:  # from the refine run's CSV: wall-clock times stay out of metrics.json
            evals = [replace(s, refine_ms=times.get(s.metrics["raw"].sample_token)) for s in evals]
        kinds = PLAN_KINDS if validation.has_refined else PLAN_KINDS[:1]
        planning, kinematics = {}, {}
        for kind in kinds:
            acc = PlanningAccumulator(cfg)
            for s in evals:
                acc.add(s.metrics[kind])
            planning[kind] = acc.result()
            reports = [s.kinematics[kind] for s in evals]
            full = [s.metrics[kind].fut_valid for s in evals]
            kinematics[kind] = kinematics_summary(reports, full, cfg)
        metrics = metrics_json(
            header, validation, planning, kinematics, evals, cfg, hashlib.sha256(data).hexdigest()
        )
        perception = _perception(cache, validation, Path(out_dir))
        if perception is not None:
            metrics["perception"] = perception.to_dict()
        seconds = time.perf_counter() - start
        out = Path(out_dir)
        timing: dict[str, Any] = {
            "seconds": seconds,
            "samples_per_s": len(evals) / max(seconds, 1e-9),
            "world_size": world,
            "distributed_init_s": dist_init_s,  # importing torch + rendezvous
        }
        if validation.has_refined:
            timing["refine_ms"] = refine_times([s.refine_ms for s in evals])
        if rank == 0:
            atomic_write_json(out / METRICS_FILE, metrics, indent=1)
            atomic_write_text(out / PER_SAMPLE_FILE, per_sample_csv(evals))
            atomic_write_json(out / TIMING_FILE, timing, indent=1)
        if dist:
            dist.barrier()
    finally:
        if dist:
            dist.close()
    return EvalResult(
        name=header.producer.planner,
        header=header,
        validation=validation,
        planning=planning,
        kinematics=kinematics,
        metrics=metrics,
        out_dir=out,
        seconds=seconds,
        world_size=world,
        rank=rank,
        samples=tuple(evals),
        perception=perception,
        timing=timing,
    )
