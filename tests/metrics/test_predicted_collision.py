"""Collisions with the plans' own forecasts: a car parked on the ego's lane, worked out by hand.

The ego drives straight ahead at 4 m/s: plan (0, 2k) m at step k. Its footprint (4.084 x 1.85
m, centred 0.5 m ahead) spans y in [2k - 1.542, 2k + 2.542]. The car (4.5 x 1.9 m, heading
+y) stands at (0, 8): y in [5.75, 10.25]. Overlap at steps 2 (up to 6.542) to 5 (from 8.458);
step 6 starts at 10.458.
"""

from __future__ import annotations

import math

import numpy as np

from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.metrics.predicted_collision import mode_headings, predicted_collisions
from ppad_opt.plans.format import AgentForecasts

CFG = MetricsConfig()
PLAN = np.stack([np.zeros(6), 2.0 * np.arange(1, 7)], axis=1)
PARKED = [False, True, True, True, True, False]


def _car(modes_xy: np.ndarray, scores: list[float], detection: float | None = None):
    return AgentForecasts(
        center_m=np.array([[0.0, 8.0, 0.0]]),
        size_wlh_m=np.array([[1.9, 4.5, 1.6]]),
        yaw_rad=np.array([math.pi / 2]),
        label=np.zeros(1, dtype=np.int64),
        modes_xy=modes_xy[None],
        scores=np.array([scores]),
        detection_score=None if detection is None else np.array([detection]),
    )


def _parked(m: int = 1) -> np.ndarray:
    return np.broadcast_to(np.array([0.0, 8.0]), (m, 6, 2)).copy()


def test_a_parked_car_on_the_lane_is_hit_at_steps_two_to_five():
    assert predicted_collisions(PLAN, _car(_parked(), [0.9]), CFG).tolist() == PARKED


def test_unlikely_modes_and_weak_detections_are_not_obstacles():
    assert not predicted_collisions(PLAN, _car(_parked(), [0.05]), CFG).any()
    assert not predicted_collisions(PLAN, _car(_parked(), [1.0], detection=0.05), CFG).any()
    # P(det) x P(mode) = 0.5 x 0.3 = 0.15 >= 0.1 counts
    assert predicted_collisions(PLAN, _car(_parked(), [0.3], detection=0.5), CFG).any()


def test_a_mode_on_the_next_lane_and_nan_positions_do_not_collide():
    beside = _parked()
    beside[..., 0] = 3.5  # car's left edge at 2.55 m, ego's right edge at 0.925 m
    assert not predicted_collisions(PLAN, _car(beside, [1.0]), CFG).any()
    unknown = np.concatenate([_parked(), np.full((1, 6, 2), np.nan)])
    assert predicted_collisions(PLAN, _car(unknown, [0.5, 0.5]), CFG).tolist() == PARKED
    assert not predicted_collisions(PLAN, None, CFG).any()


def test_mode_headings_follow_the_path_and_hold_the_box_yaw_when_standing():
    moving = np.stack([np.arange(1, 7) * 2.0, np.zeros(6)], axis=1)[None, None]
    start = np.zeros((1, 2))
    np.testing.assert_allclose(mode_headings(start, np.array([1.0]), moving, 1.0), 0.0)
    standing = np.zeros((1, 1, 6, 2))
    np.testing.assert_allclose(mode_headings(start, np.array([1.0]), standing, 1.0), 1.0)
