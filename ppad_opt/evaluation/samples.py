"""Per-sample evaluation and the results files of `ppad eval` (`ppad_opt.evaluation.evaluate` runs
them).

`evaluate_one` scores one sample's raw (and refined) plan: `ppad_opt.metrics.evaluate_sample`
(per-step L2, the three collision detectors, curb, the GT's own), the kinematic checks (the raw
plan densified to `cfg.knot_dt_s` from the ego velocity at t0; a refined plan at the refiner's
own knots when the plans carry them), the L2 shift of refinement and the collisions with the
plans' own forecasts. `metrics_json` and `per_sample_csv` write what `evaluate` aggregated.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ppad_opt.atomic import csv_text
from ppad_opt.kinematics import (
    KINEMATIC_QUANTITIES,
    KinematicReport,
    check_kinematics,
    dense_from_states,
    densify,
)
from ppad_opt.metrics.aggregate import PlanningResult
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.metrics.predicted_collision import predicted_collisions
from ppad_opt.metrics.refine_effect import predicted_summary, refine_summary
from ppad_opt.metrics.sample_metrics import SampleMetrics, evaluate_sample, sample_row
from ppad_opt.plans.format import PlanRecord, PlansHeader
from ppad_opt.plans.validation import ValidationReport
from ppad_opt.types import Command, SampleRecord

__all__ = [
    "METRIC_VERSION",
    "PLAN_KINDS",
    "SampleEval",
    "evaluate_one",
    "kinematics_summary",
    "metrics_json",
    "per_sample_csv",
    "refine_times_of",
]

# Bump when a number in metrics.json changes meaning (definitions, masking, keys).
METRIC_VERSION = 1
PLAN_KINDS: tuple[str, ...] = ("raw", "refined")


@dataclass(frozen=True)
class SampleEval:
    """Everything computed for one sample: metrics and kinematic report per plan kind.

    index: the cache sample index (the order of aggregation); metrics / kinematics: plan kind
    ("raw", "refined") -> result; refine_status: the plans' refiner status, if any;
    refine_ms: the refiner's time [ms] from the refine run's CSV next to the plans
    (`refine_times_of`), if there is one; shift_m: mean |refined - raw| over the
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
                      None, shift, predicted)  # fmt: skip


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
        status_list = [s.refine_status or "" for s in evals]
        refined = [s.kinematics["refined"] for s in evals]
        extra["refine"] = refine_summary(status_list, [s.shift_m for s in evals], refined)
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


def refine_times_of(plans_path: str | Path) -> dict[str, float]:
    """sample token -> refiner time [ms] from `<plans>.refine.csv`, the per-sample report that
    `ppad refine` / `ppad plan --refine` write next to the plans (column `refine_ms`); {}
    when there is none or it has no such column (then the times are "not recorded")."""
    path = Path(plans_path).with_suffix(".refine.csv")
    if not path.is_file():
        return {}
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows or "refine_ms" not in rows[0]:
        return {}
    return {r["sample_token"]: float(r["refine_ms"]) for r in rows}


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
    return csv_text(rows)
