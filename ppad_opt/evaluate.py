"""`evaluate`: planning metrics of a plans file on a cache, written as metrics.json + CSV.

For every sample that passes `validate_plans`, the raw plan (and the refined one, when the plans
carry refined plans) goes through `ppad_opt.metrics.evaluate_sample` (per-step L2, the three
collision detectors, curb, and the same for the GT trajectory) and through the kinematic checks
(`ppad_opt.kinematics`, on the plan densified to `cfg.knot_dt_s` from the ego velocity at t0).
`PlanningAccumulator` then aggregates both conventions, the GT floor and the slices.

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

import csv
import hashlib
import io
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ppad_opt.atomic import atomic_write_json, atomic_write_text
from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.kinematics import (
    KINEMATIC_QUANTITIES,
    KinematicReport,
    check_kinematics,
    dense_from_states,
    densify,
)
from ppad_opt.metrics.aggregate import PlanningAccumulator, PlanningResult
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.metrics.predicted_collision import predicted_collisions
from ppad_opt.metrics.refine_effect import predicted_summary, refine_summary
from ppad_opt.metrics.sample_metrics import SampleMetrics, evaluate_sample, sample_row
from ppad_opt.plans import PlanRecord, PlansError, PlansHeader, read_plans
from ppad_opt.plans_validation import ValidationReport, validate_plans
from ppad_opt.types import Command, SampleRecord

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

# Bump when a number in metrics.json changes meaning (definitions, masking, keys).
METRIC_VERSION = 1
METRICS_FILE = "metrics.json"
PER_SAMPLE_FILE = "per_sample.csv"
TIMING_FILE = "timing.json"
PLAN_KINDS: tuple[str, ...] = ("raw", "refined")


@dataclass(frozen=True)
class SampleEval:
    """Everything computed for one sample: metrics and kinematic report per plan kind.

    index: the cache sample index (the order of aggregation); metrics / kinematics: plan kind
    ("raw", "refined") -> result; refine_status: the plans' refiner status, if any;
    refine_ms: the refiner's time [ms], if recorded; shift_m: mean |refined - raw| over the
    steps [m] (0 without refinement); predicted: plan kind -> (T,) bool collisions with the
    plans' forecasts (`predicted_collision`), None when the plans carry none.
    """

    index: int
    scene: str
    frame: int
    metrics: dict[str, SampleMetrics]
    kinematics: dict[str, KinematicReport]
    refine_status: str | None
    refine_ms: float | None = None
    shift_m: float = 0.0
    predicted: dict[str, np.ndarray] | None = None


@dataclass(frozen=True)
class EvalResult:
    """The outcome of `evaluate` (identical on every rank of a distributed run).

    name: the producing planner; planning / kinematics: plan kind -> aggregate; metrics: the
    content of metrics.json; files: what rank 0 wrote; seconds: wall time of the evaluation
    [s]; world_size / rank: of this process (the CLI prints on rank 0 only).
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

    @property
    def kinds(self) -> tuple[str, ...]:
        """Plan kinds evaluated, "raw" first."""
        return tuple(k for k in PLAN_KINDS if k in self.planning)

    @property
    def samples_per_s(self) -> float:
        n = self.metrics["samples"]["evaluated"]
        return n / self.seconds if self.seconds > 0 else float("nan")


# ----------------------------------------------------------------------------- per sample


def evaluate_one(
    index: int, scene: str, record: SampleRecord, plans: PlanRecord, cfg: MetricsConfig
) -> SampleEval:
    """Metrics and kinematics of the raw (and refined) plan of one sample.

    record: the cache sample `index`; plans: its validated PlanRecord (plans (T, 2) [m],
    planning frame). The kinematic densification starts from `record.ego_state.velocity_mps`.
    """
    kinds = {"raw": plans.ego_plan}
    if plans.ego_plan_refined is not None:
        kinds["refined"] = plans.ego_plan_refined
    v0 = np.asarray(record.ego_state.velocity_mps, dtype=np.float64)
    metrics, kin = {}, {}
    for kind, plan in kinds.items():
        metrics[kind] = evaluate_sample(record, plan, cfg)
        knots = plans.refined_knots if kind == "refined" else None
        if knots is not None:  # the trajectory the refiner committed to, not a new spline
            dense = dense_from_states(
                knots.xy, knots.velocity_mps, knots.accel_mps2, knots.knot_dt_s
            )
        else:
            dense = densify(np.asarray(plan)[: cfg.num_steps], v0, cfg.step_dt_s, cfg.knot_dt_s)
        kin[kind] = check_kinematics(dense, cfg.kinematics)
    shift = 0.0
    if plans.ego_plan_refined is not None:
        diff = np.asarray(plans.ego_plan_refined) - np.asarray(plans.ego_plan)
        shift = float(np.linalg.norm(diff[: cfg.num_steps], axis=-1).mean())
    predicted = None
    if plans.agent_forecasts is not None:
        predicted = {
            k: predicted_collisions(np.asarray(p)[: cfg.num_steps], plans.agent_forecasts, cfg)
            for k, p in kinds.items()
        }
    return SampleEval(index, scene, record.frame_index, metrics, kin, plans.refine_status,
                      plans.refine_ms, shift, predicted)  # fmt: skip


def _violations(reports: Sequence[KinematicReport]) -> dict[str, Any]:
    n = len(reports)
    quantities: dict[str, Any] = {}
    for q in KINEMATIC_QUANTITIES:
        excess = np.array([r.excess[q] for r in reports], dtype=np.float64)
        peak = np.array([r.max_value[q] for r in reports], dtype=np.float64)
        hit = np.array([r.violating_knots[q] > 0 for r in reports], dtype=bool)
        quantities[q] = {
            "violation_rate": float(hit.mean()) if n else None,
            "mean_excess_when_violated": float(excess[hit].mean()) if hit.any() else None,
            "max_excess": float(excess.max()) if n else None,
            "mean_peak": float(peak.mean()) if n else None,
            "max_peak": float(peak.max()) if n else None,
        }
    any_hit = [r.any_violation for r in reports]
    return {
        "samples": n,
        "any_violation_rate": float(np.mean(any_hit)) if n else None,
        "quantities": quantities,
    }


def kinematics_summary(
    reports: Sequence[KinematicReport], fut_valid: Sequence[bool], cfg: MetricsConfig
) -> dict[str, Any]:
    """Violation statistics over samples (units: those of each quantity, m/s, m/s^2, ...).

    Per quantity: violation_rate (fraction of samples past the limit anywhere), max_excess
    and mean_excess_when_violated (how far past the limit; None without violations),
    mean_peak / max_peak (the per-sample largest magnitude); any_violation_rate overall.
    The same again under "fut_valid" for the samples with a full 3 s future only (where a
    `gt` plan is a real trajectory, not one held at its last point).
    """
    full = [r for r, ok in zip(reports, fut_valid, strict=True) if ok]
    out = {"knot_dt_s": cfg.knot_dt_s, "limits": cfg.kinematics.as_dict()}
    return {**out, **_violations(reports), "fut_valid": _violations(full)}


# ----------------------------------------------------------------------------- distribution


class _Dist:
    """The torch.distributed context of a torchrun launch (gloo group for object gathers)."""

    def __init__(self) -> None:
        import torch.distributed as dist

        self.dist = dist
        self.created = not dist.is_initialized()
        if self.created:
            dist.init_process_group("gloo")
        self.group = None if dist.get_backend() == "gloo" else dist.new_group(backend="gloo")
        self.rank = dist.get_rank()
        self.world_size = dist.get_world_size()

    def gather(self, local: list[SampleEval]) -> list[SampleEval]:
        parts: list[Any] = [None] * self.world_size
        self.dist.all_gather_object(parts, local, group=self.group)
        return [s for part in parts for s in part]

    def barrier(self) -> None:
        self.dist.barrier(group=self.group)

    def close(self) -> None:
        if self.created:
            self.dist.destroy_process_group()


def _launched_distributed() -> bool:
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


# ----------------------------------------------------------------------------- files


def _block(r: Any) -> dict[str, Any]:
    """ConventionResult -> {"samples", "l2", "collision_<det>"..., "curb"} (NaN -> None)."""
    d = r.to_dict()
    out = {"samples": d["samples"], "l2": d["l2"]}
    out.update({f"collision_{det}": v for det, v in d["collision"].items()})
    out["curb"] = d["curb"]
    return out


def metrics_json(
    header: PlansHeader,
    validation: ValidationReport,
    planning: dict[str, PlanningResult],
    kinematics: dict[str, dict[str, Any]],
    evals: Sequence[SampleEval],
    cfg: MetricsConfig,
    plans_sha256: str,
) -> dict[str, Any]:
    """The content of metrics.json (METRICS.md "Results files")."""
    from ppad_opt.config import config_hash, to_dict

    kinds = [k for k in PLAN_KINDS if k in planning]
    raw = planning["raw"].to_dict()
    conventions = list(raw["conventions"])
    floor = {
        c: {
            (k if k == "curb" else f"collision_{k}"): v
            for k, v in raw["gt_floor"][c].items()
        }
        for c in conventions
    }  # fmt: skip
    for c in conventions:
        floor[c] = {"samples": raw["conventions"][c]["samples"], **floor[c]}
    statuses: dict[str, int] = {}
    for s in evals:
        if s.refine_status is not None:
            statuses[s.refine_status] = statuses.get(s.refine_status, 0) + 1
    slices = {
        name: {c: {k: _block(planning[k].slices[name][c]) for k in kinds} for c in conventions}
        for name in planning["raw"].slices
    }
    extra: dict[str, Any] = {}
    if "refined" in kinds:
        extra["refine"] = refine_summary(
            [s.refine_status or "" for s in evals], [s.refine_ms for s in evals],
            [s.shift_m for s in evals], [s.kinematics["refined"] for s in evals],
        )  # fmt: skip
    with_forecasts = [s.predicted for s in evals if s.predicted is not None]
    if with_forecasts:
        hits = {k: [p[k] for p in with_forecasts] for k in kinds}
        extra["predicted_collision"] = {
            "samples": len(with_forecasts),
            "min_prob": cfg.predicted_min_prob,
            **predicted_summary(hits, cfg.horizon_steps, cfg.horizons_s),
        }
    return {
        "metric_version": METRIC_VERSION,
        "convention": {
            c: {k: _block(planning[k].conventions[c]) for k in kinds} for c in conventions
        },
        "gt_floor": floor,
        "flags": {
            "ego_status_in_bev": header.flags.ego_status_in_bev,
            "ego_status_in_planner": header.flags.ego_status_in_planner,
            "command_source": header.flags.command_source,
        },
        "samples": {
            "evaluated": len(evals),
            "fut_valid": int(sum(s.metrics["raw"].fut_valid for s in evals)),
            "skipped": validation.skipped,
            "skipped_reasons": validation.skipped_reasons,
            "ignored_records": validation.ignored_records,
            "refine_status": dict(sorted(statuses.items())),
        },
        "slices": slices,
        "kinematics": kinematics,
        **extra,
        "plans": {
            "producer": header.to_dict()["producer"],
            "dataset": header.to_dict()["dataset"],
            "ppad_opt_version": header.ppad_opt_version,
            "sha256": plans_sha256,
        },
        "config": {"hash": config_hash(cfg), "metrics": to_dict(cfg)},
    }


def per_sample_csv(evals: Sequence[SampleEval]) -> str:
    """One row per sample and plan kind: plan, token, scene, frame, command (name), speed,
    fut_valid, per-step validity / L2 / collisions per detector (plan and GT) / curb, then the
    kinematic report (any violation; per quantity its peak and whether it is violated)."""
    rows: list[dict[str, Any]] = []
    for s in evals:
        for kind in PLAN_KINDS:
            if kind not in s.metrics:
                continue
            base = sample_row(s.metrics[kind])
            row: dict[str, Any] = {"plan": kind, "sample_token": base.pop("sample_token")}
            row.update(scene=s.scene, frame=s.frame)
            row["command"] = Command(base.pop("command")).name.lower()
            row.update(base)
            kin = s.kinematics[kind]
            row["kin_any_violation"] = int(kin.any_violation)
            for q in KINEMATIC_QUANTITIES:
                row[f"kin_{q}_peak"] = kin.max_value[q]
                row[f"kin_{q}_violated"] = int(kin.violating_knots[q] > 0)
            row["refine_status"] = s.refine_status if kind == "refined" else ""
            rows.append(row)
    buf = io.StringIO()
    if rows:
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return buf.getvalue()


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
    dist = _Dist() if _launched_distributed() else None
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
        seconds = time.perf_counter() - start
        out = Path(out_dir)
        if rank == 0:
            atomic_write_json(out / METRICS_FILE, metrics, indent=1)
            atomic_write_text(out / PER_SAMPLE_FILE, per_sample_csv(evals))
            timing = {
                "seconds": seconds,
                "samples_per_s": len(evals) / max(seconds, 1e-9),
                "world_size": world,
                "distributed_init_s": dist_init_s,  # importing torch + rendezvous
            }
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
    )
