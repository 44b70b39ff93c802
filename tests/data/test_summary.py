"""The dataset summary's interaction check, on a named scene whose answer is known by hand."""

from dataclasses import replace

import numpy as np

from ppad_opt.data.cache import Cache
from ppad_opt.data.summary import (
    dataset_summary,
    first_collision_step,
    plan_collides,
    straight_ahead_plan,
)
from ppad_opt.types import AgentFutures, SampleRecord


def _with_stopped_car_ahead(record: SampleRecord, gap_m: float) -> SampleRecord:
    """Keep one agent and park it, 4.6 x 1.9 m, `gap_m` ahead of the LiDAR on the ego's path."""
    agents = record.agents
    one = replace(
        agents,
        center_m=np.array([[0.0, gap_m, 0.8]]),
        size_wlh_m=np.array([[1.9, 4.6, 1.6]]),
        yaw_rad=np.array([np.pi / 2]),
        velocity_mps=np.zeros((1, 2)),
        label=agents.label[:1],
        category=agents.category[:1],
        instance_token=agents.instance_token[:1],
        attribute=agents.attribute[:1],
        num_lidar_pts=agents.num_lidar_pts[:1],
        visibility=agents.visibility[:1],
    )
    t = record.agent_futures.xy.shape[1]
    futures = AgentFutures(
        xy=np.tile([[0.0, gap_m]], (1, t, 1)).reshape(1, t, 2),
        yaw_rad=np.full((1, t), np.pi / 2),
        valid=np.ones((1, t), dtype=bool),
    )
    return replace(record, agents=one, agent_futures=futures)


def test_straight_plan_hits_a_stopped_car_at_the_step_geometry_predicts(named_cache: Cache):
    record = named_cache.record(0)  # ego at 5 m/s on a straight lane
    speed = float(np.linalg.norm(record.ego_state.velocity_mps))
    assert abs(speed - 5.0) < 0.05
    plan = straight_ahead_plan(record)
    assert np.allclose(plan[:, 1], speed * 0.5 * np.arange(1, 7))
    # ego box front = y + 0.5 (centre ahead of the LiDAR) + 4.084 / 2 = y + 2.542; the car's
    # rear = gap - 2.3. At 5 m/s y = 2.5 k, so contact needs 2.5 k + 2.542 > gap - 2.3.
    assert first_collision_step(_with_stopped_car_ahead(record, 19.0), plan) == 6  # 17.54 > 16.7
    assert first_collision_step(_with_stopped_car_ahead(record, 12.0), plan) == 3  # 10.04 > 9.7
    assert not plan_collides(_with_stopped_car_ahead(record, 20.0), plan)  # 17.54 < 17.7
    # standing still is always clear of a car 10 m ahead
    assert not plan_collides(_with_stopped_car_ahead(record, 10.0), np.zeros((6, 2)))


def test_summary_counts_match_the_cache(named_cache: Cache):
    s = dataset_summary(named_cache)
    assert s.samples == len(named_cache)
    assert sum(s.commands.values()) == s.samples
    assert s.fut_valid == sum(named_cache.record(i).fut_valid for i in range(len(named_cache)))
    assert s.expert_collision_rate == 0.0
