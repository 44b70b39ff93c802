"""A scene's ego log -> the nuScenes CAN-bus expansion files `can_bus/<scene>_<message>.json`.

Messages (devkit can_bus/README.md; frames: global = map, ego = x forward, y left, z up):
- pose, 50 Hz: utime, pos [x, y, 0] global, orientation [w, x, y, z] (yaw about z),
  vel [speed, 0, 0] ego, accel [longitudinal, speed * yaw_rate, 9.81] ego (gravity included,
  as the real IMU-derived values), rotation_rate [0, 0, yaw_rate] ego [rad/s];
- steeranglefeedback, 100 Hz: utime, value = steering-wheel angle [rad], left positive
  (devkit issue #371: the README's "positive = right" is a typo);
- vehicle_monitor, 2 Hz: the README's fields; vehicle_speed [km/h], steering [deg],
  steering_speed [deg/s], yaw_rate [deg/s] follow the log, the pedal / signal / battery
  fields are simple stand-ins documented at their constants below;
- ms_imu, 100 Hz: utime, linear_accel (= pose accel), rotation_rate, q (= pose orientation);
- route: [[x, y], ...] the ego's own path, points >= ROUTE_SPACING_M apart.

Interpolation of the 10 Hz EgoLog: position by cubic Hermite between consecutive steps with
end tangents speed * (cos yaw, sin yaw); yaw (unwrapped), speed, acceleration, yaw rate and
steering linearly. Message times run from the first keyframe (step 0) to the last simulation
step on the message's own grid, plus every keyframe time, so each keyframe has a pose message
at exactly its timestamp, and there the pose equals the log (and `ego_pose`).
"""

import re
from pathlib import Path
from typing import Any

import numpy as np

from ppad_opt.atomic import atomic_write_json
from ppad_opt.geometry import yaw_to_quaternion
from ppad_opt.world.scene_log import SceneLog

__all__ = ["CAN_PERIODS_US", "can_bus_messages", "interpolate_ego", "write_can_bus"]

CAN_PERIODS_US: dict[str, int] = {
    "pose": 20_000,  # 50 Hz
    "steeranglefeedback": 10_000,  # 100 Hz
    "ms_imu": 10_000,  # 100 Hz
    "vehicle_monitor": 500_000,  # 2 Hz
}
GRAVITY_MPS2 = 9.81
ROUTE_SPACING_M = 1.0
WHEEL_RADIUS_M = 0.31  # Renault Zoe 195/55 R16 tyre
BRAKE_BAR_PER_MPS2 = 10.0  # brake pressure stand-in: 10 bar per m/s^2 of deceleration
BRAKE_MAX_BAR = 126
THROTTLE_FULL_MPS2 = 3.0  # throttle 1000 (full) at this acceleration, linear below
SIGNAL_STEER_RAD = np.pi / 2  # turn signal on while |steering-wheel angle| exceeds 90 deg
GEAR_DRIVE = 7
BATTERY_LEVEL = 80.0  # [%], constant
AVAILABLE_DISTANCE_KM = 120.0  # constant
_SCENE_NAME = re.compile(r"^scene-\d{4}$")


def _message_times(scene: SceneLog, period_us: int) -> np.ndarray:
    """(M,) int64 utimes: t0, t0 + period, ... <= last step, plus all keyframe times."""
    t_first, t_last = scene.timestamp_us(0), scene.timestamp_us(scene.num_steps - 1)
    grid = np.arange(t_first, t_last + 1, period_us, dtype=np.int64)
    keys = np.array([scene.timestamp_us(int(k)) for k in scene.keyframe_steps], dtype=np.int64)
    return np.union1d(grid, keys)


def interpolate_ego(scene: SceneLog, utimes: np.ndarray) -> dict[str, np.ndarray]:
    """The ego state at (M,) utimes [us] within the log's span.

    Returns xy (M, 2) [m], yaw (M,) [rad, unwrapped], speed (M,) [m/s], accel (M,) [m/s^2],
    yaw_rate (M,) [rad/s], steer (M,) [rad], steer_rate (M,) [rad/s].
    """
    ego = scene.ego
    steps = np.array([scene.timestamp_us(k) for k in range(scene.num_steps)], dtype=np.int64)
    yaw = np.unwrap(ego.yaw)
    if len(steps) == 1:
        one = np.ones(len(utimes))
        return {
            "xy": ego.xy[:1] * one[:, None],
            "yaw": yaw[0] * one,
            "speed": ego.speed_mps[0] * one,
            "accel": ego.accel_mps2[0] * one,
            "yaw_rate": ego.yaw_rate_rps[0] * one,
            "steer": ego.steer_rad[0] * one,
            "steer_rate": 0 * one,
        }
    steer_rate = np.gradient(ego.steer_rad, scene.dt_s)
    k = np.clip(np.searchsorted(steps, utimes, side="right") - 1, 0, len(steps) - 2)
    h = (steps[k + 1] - steps[k]) * 1e-6  # [s]
    u = ((utimes - steps[k]) * 1e-6 / h)[:, None]
    vel = ego.speed_mps[:, None] * np.stack([np.cos(ego.yaw), np.sin(ego.yaw)], axis=1)
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    xy = (
        h00 * ego.xy[k]
        + h10 * h[:, None] * vel[k]
        + h01 * ego.xy[k + 1]
        + h11 * h[:, None] * vel[k + 1]
    )

    def lerp(values: np.ndarray) -> np.ndarray:
        return values[k] + u[:, 0] * (values[k + 1] - values[k])

    return {
        "xy": xy,
        "yaw": lerp(yaw),
        "speed": lerp(ego.speed_mps),
        "accel": lerp(ego.accel_mps2),
        "yaw_rate": lerp(ego.yaw_rate_rps),
        "steer": lerp(ego.steer_rad),
        "steer_rate": lerp(steer_rate),
    }


def _pose_like(scene: SceneLog, name: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    utimes = _message_times(scene, CAN_PERIODS_US[name])
    return utimes, interpolate_ego(scene, utimes)


def _vec(*cols: Any) -> list[list[float]]:
    """Columns (M,) or scalars -> M rows of floats."""
    n = max(np.size(c) for c in cols)
    return np.stack([np.broadcast_to(np.asarray(c, float), (n,)) for c in cols], 1).tolist()


def can_bus_messages(scene: SceneLog) -> dict[str, list[Any]]:
    """All CAN-bus messages of a scene: message name -> list of messages (see module doc)."""
    out: dict[str, list[Any]] = {}
    for name in ("pose", "ms_imu"):
        utimes, s = _pose_like(scene, name)
        q = yaw_to_quaternion(s["yaw"]).tolist()
        accel = _vec(s["accel"], s["speed"] * s["yaw_rate"], GRAVITY_MPS2)
        rate = _vec(0.0, 0.0, s["yaw_rate"])
        if name == "pose":
            pos, vel = _vec(s["xy"][:, 0], s["xy"][:, 1], 0.0), _vec(s["speed"], 0.0, 0.0)
            out[name] = [
                {"utime": t, "pos": p, "orientation": o, "vel": v, "accel": a, "rotation_rate": r}
                for t, p, o, v, a, r in zip(utimes.tolist(), pos, q, vel, accel, rate, strict=True)
            ]
        else:
            out[name] = [
                {"utime": t, "linear_accel": a, "rotation_rate": r, "q": o}
                for t, a, r, o in zip(utimes.tolist(), accel, rate, q, strict=True)
            ]
    utimes, s = _pose_like(scene, "steeranglefeedback")
    out["steeranglefeedback"] = [
        {"utime": t, "value": v} for t, v in zip(utimes.tolist(), s["steer"].tolist(), strict=True)
    ]
    out["vehicle_monitor"] = _vehicle_monitor(*_pose_like(scene, "vehicle_monitor"))
    out["route"] = _route(scene.ego.xy)
    return out


def _vehicle_monitor(utimes: np.ndarray, s: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    rpm = s["speed"] / (2 * np.pi * WHEEL_RADIUS_M) * 60.0
    steer_deg = np.rad2deg(s["steer"])
    brake = np.clip(np.round(-s["accel"] * BRAKE_BAR_PER_MPS2), 0, BRAKE_MAX_BAR)
    throttle = np.round(1000 * np.clip(s["accel"] / THROTTLE_FULL_MPS2, 0.0, 1.0))
    msgs = []
    for i, t in enumerate(utimes.tolist()):
        msgs.append(
            {
                "utime": t,
                "available_distance": AVAILABLE_DISTANCE_KM,
                "battery_level": BATTERY_LEVEL,
                "brake": int(brake[i]),
                "brake_switch": 2 if brake[i] > 0 else 1,
                "gear_position": GEAR_DRIVE,
                "left_signal": int(s["steer"][i] > SIGNAL_STEER_RAD),
                "rear_left_rpm": float(rpm[i]),
                "rear_right_rpm": float(rpm[i]),
                "right_signal": int(s["steer"][i] < -SIGNAL_STEER_RAD),
                "steering": round(float(steer_deg[i]), 1),
                "steering_speed": round(float(np.rad2deg(s["steer_rate"][i])), 1),
                "throttle": int(throttle[i]),
                "vehicle_speed": round(float(s["speed"][i] * 3.6), 2),
                "yaw_rate": round(float(np.rad2deg(s["yaw_rate"][i])), 1),
            }
        )
    return msgs


def _route(xy: np.ndarray) -> list[list[float]]:
    """The path's points, keeping one every >= ROUTE_SPACING_M (and the last)."""
    keep = [0]
    for i in range(1, len(xy)):
        if np.linalg.norm(xy[i] - xy[keep[-1]]) >= ROUTE_SPACING_M:
            keep.append(i)
    if keep[-1] != len(xy) - 1 and len(xy) > 1:
        keep.append(len(xy) - 1)
    return np.asarray(xy, dtype=float)[keep].tolist()


def write_can_bus(dataroot: Path, scene: SceneLog) -> list[Path]:
    """Write <dataroot>/can_bus/<scene.name>_<message>.json for every message (atomically)."""
    if not _SCENE_NAME.match(scene.name):
        raise ValueError(f"CAN bus needs a scene name like 'scene-0123', got {scene.name!r}")
    return [
        atomic_write_json(dataroot / "can_bus" / f"{scene.name}_{name}.json", msgs)
        for name, msgs in can_bus_messages(scene).items()
    ]
