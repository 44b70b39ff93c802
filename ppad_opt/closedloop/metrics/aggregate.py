"""The metrics of a set of scenarios, reduced to one number each.

Scores and sub-metrics are means over scenarios (nuPlan and NAVSIM average their scenario
scores); rates are shares of scenarios; per-km figures divide totals over all scenarios by the
total distance driven (0 when there is nothing to count, nan for collisions over no
distance).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ppad_opt.closedloop.metrics.scores import ScenarioMetrics

__all__ = ["MEAN_KEYS", "aggregate"]

# means over scenarios, by their nuPlan names (route_completion: ours)
MEAN_KEYS: tuple[str, ...] = (
    "score_nuplan",
    "score_pdms",
    "route_completion",
    "no_ego_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "ego_is_making_progress",
    "ego_progress_along_expert_route",
    "time_to_collision_within_bound",
    "speed_limit_compliance",
    "ego_is_comfortable",
)


def _per_km(count: int, km: float) -> float:
    if count == 0:
        return 0.0
    return count / km if km > 0 else float("nan")


def aggregate(metrics: Sequence[ScenarioMetrics]) -> dict[str, float]:
    """Means of `MEAN_KEYS`, then collision_at_fault_rate (share of scenarios with an at-fault
    collision), collisions_per_km (all ego collisions / total km), at_fault_collisions_per_km,
    junction_right_of_way_violation_rate (share with a violation), kinematic_violation_rate
    (share with a step past a kinematic limit), distance_km (total) and num_scenarios.
    Raises ValueError on no scenarios."""
    if not metrics:
        raise ValueError("aggregate: no scenario metrics")
    out = {k: float(np.mean([getattr(m, k) for m in metrics])) for k in MEAN_KEYS}
    km = float(sum(m.distance_km for m in metrics))
    at_fault = sum(m.collisions_at_fault for m in metrics)
    total = at_fault + sum(m.collisions_not_at_fault for m in metrics)
    out["collision_at_fault_rate"] = float(np.mean([m.collisions_at_fault > 0 for m in metrics]))
    out["collisions_per_km"] = _per_km(total, km)
    out["at_fault_collisions_per_km"] = _per_km(at_fault, km)
    out["junction_right_of_way_violation_rate"] = float(
        np.mean([m.junction_right_of_way_violations > 0 for m in metrics])
    )
    out["kinematic_violation_rate"] = float(
        np.mean([any(k.violating_steps > 0 for k in m.kinematics.values()) for m in metrics])
    )
    out["distance_km"] = km
    out["num_scenarios"] = float(len(metrics))
    return out
