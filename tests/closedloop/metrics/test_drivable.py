"""DAC: a corner 0.5 m off the road fails, 0.2 m passes (nuPlan's 0.3 m tolerance)."""

from __future__ import annotations

from ppad_opt.closedloop.metrics import MetricsConfig
from ppad_opt.closedloop.metrics.drivable import drivable_area_compliance
from ppad_opt.closedloop.metrics.ego_lanes import ego_lanes
from tests.closedloop.metrics.scenes import EGO_W, ego_track, straight_line, straight_two_way_road


def _dac(ego_y: float) -> tuple[float, float]:
    road = straight_two_way_road()
    ego = ego_track(straight_line(10.0, ego_y, 5.0, 30))
    lanes = ego_lanes(road, ego.corners(), ego.center_xy)
    return drivable_area_compliance(road, ego.corners(), lanes, MetricsConfig())


def test_corner_half_a_metre_off_the_road_fails():
    score, out = _dac(-3.5 - 0.5 + EGO_W / 2)  # right edge at y = -4.0, the kerb at -3.5
    assert score == 0.0 and abs(out - 0.5) < 1e-9


def test_corner_twenty_centimetres_off_the_road_passes():
    score, out = _dac(-3.5 - 0.2 + EGO_W / 2)
    assert score == 1.0 and abs(out - 0.2) < 1e-9


def test_ego_inside_its_lane_passes_with_no_distance_out():
    assert _dac(-1.75) == (1.0, 0.0)
