"""Planning metrics in every convention (METRICS.md): per-sample functions + accumulators.

    from ppad_opt.metrics import MetricsConfig, PlanningAccumulator, evaluate_sample
    acc = PlanningAccumulator(cfg)
    for record, plan in ...:
        acc.add(evaluate_sample(record, plan, cfg))
    acc.result().to_dict()

Definitions live in the module docstrings: `l2.py`, `grid.py`, `collision.py`, `curb.py`,
`sample_metrics.py` (per sample) and `aggregate.py` (conventions, GT floor, slices).
"""

from ppad_opt.kinematics import KinematicLimits
from ppad_opt.metrics.aggregate import ConventionResult, PlanningAccumulator, PlanningResult
from ppad_opt.metrics.metrics_config import CONVENTIONS, DETECTORS, MetricsConfig
from ppad_opt.metrics.motion import MotionAccumulator, MotionMetrics, min_ade_fde_mr
from ppad_opt.metrics.plan_kinematics import KinematicsAccumulator, plan_kinematics
from ppad_opt.metrics.sample_metrics import (
    PlanError,
    SampleMetrics,
    check_plan,
    evaluate_plans,
    evaluate_sample,
    sample_row,
)

__all__ = [
    "CONVENTIONS",
    "DETECTORS",
    "ConventionResult",
    "KinematicLimits",
    "KinematicsAccumulator",
    "MetricsConfig",
    "MotionAccumulator",
    "MotionMetrics",
    "PlanError",
    "PlanningAccumulator",
    "PlanningResult",
    "SampleMetrics",
    "check_plan",
    "evaluate_plans",
    "evaluate_sample",
    "min_ade_fde_mr",
    "plan_kinematics",
    "sample_row",
]
