"""aggregate: means, rates and per-km figures of two hand-made scenario metrics."""

from __future__ import annotations

import dataclasses
import math

import pytest

from ppad_opt.closedloop.metrics import ScenarioMetrics, aggregate, score_scenario
from ppad_opt.closedloop.metrics.aggregate import MEAN_KEYS
from tests.closedloop.metrics.scenes import ego_track, straight_line, straight_two_way_road, trace


def _pair() -> tuple[ScenarioMetrics, ScenarioMetrics]:
    clean = score_scenario(
        trace(ego_track(straight_line(10.0, -1.75, 8.0, 51))), straight_two_way_road()
    )
    crash = dataclasses.replace(
        clean,
        name="scene-0002@0s",
        score_nuplan=0.0,
        score_pdms=0.25,
        no_ego_at_fault_collisions=0.0,
        route_completion=0.5,
        collisions_at_fault=1,
        collisions_not_at_fault=2,
        distance_km=0.06,
        junction_right_of_way_violations=1,
    )
    return clean, crash


def test_two_scenarios_by_hand():
    clean, crash = _pair()  # clean: 40 m, crash: 60 m, 3 collisions
    out = aggregate([clean, crash])
    assert out["score_nuplan"] == 0.5 and out["score_pdms"] == 0.625
    assert out["route_completion"] == 0.75 and out["no_ego_at_fault_collisions"] == 0.5
    assert out["collision_at_fault_rate"] == 0.5
    assert abs(out["collisions_per_km"] - 30.0) < 1e-9
    assert abs(out["at_fault_collisions_per_km"] - 10.0) < 1e-9
    assert out["junction_right_of_way_violation_rate"] == 0.5
    assert out["num_scenarios"] == 2.0 and abs(out["distance_km"] - 0.1) < 1e-12
    assert set(MEAN_KEYS) <= set(out)


def test_no_distance_gives_zero_or_undefined_rates_and_no_metrics_is_refused():
    clean, crash = _pair()
    still = dataclasses.replace(clean, distance_km=0.0)
    assert aggregate([still])["collisions_per_km"] == 0.0
    assert math.isnan(aggregate([dataclasses.replace(crash, distance_km=0.0)])["collisions_per_km"])
    with pytest.raises(ValueError, match="no scenario metrics"):
        aggregate([])
