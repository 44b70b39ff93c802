"""EP (nuPlan's ratio with its 2 m floor), making progress, route completion."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics import MetricsConfig
from ppad_opt.closedloop.metrics.progress import ego_progress, route_arc_length, route_completion
from tests.closedloop.metrics.scenes import straight_line

CFG = MetricsConfig()
N = 51
EXPERT = straight_line(0.0, -1.75, 10.0, N)  # 50 m in 5 s
ROUTE = EXPERT.copy()


def test_ego_at_half_the_expert_progress_scores_half():
    ep, ego_m, expert_m = ego_progress(ROUTE, straight_line(0.0, -1.75, 5.0, N), EXPERT, CFG)
    assert (round(ep, 9), round(ego_m, 9), round(expert_m, 9)) == (0.5, 25.0, 50.0)
    assert route_completion(ROUTE, straight_line(0.0, -1.75, 5.0, N)) == 0.5


def test_expert_completes_its_route_and_a_faster_ego_is_clipped():
    assert ego_progress(ROUTE, EXPERT, EXPERT, CFG)[0] == 1.0
    assert route_completion(ROUTE, EXPERT) == 1.0
    fast = straight_line(0.0, -1.75, 14.0, N)
    assert ego_progress(ROUTE, fast, EXPERT, CFG)[0] == 1.0
    assert route_completion(ROUTE, fast) == 1.0


def test_standing_expert_and_standing_ego_score_one_and_reversing_scores_zero():
    still = np.tile([[0.0, -1.75]], (N, 1))
    assert ego_progress(still[:1], still, still, CFG)[0] == 1.0
    route = straight_line(-10.0, -1.75, 10.0, N)
    back = straight_line(0.0, -1.75, -1.0, N)  # 5 m backwards: below -2 m
    assert ego_progress(route, back, EXPERT, CFG)[0] == 0.0
    assert route_completion(route, back) == 0.0


def test_a_route_that_comes_back_past_its_start_is_not_short_cut():
    out = straight_line(0.0, 0.0, 10.0, 31)  # 30 m east
    back = straight_line(30.0, 1.0, -10.0, 31)  # then 30 m west, 1 m to the north
    route = np.concatenate([out, [[30.0, 0.5]], back])
    s = route_arc_length(route, route)
    assert np.all(np.diff(s) > 0) and abs(s[-1] - 61.0) < 1e-9
