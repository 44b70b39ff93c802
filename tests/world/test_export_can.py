"""CAN-bus files as NuScenesCanBus reads them: rates, keyframe alignment, interpolation."""

from pathlib import Path

import numpy as np
import pytest
from nuscenes.can_bus.can_bus_api import NuScenesCanBus

from ppad_opt.geometry import quaternion_to_yaw
from ppad_opt.world.export_can import interpolate_ego, write_can_bus
from ppad_opt.world.scene_log import AgentLog, EgoLog, SceneLog
from tests.fixtures.named_scenes import EGO_SPEED_MPS, T0_US, ego_constant_speed_with_lead_car

SCENE = ego_constant_speed_with_lead_car("scene-0061")


@pytest.fixture(scope="module")
def can(tmp_path_factory: pytest.TempPathFactory) -> NuScenesCanBus:
    root = tmp_path_factory.mktemp("can")
    paths = write_can_bus(root, SCENE)
    assert sorted(p.name for p in paths) == [
        f"scene-0061_{m}.json"
        for m in ("ms_imu", "pose", "route", "steeranglefeedback", "vehicle_monitor")
    ]
    return NuScenesCanBus(dataroot=str(root))


def _utimes(msgs: list[dict]) -> np.ndarray:
    return np.array([m["utime"] for m in msgs])


def test_pose_is_50hz_from_first_keyframe_to_last_step(can: NuScenesCanBus) -> None:
    pose = can.get_messages("scene-0061", "pose")
    t = _utimes(pose)
    assert t[0] == SCENE.timestamp_us(0) and t[-1] == SCENE.timestamp_us(SCENE.num_steps - 1)
    assert set(np.diff(t)) == {20_000}
    assert {SCENE.timestamp_us(int(k)) for k in SCENE.keyframe_steps} <= set(t.tolist())
    assert np.allclose([m["vel"] for m in pose], [EGO_SPEED_MPS, 0.0, 0.0])
    assert np.allclose([m["accel"] for m in pose], [0.0, 0.0, 9.81])
    assert np.allclose([m["rotation_rate"] for m in pose], 0.0)


def test_keyframe_pose_equals_the_log(can: NuScenesCanBus) -> None:
    pose = {m["utime"]: m for m in can.get_messages("scene-0061", "pose")}
    for k in SCENE.keyframe_steps:
        msg = pose[SCENE.timestamp_us(int(k))]
        assert msg["pos"] == [*SCENE.ego.xy[k].tolist(), 0.0]
        assert quaternion_to_yaw(np.array(msg["orientation"])) == pytest.approx(SCENE.ego.yaw[k])


def test_other_messages(can: NuScenesCanBus) -> None:
    steer = can.get_messages("scene-0061", "steeranglefeedback")
    assert set(np.diff(_utimes(steer))) == {10_000} and {m["value"] for m in steer} == {0.0}
    imu = can.get_messages("scene-0061", "ms_imu")
    assert set(np.diff(_utimes(imu))) == {10_000} and set(imu[0]) == {
        "utime",
        "linear_accel",
        "rotation_rate",
        "q",
    }
    monitor = can.get_messages("scene-0061", "vehicle_monitor")
    assert set(np.diff(_utimes(monitor))) == {500_000}
    assert {m["vehicle_speed"] for m in monitor} == {18.0}
    for key in ("steering", "yaw_rate", "brake", "throttle", "gear_position", "left_signal"):
        assert key in monitor[0]
    route, poses = can.get_pose_and_route("scene-0061", print_warnings=False)
    assert route.shape[1] == 2 and np.min(np.linalg.norm(route - poses[-1], axis=1)) < 1.0


def test_hermite_interpolation_follows_a_circle() -> None:
    """Ego on a circle of radius 20 m at 8 m/s: 50 Hz positions stay on it within 2 mm."""
    radius, v, dt, steps = 20.0, 8.0, 0.1, 31
    omega = v / radius
    phi = omega * dt * np.arange(steps)
    xy = radius * np.stack([np.sin(phi), 1.0 - np.cos(phi)], axis=1)
    const = np.ones(steps)
    ego = EgoLog(xy, phi, v * const, 0 * const, omega * const, 0.3 * const)
    empty = AgentLog((), np.zeros((0, 3)), np.zeros((0, steps, 2)), np.zeros(0),
                     np.zeros((0, steps)), np.zeros((0, steps)), np.zeros((0, steps), bool),
                     np.zeros((0, steps), np.int8))  # fmt: skip
    scene = SceneLog("scene-0001", "circle", "boston-seaport", T0_US, dt, 5, ego, empty)
    utimes = T0_US + np.arange(0, 3_000_001, 20_000)
    s = interpolate_ego(scene, utimes)
    r = np.linalg.norm(s["xy"] - [0.0, radius], axis=1)
    assert np.abs(r - radius).max() < 2e-3
    assert np.allclose(s["yaw"], omega * (utimes - T0_US) * 1e-6)
    assert np.allclose(s["speed"], v) and np.allclose(s["steer"], 0.3)


def test_bad_scene_name_is_refused(tmp_path: Path) -> None:
    bad = SceneLog(**{**SCENE.__dict__, "name": "scene-61"})
    with pytest.raises(ValueError, match="scene-0123"):
        write_can_bus(tmp_path, bad)
