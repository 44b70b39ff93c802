"""Kinematic checks of plans on records, and their aggregation."""

import numpy as np
import pytest

from ppad_opt.kinematics import KinematicLimits
from ppad_opt.metrics import KinematicsAccumulator, MetricsConfig, PlanError, plan_kinematics
from tests.metrics.records import empty_road, straight_plan


def test_plan_kinematics_starts_from_the_ego_velocity():
    cfg = MetricsConfig(kinematics=KinematicLimits(max_speed_mps=10.0))
    record = empty_road()  # ego at 5 m/s forward
    ok = plan_kinematics(record, straight_plan(5.0), cfg)
    assert not ok.any_violation and ok.max_value["speed"] == pytest.approx(5.0)
    fast = plan_kinematics(record, straight_plan(12.0), cfg)
    # from 5 m/s to an average of 12 m/s: the spline must accelerate hard, then exceed 10 m/s
    assert fast.violated["speed"] and fast.violated["accel"]
    acc, other = KinematicsAccumulator(), KinematicsAccumulator()
    acc.add(ok)
    other.add(fast)
    acc.merge(other)
    res = acc.result()
    assert res["samples"] == 2 and res["violation_rate"] == 0.5
    speed = res["per_quantity"]["speed"]
    assert speed["violation_rate"] == 0.5
    assert speed["max_excess"] == pytest.approx(fast.excess["speed"])
    assert speed["mean_excess"] == pytest.approx(fast.excess["speed"])
    with pytest.raises(PlanError, match="not finite"):
        plan_kinematics(record, np.full((6, 2), np.nan), cfg)
