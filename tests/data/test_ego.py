"""Pure-function tests of ppad_opt.data.ego: futures, command rule, ego status without leaks."""

from __future__ import annotations

import numpy as np
import pytest

from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.data.ego import (
    CanTrack,
    can_bus_vector,
    command_from_future,
    ego_future,
    ego_past,
    ego_state_from_can,
    ego_state_from_poses,
)
from ppad_opt.geometry import rigid_transform, yaw_to_quaternion
from ppad_opt.types import Command, Trajectory

CFG = ConvertConfig()
LIDAR_TO_EGO = np.asarray(  # planning x = ego right, y = ego forward
    rigid_transform(yaw_to_quaternion(np.float64(-np.pi / 2)), np.zeros(3))
)


def straight(x_last: float, valid_last: bool = True) -> Trajectory:
    xy = np.stack([np.linspace(0.0, x_last, 6), np.arange(1, 7) * 2.5], axis=-1)
    valid = np.ones(6, dtype=bool)
    valid[-1] = valid_last
    return Trajectory(xy=xy, valid=valid)


@pytest.mark.parametrize(
    ("x_last", "command"),
    [
        (2.0, Command.RIGHT),
        (1.999, Command.STRAIGHT),
        (0.0, Command.STRAIGHT),
        (-1.999, Command.STRAIGHT),
        (-2.0, Command.LEFT),
        (7.0, Command.RIGHT),
    ],
)
def test_command_thresholds_on_last_waypoint(x_last: float, command: Command) -> None:
    assert command_from_future(straight(x_last), 2.0) is command


def test_command_uses_the_last_valid_waypoint() -> None:
    traj = straight(5.0, valid_last=False)  # step 5 (x = 4.0) is the last valid one
    assert command_from_future(traj, 2.0) is Command.RIGHT
    nothing = Trajectory(xy=np.zeros((6, 2)), valid=np.zeros(6, dtype=bool))
    assert command_from_future(nothing, 2.0) is Command.STRAIGHT


def poses_along_y(ys: np.ndarray) -> np.ndarray:
    """(K, 4, 4) global_from_lidar of a LiDAR moving along global +y, yaw 0."""
    return np.stack([rigid_transform(np.array([1.0, 0, 0, 0]), np.array([0, y, 0])) for y in ys])


def test_future_is_absolute_with_mask_and_repeats_the_last_valid_position() -> None:
    current = poses_along_y(np.array([10.0]))[0]
    fut = ego_future(np.linalg.inv(current), poses_along_y(10.0 + np.array([2.0, 4.0])), 6, 0.5)
    np.testing.assert_allclose(fut.xy, [[0, 2], [0, 4], [0, 4], [0, 4], [0, 4], [0, 4]])
    np.testing.assert_array_equal(fut.valid, [True, True, False, False, False, False])
    none = ego_future(np.linalg.inv(current), np.zeros((0, 4, 4)), 6, 0.5)
    np.testing.assert_array_equal(none.xy, np.zeros((6, 2)))
    assert not none.valid.any()


def test_past_is_oldest_first_and_pads_with_the_oldest_existing_position() -> None:
    current = poses_along_y(np.array([10.0]))[0]
    past = ego_past(np.linalg.inv(current), poses_along_y(np.array([8.0])), 2, 0.5)
    np.testing.assert_allclose(past.xy, [[0, -2], [0, -2]])
    np.testing.assert_array_equal(past.valid, [False, True])
    full = ego_past(np.linalg.inv(current), poses_along_y(np.array([6.0, 8.0])), 2, 0.5)
    np.testing.assert_allclose(full.xy, [[0, -4], [0, -2]])
    assert full.valid.all()


def can_track(t_us: np.ndarray, speed: np.ndarray, steer: np.ndarray) -> CanTrack:
    pose = [
        {"utime": int(t), "vel": [float(v), 0.0, 0.0], "accel": [0.5, 0.1, 9.8],
         "rotation_rate": [0.0, 0.0, 0.2], "pos": [0, 0, 0], "orientation": [1, 0, 0, 0]}
        for t, v in zip(t_us, speed, strict=True)
    ]  # fmt: skip
    steer_msgs = [{"utime": int(t), "value": float(s)} for t, s in zip(t_us, steer, strict=True)]
    return CanTrack.from_messages(pose, steer_msgs)


def test_can_status_uses_the_latest_message_at_or_before_the_keyframe() -> None:
    t = np.arange(0, 2_000_000, 20_000)
    speed = 3.0 + t * 1e-6
    track = can_track(t, speed, np.full(t.shape, 1.5))
    key = 1_000_000
    state = ego_state_from_can(track, key + 10_000, LIDAR_TO_EGO, CFG)  # between messages
    assert state is not None and state.source == "can_bus"
    assert state.can_speed_mps == pytest.approx(4.0)  # the message at exactly t = 1 s
    np.testing.assert_allclose(state.velocity_mps, [0.0, 4.0], atol=1e-12)  # ego x -> planning y
    np.testing.assert_allclose(state.accel_mps2, [-0.1, 0.5], atol=1e-12)  # ego y (left) -> -x
    assert state.yaw_rate_rps == pytest.approx(0.2)
    assert state.curvature_per_m == pytest.approx(np.tan(1.5 / 15.0) / 2.588)
    assert ego_state_from_can(track, -1, LIDAR_TO_EGO, CFG) is None


def test_can_status_ignores_future_messages() -> None:
    t = np.arange(0, 2_000_000, 20_000)
    key = 1_000_000
    base = can_track(t, 3.0 + t * 1e-6, np.zeros(t.shape))
    changed_speed = np.where(t > key, 99.0, 3.0 + t * 1e-6)
    changed = can_track(t, changed_speed, np.where(t > key, 5.0, 0.0))
    a = ego_state_from_can(base, key, LIDAR_TO_EGO, CFG)
    b = ego_state_from_can(changed, key, LIDAR_TO_EGO, CFG)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.as_vector(), b.as_vector())
    np.testing.assert_array_equal(
        can_bus_vector([1, 2, 3], [1, 0, 0, 0], base, base.pose_index(key)),
        can_bus_vector([1, 2, 3], [1, 0, 0, 0], changed, changed.pose_index(key)),
    )


def test_can_status_keeps_gravity_out_of_a_tilted_lidar_frame() -> None:
    """n015's LIDAR_TOP is pitched ~1.4 deg: accel (0, 0, 9.81) must stay planar-zero."""
    q = (0.7077955119163518, -0.006492242056004365, 0.010646214713995808, -0.7063073142877817)
    lidar_to_ego = np.asarray(rigid_transform(np.array(q), np.array([0.94, 0.0, 1.84])))
    t = np.array([0, 20_000])
    pose = [
        {"utime": int(u), "vel": [5.0, 0.0, 0.0], "accel": [0.0, 0.0, 9.81],
         "rotation_rate": [0.0, 0.0, 0.1]}
        for u in t
    ]  # fmt: skip
    track = CanTrack.from_messages(pose, [{"utime": 0, "value": 0.0}])
    state = ego_state_from_can(track, 20_000, lidar_to_ego, CFG)
    assert state is not None
    np.testing.assert_allclose(state.accel_mps2, [0.0, 0.0], atol=1e-12)
    yaw = np.arctan2(lidar_to_ego[1, 0], lidar_to_ego[0, 0])  # ~ -89.9 deg
    np.testing.assert_allclose(state.velocity_mps, 5.0 * np.array([np.cos(yaw), -np.sin(yaw)]))
    assert state.yaw_rate_rps == pytest.approx(0.1)


def test_pose_status_on_a_scene_first_frame_is_zero() -> None:
    state = ego_state_from_poses(np.zeros((1, 3)), np.array([0.0]), CFG)
    assert state.source == "poses"
    np.testing.assert_array_equal(state.velocity_mps, [0.0, 0.0])
    np.testing.assert_array_equal(state.accel_mps2, [0.0, 0.0])
    assert (state.yaw_rate_rps, state.can_speed_mps, state.curvature_per_m) == (0.0, 0.0, 0.0)
    assert (state.length_m, state.width_m) == (CFG.ego_length_m, CFG.ego_width_m)


def test_pose_status_is_a_backward_difference() -> None:
    # 4 m then 5 m forward per 0.5 s, turning left 0.1 rad in the last interval
    poses = np.array([[0.0, -9.0, 0.0], [0.0, -5.0, -0.1], [0.0, 0.0, 0.0]])
    state = ego_state_from_poses(poses, np.array([0.0, 0.5, 1.0]), CFG)
    np.testing.assert_allclose(state.velocity_mps, [0.0, 10.0])
    np.testing.assert_allclose(state.accel_mps2, [0.0, 4.0])  # (10 - 8) / 0.5
    assert state.yaw_rate_rps == pytest.approx(0.2)
    assert state.can_speed_mps == pytest.approx(10.0)
    assert state.curvature_per_m == pytest.approx(0.02)
    one = ego_state_from_poses(poses[1:], np.array([0.5, 1.0]), CFG)
    np.testing.assert_allclose(one.velocity_mps, [0.0, 10.0])
    np.testing.assert_array_equal(one.accel_mps2, [0.0, 0.0])


def test_can_bus_vector_layout() -> None:
    t = np.array([0, 20_000])
    track = can_track(t, np.array([3.0, 4.0]), np.zeros(2))
    q = np.asarray(yaw_to_quaternion(np.float64(-np.pi / 2)))  # yaw -90 deg -> 270 deg
    v = can_bus_vector([1.0, 2.0, 3.0], q, track, 1)
    np.testing.assert_allclose(v[0:3], [1, 2, 3])
    np.testing.assert_allclose(v[3:7], q)
    np.testing.assert_allclose(v[7:10], [0.5, 0.1, 9.8])
    np.testing.assert_allclose(v[10:13], [0.0, 0.0, 0.2])
    np.testing.assert_allclose(v[13:16], [4.0, 0.0, 0.0])
    assert v[16] == pytest.approx(1.5 * np.pi) and v[17] == pytest.approx(270.0)
    without = can_bus_vector([1.0, 2.0, 3.0], q, None, None)
    np.testing.assert_array_equal(without[7:16], np.zeros(9))
