"""SLC: nuPlan's overspeed integral over 2.23 m/s times the scenario duration."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics import MetricsConfig
from ppad_opt.closedloop.metrics.speed_limit import speed_limit_compliance
from tests.closedloop.metrics.scenes import DT, LIMIT, straight_two_way_road

CFG = MetricsConfig()
N = 101


def test_one_metre_per_second_over_for_the_whole_scenario():
    road = straight_two_way_road()
    score, peak = speed_limit_compliance(road, np.full(N, LIMIT + 1.0), ((0,),) * N, DT, CFG)
    # loss = 1 m/s * 101 steps * 0.1 s / (2.23 m/s * 10 s)
    assert abs(score - (1.0 - 1.01 / 2.23)) < 1e-12 and abs(peak - 1.0) < 1e-12


def test_at_the_limit_or_outside_any_lane_is_compliant():
    road = straight_two_way_road()
    assert speed_limit_compliance(road, np.full(N, LIMIT), ((0,),) * N, DT, CFG) == (1.0, 0.0)
    assert speed_limit_compliance(road, np.full(N, 30.0), ((),) * N, DT, CFG) == (1.0, 0.0)


def test_far_over_the_limit_scores_zero():
    road = straight_two_way_road()
    assert speed_limit_compliance(road, np.full(N, LIMIT + 3.0), ((1,),) * N, DT, CFG)[0] == 0.0
