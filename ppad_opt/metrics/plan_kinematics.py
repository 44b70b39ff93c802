"""Kinematic checks of plans on samples, and their aggregation (METRICS.md "Kinematics").

A plan (T, 2) is densified from the sample's current state (origin, ego velocity at t0 in the
planning frame) to 0.1 s knots exactly as the refiner densifies it (`ppad_opt.kinematics`),
then each quantity is checked against `MetricsConfig.kinematics`. Aggregated per quantity:
violation rate (fraction of samples with a violation), mean excess over the violating
samples and max excess (how far past the limit, in the quantity's unit), mean of the
per-sample maxima; plus the rate of samples with any violation.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.kinematics import (
    KINEMATIC_QUANTITIES,
    KinematicReport,
    check_kinematics,
    densify,
)
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.metrics.sample_metrics import check_plan
from ppad_opt.types import SampleRecord

__all__ = ["KinematicsAccumulator", "plan_kinematics"]


def plan_kinematics(
    record: SampleRecord, plan_xy: np.ndarray, cfg: MetricsConfig
) -> KinematicReport:
    """Kinematic report of plan_xy (T, 2) [m, planning frame] starting from record's ego state.

    Raises PlanError for a plan of the wrong shape or with non-finite values.
    """
    plan = check_plan(record, plan_xy, cfg)
    v0 = np.asarray(record.ego_state.velocity_mps, dtype=np.float64)
    dense = densify(plan, v0, dt_s=cfg.step_dt_s, knot_dt_s=cfg.knot_dt_s)
    return check_kinematics(dense, cfg.kinematics)


class KinematicsAccumulator:
    """Mergeable sums over samples.

    `state` (Q, 4) float64 per quantity (`KINEMATIC_QUANTITIES` order): violating samples,
    sum of excess, max of excess, sum of max value; `samples` and `any_violation` counts.
    Merge: add everything except the max column, which takes the maximum.
    """

    def __init__(self) -> None:
        self.state = np.zeros((len(KINEMATIC_QUANTITIES), 4), dtype=np.float64)
        self.samples = 0
        self.any_violation = 0

    def add(self, report: KinematicReport) -> None:
        for i, q in enumerate(KINEMATIC_QUANTITIES):
            bad = report.violating_knots[q] > 0
            self.state[i, 0] += bad
            self.state[i, 1] += report.excess[q]
            self.state[i, 2] = max(self.state[i, 2], report.excess[q])
            self.state[i, 3] += report.max_value[q]
        self.samples += 1
        self.any_violation += int(report.any_violation)

    def merge(self, other: KinematicsAccumulator) -> None:
        self.state[:, [0, 1, 3]] += other.state[:, [0, 1, 3]]
        self.state[:, 2] = np.maximum(self.state[:, 2], other.state[:, 2])
        self.samples += other.samples
        self.any_violation += other.any_violation

    def result(self) -> dict[str, object]:
        """{"samples", "violation_rate", "per_quantity": {q: {"violation_rate",
        "mean_excess" (over violating samples, 0 without), "max_excess", "mean_max"}}};
        rates are fractions, NaN without samples."""
        n = self.samples if self.samples else float("nan")
        per: dict[str, dict[str, float]] = {}
        for i, q in enumerate(KINEMATIC_QUANTITIES):
            bad, excess, worst, maxima = self.state[i]
            per[q] = {
                "violation_rate": float(bad / n),
                "mean_excess": float(excess / bad) if bad else 0.0,
                "max_excess": float(worst),
                "mean_max": float(maxima / n),
            }
        return {
            "samples": self.samples,
            "violation_rate": float(self.any_violation / n),
            "per_quantity": per,
        }
