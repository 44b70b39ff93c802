"""LiveRecordBuilder: a live frame's record is the converter's record of the same sample.

The key test simulates the tiny world's val scene (seed 0) and compares, at keyframes 3 and 7,
the record built from the run so far with the converted record of the same sample of the
tiny dataroot (`tiny_world`): every field equal bit for bit, except the agent velocities
(speed x heading live, the devkit's centred difference in the cache) and what only the
future or the LiDAR knows (futures, fut_valid, num_lidar_pts, visibility).
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.closedloop.live_record import LiveRecordBuilder
from ppad_opt.config import config_hash
from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.data.converter import convert
from ppad_opt.types import Command, SampleRecord
from ppad_opt.world.generate import build_map, simulate_scenes
from ppad_opt.world.presets import TINY
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.scene_log import ATTRIBUTE_NAMES, AgentLog, EgoLog, SceneLog
from ppad_opt.world.tokens import make_token

KEYFRAMES = (3, 7)  # keyframe 7 holds a turning car: the largest velocity difference
VELOCITY_TOL_MPS = 1.0  # every agent
VELOCITY_TOL_MOST_MPS = 0.1  # 90 % of the agents


def log_until(log: SceneLog, step: int) -> SceneLog:
    """The run recorded so far: steps 0..step of `log`, nothing later."""
    ego = EgoLog(**{f.name: getattr(log.ego, f.name)[: step + 1] for f in fields(EgoLog)})
    a = log.agents
    per_step = ("xy", "yaw", "speed_mps", "present", "attribute")
    agents = replace(a, **{name: getattr(a, name)[:, : step + 1] for name in per_step})
    return replace(log, ego=ego, agents=agents)


@pytest.fixture(scope="module")
def val_world(
    tiny_world: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[RoadMap, SceneLog, Cache]:
    """The tiny world's road map, its simulated val scene and the val cache of its dataroot."""
    road_map, tables = build_map(TINY, 0)
    log = simulate_scenes(TINY, 0, road_map, tables, progress=False)[-1]
    out = tmp_path_factory.mktemp("live_record") / "val"
    convert(tiny_world, TINY.version, out, split="mini_val", progress=False)
    return road_map, log, open_cache(out)


@pytest.fixture(scope="module")
def builder(val_world: tuple[RoadMap, SceneLog, Cache]) -> LiveRecordBuilder:
    return LiveRecordBuilder(val_world[0], TINY)


def live_of(builder: LiveRecordBuilder, log: SceneLog, cached: SampleRecord) -> SampleRecord:
    step = cached.frame_index * log.keyframe_every
    return builder.record(
        log_until(log, step), step, cached.command, cached.sample_token, cached.prev_token
    )


def agent_index(log: SceneLog, instance_tokens: tuple[str, ...]) -> list[int]:
    """AgentLog indices of the exporter's instance tokens (`tok("instance", agent, run)`)."""
    namespace = f"ppad-world/{TINY.name}/{config_hash(TINY)}/0"
    index = {
        make_token(namespace, log.name, "instance", a, run): a
        for a in range(len(log.agents))
        for run in range(4)
    }
    return [index[t] for t in instance_tokens]


@pytest.mark.parametrize("keyframe", KEYFRAMES)
def test_live_record_equals_the_converted_record(
    val_world: tuple[RoadMap, SceneLog, Cache], builder: LiveRecordBuilder, keyframe: int
) -> None:
    _, log, cache = val_world
    cached = cache.record(keyframe)
    assert cached.scene_name == log.name and cached.frame_index == keyframe
    live = live_of(builder, log, cached)
    same = np.testing.assert_array_equal
    assert (live.timestamp_us, live.frame_index) == (cached.timestamp_us, cached.frame_index)
    assert (live.sample_token, live.prev_token, live.command) == (
        cached.sample_token, cached.prev_token, cached.command,
    )  # fmt: skip
    same(live.ego_to_global, cached.ego_to_global)
    same(live.lidar_to_ego, cached.lidar_to_ego)
    same(live.ego_past.xy, cached.ego_past.xy)
    same(live.ego_past.valid, cached.ego_past.valid)
    assert live.ego_past.dt_s == cached.ego_past.dt_s == 0.5
    same(live.ego_state.as_vector(), cached.ego_state.as_vector())
    assert live.ego_state.source == cached.ego_state.source == "can_bus"
    same(live.can_bus, cached.can_bus)
    assert [c.channel for c in live.cameras] == [c.channel for c in cached.cameras]
    for lc, cc in zip(live.cameras, cached.cameras, strict=True):
        same(lc.intrinsics, cc.intrinsics)
        same(lc.sensor_to_lidar, cc.sensor_to_lidar)
        assert (lc.width, lc.height, lc.timestamp_us) == (cc.width, cc.height, cc.timestamp_us)
        assert lc.image_path == "" and cc.image_path
    same(live.map_vectors.points_m, cached.map_vectors.points_m)
    same(live.map_vectors.label, cached.map_vectors.label)

    la, ca = live.agents, cached.agents
    live_ids = [int(t.removeprefix("agent-")) for t in la.instance_token]
    assert live_ids == agent_index(log, ca.instance_token)  # the same agents, in the same order
    assert len(la) > 20
    for name in ("center_m", "size_wlh_m", "yaw_rad", "label"):
        same(getattr(la, name), getattr(ca, name), err_msg=name)
    assert la.category == ca.category and la.attribute == ca.attribute
    assert np.isfinite(ca.velocity_mps).all()
    dv = np.linalg.norm(la.velocity_mps - ca.velocity_mps, axis=-1)
    assert dv.max() <= VELOCITY_TOL_MPS
    assert np.mean(dv <= VELOCITY_TOL_MOST_MPS) >= 0.9


def test_the_future_does_not_exist(
    val_world: tuple[RoadMap, SceneLog, Cache], builder: LiveRecordBuilder
) -> None:
    _, log, cache = val_world
    live = live_of(builder, log, cache.record(KEYFRAMES[0]))
    assert not live.fut_valid and live.next_token == ""
    assert not live.ego_future.valid.any()
    np.testing.assert_array_equal(live.ego_future.xy, 0.0)  # the current origin, held
    assert live.agent_futures.valid.shape == (len(live.agents), 6)
    assert not live.agent_futures.valid.any()
    held = np.broadcast_to(live.agents.center_m[:, None, :2], live.agent_futures.xy.shape)
    np.testing.assert_array_equal(live.agent_futures.xy, held)
    assert len(live.future_boxes.boxes) == 0
    assert (live.agents.num_lidar_pts == 0).all() and (live.agents.visibility == 0).all()


def test_reads_only_steps_up_to_the_current_one(
    val_world: tuple[RoadMap, SceneLog, Cache], builder: LiveRecordBuilder
) -> None:
    _, log, _ = val_world
    step = 20
    a = builder.record(log_until(log, step), step, Command.LEFT, "now", "before")
    b = builder.record(log, step, Command.LEFT, "now", "before")
    for f in fields(SampleRecord):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
    np.testing.assert_array_equal(a.agents.center_m, b.agents.center_m)
    np.testing.assert_array_equal(a.map_vectors.points_m, b.map_vectors.points_m)
    np.testing.assert_array_equal(a.ego_state.as_vector(), b.ego_state.as_vector())


def test_first_step_has_no_past(
    val_world: tuple[RoadMap, SceneLog, Cache], builder: LiveRecordBuilder
) -> None:
    _, log, cache = val_world
    live = builder.record(log_until(log, 0), 0, Command.STRAIGHT, "s0", "")
    assert not live.ego_past.valid.any()
    np.testing.assert_array_equal(live.ego_past.xy, 0.0)
    np.testing.assert_array_equal(live.can_bus, cache.record(0).can_bus)


def test_scene_without_can_bus_uses_the_pose_fallback(
    val_world: tuple[RoadMap, SceneLog, Cache], builder: LiveRecordBuilder
) -> None:
    _, log, _ = val_world
    step = 15
    with_can = builder.record(log, step, Command.STRAIGHT, "a", "")
    without = builder.record(replace(log, name="scene-0161"), step, Command.STRAIGHT, "a", "")
    assert without.ego_state.source == "poses"  # scene-0161 is in the devkit's CAN blacklist
    np.testing.assert_array_equal(without.can_bus[7:16], 0.0)
    np.testing.assert_array_equal(without.can_bus[:7], with_can.can_bus[:7])
    # backward difference of the last 0.5 s vs the CAN speed at the step
    assert abs(without.ego_state.can_speed_mps - with_can.ego_state.can_speed_mps) < 1.0


def straight_east_car_ahead_walker_far(location: str) -> SceneLog:
    """Ego east at 10 m/s for 1 s; a car starting 20 m ahead, east at 5 m/s (15 m ahead at
    the end); a walker ~70 m away (beyond the 60 m annotation radius); a car that has left the
    world (not present)."""
    t = np.arange(11) * 0.1
    one = np.ones(11)
    ego_xy = np.stack([100.0 + 10.0 * t, 50.0 * one], axis=-1)
    xy = np.stack(
        [
            np.stack([120.0 + 5.0 * t, 50.0 * one], -1),
            np.stack([100.0 * one, 120.0 * one], -1),
            np.stack([110.0 * one, 50.0 * one], -1),
        ]
    )
    present = np.ones((3, 11), dtype=bool)
    present[2] = False
    moving, walking = (
        ATTRIBUTE_NAMES.index("vehicle.moving"),
        ATTRIBUTE_NAMES.index("pedestrian.moving"),
    )
    zero = np.zeros(11)
    return SceneLog(
        name="scene-0001",
        description="straight_east_car_ahead_walker_far",
        location=location,
        t0_us=1_533_201_470_000_000,
        dt_s=0.1,
        keyframe_every=5,
        ego=EgoLog(ego_xy, zero, 10.0 * one, zero, zero, zero),
        agents=AgentLog(
            category=("vehicle.car", "human.pedestrian.adult", "vehicle.car"),
            size_wlh_m=np.array([[1.9, 4.6, 1.7], [0.7, 0.7, 1.8], [1.9, 4.6, 1.7]]),
            xy=xy,
            z_m=np.array([0.85, 0.9, 0.85]),
            yaw=np.zeros((3, 11)),
            speed_mps=np.stack([5.0 * one, 1.2 * one, zero]),
            present=present,
            attribute=np.array([[moving] * 11, [walking] * 11, [moving] * 11], dtype=np.int8),
        ),
    )


def test_straight_east_car_ahead_walker_far(builder: LiveRecordBuilder) -> None:
    log = straight_east_car_ahead_walker_far(builder.location)
    r = builder.record(log, 10, Command.STRAIGHT, "s10", "s5")
    # planning frame = LIDAR_TOP: x right, y forward; the LiDAR is 0.94 m ahead of the rear
    # axle, its mount yawed 0.12 deg off -90 deg and tilted < 1 deg (x errors of 2 mm per m)
    assert r.agents.instance_token == ("agent-0",) and r.agents.category == ("vehicle.car",)
    np.testing.assert_allclose(r.agents.center_m[0, :2], [0.0, 15.0 - 0.944], atol=0.05)
    np.testing.assert_allclose(r.agents.velocity_mps[0], [0.0, 5.0], atol=0.02)
    np.testing.assert_allclose(r.agents.yaw_rad[0], np.pi / 2, atol=0.01)  # along +y
    assert r.agents.attribute == ("vehicle.moving",)
    np.testing.assert_allclose(r.ego_past.xy, [[0.0, -10.0], [0.0, -5.0]], atol=0.03)
    assert r.ego_past.valid.all()
    s = r.ego_state
    np.testing.assert_allclose(s.velocity_mps, [0.0, 10.0], atol=0.03)
    np.testing.assert_allclose(s.accel_mps2, [0.0, 0.0], atol=1e-12)
    assert (s.can_speed_mps, s.yaw_rate_rps, s.curvature_per_m) == (10.0, 0.0, 0.0)
    np.testing.assert_array_equal(r.can_bus[:7], [110.0, 50.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(r.can_bus[7:10], [0.0, 0.0, 9.81])  # gravity, as the IMU
    np.testing.assert_array_equal(r.can_bus[10:13], 0.0)
    np.testing.assert_array_equal(r.can_bus[13:18], [10.0, 0.0, 0.0, 0.0, 0.0])
    assert r.timestamp_us == log.t0_us + 1_000_000 and r.frame_index == 2


def test_bad_calls_are_refused(
    val_world: tuple[RoadMap, SceneLog, Cache], builder: LiveRecordBuilder
) -> None:
    _, log, _ = val_world
    with pytest.raises(ValueError, match="step 50 is outside"):
        builder.record(log, 50, Command.STRAIGHT, "x", "")
    with pytest.raises(ValueError, match="location"):
        builder.record(replace(log, location="boston-elsewhere"), 5, Command.STRAIGHT, "x", "")
