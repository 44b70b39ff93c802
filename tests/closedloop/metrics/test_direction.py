"""DDC: distance driven against the lane in a 1 s window: < 2 m 1, < 6 m 0.5, else 0."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics import MetricsConfig
from ppad_opt.closedloop.metrics.direction import driving_direction_compliance
from ppad_opt.closedloop.metrics.ego_lanes import ego_lanes
from tests.closedloop.metrics.scenes import DT, ego_track, straight_line, straight_two_way_road


def _wrong_way(speed: float, moving_steps: int, n: int = 40) -> tuple[float, float]:
    """The ego in the eastbound lane driving west at `speed` for `moving_steps`, then stopped."""
    x = 100.0 - speed * DT * np.minimum(np.arange(n), moving_steps)
    xy = np.stack([x, np.full(n, -1.75)], axis=-1)
    road = straight_two_way_road()
    ego = ego_track(xy, yaw=np.pi)
    lanes = ego_lanes(road, ego.corners(), ego.center_xy)
    return driving_direction_compliance(
        road, ego.center_xy, lanes.center_route, DT, MetricsConfig()
    )


def test_three_metres_against_the_lane_in_one_second_scores_half():
    score, against = _wrong_way(3.0, 10)
    assert score == 0.5 and abs(against - 3.0) < 1e-9


def test_short_reverse_is_tolerated_and_a_long_one_is_not():
    assert _wrong_way(1.5, 10)[0] == 1.0
    score, against = _wrong_way(7.0, 30)
    assert score == 0.0 and abs(against - 7.7) < 1e-9  # 11 steps of 0.7 m in the window


def test_driving_along_the_lane_is_compliant():
    road = straight_two_way_road()
    ego = ego_track(straight_line(10.0, -1.75, 10.0, 40))
    lanes = ego_lanes(road, ego.corners(), ego.center_xy)
    cfg = MetricsConfig()
    assert driving_direction_compliance(road, ego.center_xy, lanes.center_route, DT, cfg) == (
        1.0,
        0.0,
    )
