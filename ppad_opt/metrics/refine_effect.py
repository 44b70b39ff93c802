"""What refinement changed, over a plans file with raw and refined plans (metrics.json "refine").

- status_counts: the plans' `refine_status` by kind: "solved", "solved inaccurate" (accepted
  after the post-check), "collision not avoided" (accepted, kinematically feasible, but still
  overlapping a predicted agent that some plan could escape), "collision unavoidable" (the
  same, with an agent no plan can escape), "fallback: <why>" (the reason's first clause; the
  refined plan is then the raw one); fallback_rate = fallbacks / samples;
  collision_not_avoided / collision_unavoidable: the accepted samples whose refined plan still
  collides, counted apart (`ppad_opt/refine_status.py`);
- l2_shift_m: per sample, the mean over the T steps of |refined - raw| [m] (0 for fallbacks);
  mean / median / max over all samples and over the accepted ones;
- kinematics_accepted: the samples whose refinement was accepted, how many of them still
  violate a kinematic limit in `ppad eval`'s check (`kinematics.check_kinematics` on the
  refiner's knots, `RefinedKnots`, when the plans carry them), per quantity;
- predicted_collision (also without refinement, when the plans carry forecasts): per plan kind
  and horizon h, the fraction of samples whose plan overlaps a considered predicted box at some
  step <= h (`predicted_collision`).

The collisions with the ground-truth agents, L2 and curb of raw and refined plans are the
convention blocks of metrics.json; this block adds what only the pair of plans tells.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ppad_opt.kinematics import KINEMATIC_QUANTITIES, KinematicReport
from ppad_opt.refine_status import (
    FALLBACK_PREFIX,
    STATUS_COLLISION_NOT_AVOIDED,
    STATUS_COLLISION_UNAVOIDABLE,
)

__all__ = ["FALLBACK_PREFIX", "predicted_summary", "refine_summary", "refine_times", "status_kind"]


def status_kind(status: str) -> str:
    """The counting key of a `refine_status`: the status, a fallback's reason cut at its
    first colon ("fallback: osqp status 'primal infeasible'")."""
    if not status.startswith(FALLBACK_PREFIX):
        return status
    return FALLBACK_PREFIX + status[len(FALLBACK_PREFIX) :].split(":")[0].strip()


def _stats(values: Sequence[float], pcts: bool = False) -> dict[str, float | None]:
    a = np.asarray(values, dtype=np.float64)
    names = ("mean", "median", "max", "p95") if pcts else ("mean", "median", "max")
    if a.size == 0:
        return dict.fromkeys(names)
    found = {"mean": a.mean(), "median": np.median(a), "max": a.max()}
    if pcts:
        found["p95"] = np.percentile(a, 95)
    return {k: float(v) for k, v in found.items()}


def refine_times(refine_ms: Sequence[float | None]) -> dict[str, float | int | None]:
    """median / p95 / mean / max of the per-sample refiner times [ms] that were recorded, and
    how many: the "refine_ms" of timing.json (times are not in metrics.json, which a rerun
    reproduces to the byte)."""
    times = [t for t in refine_ms if t is not None]
    return {**_stats(times, pcts=True), "samples": len(times)}


def refine_summary(
    statuses: Sequence[str],
    shifts_m: Sequence[float],
    refined_kinematics: Sequence[KinematicReport],
) -> dict[str, Any]:
    """The "refine" block (module docstring) of one plans file's evaluated samples, in order:
    statuses, L2 shifts [m] and the refined plans' kinematic reports."""
    n = len(statuses)
    kinds: dict[str, int] = {}
    for s in statuses:
        kinds[status_kind(s)] = kinds.get(status_kind(s), 0) + 1
    accepted = [not s.startswith(FALLBACK_PREFIX) for s in statuses]
    reports = [r for r, ok in zip(refined_kinematics, accepted, strict=True) if ok]
    return {
        "samples": n,
        "status_counts": dict(sorted(kinds.items())),
        "accepted": int(sum(accepted)),
        "fallbacks": n - int(sum(accepted)),
        "fallback_rate": (n - sum(accepted)) / n if n else None,
        "collision_not_avoided": sum(s == STATUS_COLLISION_NOT_AVOIDED for s in statuses),
        "collision_unavoidable": sum(s == STATUS_COLLISION_UNAVOIDABLE for s in statuses),
        "l2_shift_m": {
            "all": _stats(shifts_m),
            "accepted": _stats([d for d, ok in zip(shifts_m, accepted, strict=True) if ok]),
        },
        "kinematics_accepted": {
            "samples": len(reports),
            "violating": int(sum(r.any_violation for r in reports)),
            "per_quantity": {
                q: int(sum(r.violating_knots[q] > 0 for r in reports)) for q in KINEMATIC_QUANTITIES
            },
        },
    }


def predicted_summary(
    hits: Mapping[str, Sequence[np.ndarray]],
    horizon_steps: Sequence[int],
    horizons_s: Sequence[int],
) -> dict[str, dict[str, float | None]]:
    """plan kind -> {"<h>s": fraction of samples colliding with a predicted box by step h}
    from per-sample (T,) bool hits."""
    out: dict[str, dict[str, float | None]] = {}
    for kind, per_sample in hits.items():
        out[kind] = {
            f"{h}s": (float(np.mean([x[:k].any() for x in per_sample])) if per_sample else None)
            for h, k in zip(horizons_s, horizon_steps, strict=True)
        }
    return out
