"""The per-sample rows of the report: every constraint of the raw and the refined plan.

One row per evaluated sample (cache order): token, scene, frame, command, speed [m/s],
fut_valid, the refiner's status, time [ms] and L2 shift [m] (empty without refinement), then
for each plan kind k ("raw", "refined"): `k_l2_avg_m` (mean L2 over the valid steps),
`k_l2_3s_m` (at the last step, NaN when it has no GT), `k_collision_<detector>` and `k_curb`
(1 when some step hits and the GT trajectory does not there: the GT-masked rule of the metrics),
`k_predicted_collision` (1 when some step overlaps a considered predicted agent; empty without
forecasts), `k_kinematic_any`, and per kinematic quantity q `k_<q>_peak` (its largest magnitude,
units of `KinematicLimits`) and `k_<q>_excess` (how far past the limit, 0 when within).

`severity` ranks samples for the report's pictures: for the raw plan, the sum over quantities
of min(excess / limit, 1), plus 1 for each of a box collision, a curb crossing and a
predicted-agent collision; ties by the raw mean L2, then cache order. The cap keeps a car at
walking pace, whose tiny sideways step is a huge curvature, from outranking a plan that
breaks several limits or hits something.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ppad_opt.evaluation.samples import PLAN_KINDS, SampleEval
from ppad_opt.kinematics import KINEMATIC_QUANTITIES
from ppad_opt.metrics.metrics_config import DETECTORS
from ppad_opt.types import Command

__all__ = ["sample_rows", "severity", "violating_steps", "worst_samples"]


def _kind_cells(s: SampleEval, kind: str) -> dict[str, Any]:
    m, kin = s.metrics[kind], s.kinematics[kind]
    valid = m.valid.astype(bool)
    out: dict[str, Any] = {
        f"{kind}_l2_avg_m": float(m.l2_m[valid].mean()) if valid.any() else math.nan,
        f"{kind}_l2_3s_m": float(m.l2_m[-1]) if valid[-1] else math.nan,
    }
    for det in DETECTORS:
        hit = m.collision[det] & ~m.gt_collision[det] & valid
        out[f"{kind}_collision_{det}"] = int(hit.any())
    out[f"{kind}_curb"] = int((m.curb & ~m.gt_curb & valid).any())
    pred = s.predicted.get(kind) if s.predicted is not None else None
    out[f"{kind}_predicted_collision"] = "" if pred is None else int(pred.any())
    out[f"{kind}_kinematic_any"] = int(kin.any_violation)
    for q in KINEMATIC_QUANTITIES:
        out[f"{kind}_{q}_peak"] = round(float(kin.max_value[q]), 6)
        out[f"{kind}_{q}_excess"] = round(float(kin.excess[q]), 6)
    return out


def sample_rows(evals: Sequence[SampleEval]) -> list[dict[str, Any]]:
    """The report's CSV rows (module docstring), one per sample of `evals`, in their order."""
    rows = []
    for s in evals:
        raw = s.metrics["raw"]
        row: dict[str, Any] = {
            "sample_token": raw.sample_token,
            "scene": s.scene,
            "frame": s.frame,
            "command": Command(raw.command).name.lower(),
            "speed_mps": round(raw.speed_mps, 4),
            "fut_valid": int(raw.fut_valid),
            "refine_status": s.refine_status or "",
            "refine_ms": "" if s.refine_ms is None else round(s.refine_ms, 3),
            "l2_shift_m": round(s.shift_m, 6) if "refined" in s.metrics else "",
        }
        for kind in PLAN_KINDS:
            if kind in s.metrics:
                row.update(_kind_cells(s, kind))
        rows.append(row)
    return rows


def severity(s: SampleEval, limits: Mapping[str, float]) -> float:
    """How badly the raw plan of `s` breaks its constraints (module docstring)."""
    kin, m = s.kinematics["raw"], s.metrics["raw"]
    valid = m.valid.astype(bool)
    score = sum(min(kin.excess[q] / limits[q], 1.0) for q in KINEMATIC_QUANTITIES)
    score += float((m.collision["box"] & ~m.gt_collision["box"] & valid).any())
    score += float((m.curb & ~m.gt_curb & valid).any())
    if s.predicted is not None:
        score += float(s.predicted["raw"].any())
    return float(score)


def worst_samples(
    evals: Sequence[SampleEval], limits: Mapping[str, float], n: int
) -> list[SampleEval]:
    """The n samples with the highest `severity` (ties: higher raw mean L2, then cache order)."""

    def key(s: SampleEval) -> tuple[float, float, int]:
        m = s.metrics["raw"]
        l2 = float(m.l2_m[m.valid.astype(bool)].mean()) if m.valid.any() else 0.0
        return (-severity(s, limits), -l2, s.index)

    return sorted(evals, key=key)[:n] if n > 0 else []


def violating_steps(s: SampleEval, kind: str) -> np.ndarray:
    """(T,) bool: steps of plan `kind` that hit a GT box (masked), cross the curb or overlap
    a predicted agent: the crosses of the report's pictures."""
    m = s.metrics[kind]
    valid = m.valid.astype(bool)
    steps = (m.collision["box"] & ~m.gt_collision["box"] & valid) | (m.curb & ~m.gt_curb & valid)
    if s.predicted is not None and kind in s.predicted:
        steps = steps | s.predicted[kind]
    return np.asarray(steps, dtype=bool)
