"""Ego ground truth and ego status of one keyframe, in its planning frame.

Planning frame = LiDAR_TOP of the current keyframe (x right, y forward, z up, metres). The ego
"position" is the LiDAR origin, as in VAD (`get_global_sensor_pose` = global_from_ego ·
ego_from_lidar). Nothing here looks past the keyframe for the *status*: CAN messages are taken
at or before its timestamp, pose differences only backwards (VAD's converter falls back to the
next frame on a scene's first sample and to the GT future for v0; we do neither).
Positions are the x, y of the full 3-D LiDAR frame (as VAD's); CAN velocity/acceleration are
rotated about z only (`planar_rotation_from_ego`), which keeps the IMU's gravity out of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.data.stable_atan2 import atan2
from ppad_opt.geometry import transform_points, wrap_angle
from ppad_opt.types import Command, EgoState, Trajectory

__all__ = [
    "CanTrack",
    "can_bus_vector",
    "command_from_future",
    "ego_future",
    "ego_past",
    "ego_state_from_can",
    "ego_state_from_poses",
    "lidar_poses_2d",
    "planar_rotation_from_ego",
]


@dataclass(frozen=True)
class CanTrack:
    """The CAN messages of one scene as time-sorted arrays.

    pose_utime: (M,) [µs]; vel_mps, accel_mps2, rotation_rate_rps: (M, 3) in the ego frame
    (x forward, y left, z up) of the CAN `pose` message; steer_utime: (K,) [µs];
    steer_rad: (K,) steering-wheel angle, left positive (`steeranglefeedback`).
    """

    pose_utime: np.ndarray
    vel_mps: np.ndarray
    accel_mps2: np.ndarray
    rotation_rate_rps: np.ndarray
    steer_utime: np.ndarray
    steer_rad: np.ndarray

    @staticmethod
    def from_messages(pose: Sequence[dict[str, Any]], steer: Sequence[dict[str, Any]]) -> CanTrack:
        """Build from the devkit's `get_messages(scene, 'pose' | 'steeranglefeedback')` lists."""
        p = sorted(pose, key=lambda m: m["utime"])
        s = sorted(steer, key=lambda m: m["utime"])

        def vec(key: str) -> np.ndarray:
            return np.array([m[key] for m in p], dtype=np.float64).reshape(len(p), 3)

        return CanTrack(
            pose_utime=np.array([m["utime"] for m in p], dtype=np.int64),
            vel_mps=vec("vel"),
            accel_mps2=vec("accel"),
            rotation_rate_rps=vec("rotation_rate"),
            steer_utime=np.array([m["utime"] for m in s], dtype=np.int64),
            steer_rad=np.array([m["value"] for m in s], dtype=np.float64),
        )

    def pose_index(self, t_us: int) -> int | None:
        """Index of the latest `pose` message with utime <= t_us, None if there is none."""
        i = int(np.searchsorted(self.pose_utime, t_us, side="right")) - 1
        return i if i >= 0 else None

    def steer_at(self, t_us: int) -> float | None:
        """Latest steering-wheel angle [rad] with utime <= t_us, None if there is none."""
        i = int(np.searchsorted(self.steer_utime, t_us, side="right")) - 1
        return float(self.steer_rad[i]) if i >= 0 else None


def lidar_poses_2d(lidar_from_global: np.ndarray, global_from_lidar: np.ndarray) -> np.ndarray:
    """(K, 3) x, y [m], yaw [rad] of K LiDAR poses (K, 4, 4) in the frame `lidar_from_global`."""
    T = lidar_from_global @ global_from_lidar
    return np.stack([T[:, 0, 3], T[:, 1, 3], atan2(T[:, 1, 0], T[:, 0, 0])], axis=-1)


def ego_future(
    lidar_from_global: np.ndarray, future_global_from_lidar: np.ndarray, steps: int, dt_s: float
) -> Trajectory:
    """Absolute future LiDAR-origin positions of the next `steps` keyframes.

    lidar_from_global: (4, 4) of the current keyframe; future_global_from_lidar: (K, 4, 4),
    K <= steps, of the keyframes t+1..t+K that exist. Missing steps (the scene ends) repeat
    the last valid position (the current origin (0, 0) if none) with valid False.
    """
    k = min(len(future_global_from_lidar), steps)
    xy = np.zeros((steps, 2))
    if k:
        origins = future_global_from_lidar[:k, :3, 3]
        xy[:k] = transform_points(lidar_from_global, origins)[:, :2]
        xy[k:] = xy[k - 1]
    valid = np.arange(steps) < k
    return Trajectory(xy=xy, valid=valid, dt_s=dt_s)


def ego_past(
    lidar_from_global: np.ndarray, past_global_from_lidar: np.ndarray, steps: int, dt_s: float
) -> Trajectory:
    """Past LiDAR-origin positions of the `steps` previous keyframes, oldest first.

    past_global_from_lidar: (K, 4, 4), K <= steps, the K most recent previous keyframes,
    oldest first. Missing (older than the scene start) steps repeat the oldest existing
    position (the current origin if none) with valid False.
    """
    k = min(len(past_global_from_lidar), steps)
    xy = np.zeros((steps, 2))
    if k:
        origins = past_global_from_lidar[len(past_global_from_lidar) - k :, :3, 3]
        xy[steps - k :] = transform_points(lidar_from_global, origins)[:, :2]
        xy[: steps - k] = xy[steps - k]
    valid = np.arange(steps) >= steps - k
    return Trajectory(xy=xy, valid=valid, dt_s=dt_s)


def command_from_future(future: Trajectory, threshold_m: float) -> Command:
    """VAD's rule on the last valid waypoint's x [m]: >= +t RIGHT, <= -t LEFT, else STRAIGHT.

    Without any valid waypoint the command is STRAIGHT.
    """
    idx = np.flatnonzero(future.valid)
    if idx.size == 0:
        return Command.STRAIGHT
    x = float(future.xy[idx[-1], 0])
    if x >= threshold_m:
        return Command.RIGHT
    if x <= -threshold_m:
        return Command.LEFT
    return Command.STRAIGHT


def planar_rotation_from_ego(lidar_to_ego: np.ndarray) -> np.ndarray:
    """(2, 2) rotation of ego-frame xy vectors into the planning frame's ground-plane axes.

    Only the LiDAR's yaw in the ego frame is used (the planning frame projected on the ground,
    as for the map patch): the small roll/pitch of a real LiDAR mount would otherwise tilt the
    IMU's gravity (CAN accel z ~ 9.81 m/s^2) into the planar acceleration.
    """
    yaw = math.atan2(lidar_to_ego[1, 0], lidar_to_ego[0, 0])  # LiDAR x axis in the ego frame
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s], [-s, c]])  # R(-yaw)


def ego_state_from_can(
    can: CanTrack, t_us: int, lidar_to_ego: np.ndarray, cfg: ConvertConfig
) -> EgoState | None:
    """Ego status from the latest CAN `pose` (and `steeranglefeedback`) message <= t_us.

    Velocity and acceleration are rotated from the ego frame into the planning frame about z
    (`planar_rotation_from_ego` of `lidar_to_ego` (4, 4)); yaw rate = rotation_rate z;
    CAN speed = ego-frame vel x (longitudinal); curvature = tan(steer / steering_ratio) /
    wheelbase [1/m], 0 without a steering message. None when no pose message precedes t_us.
    """
    i = can.pose_index(t_us)
    if i is None:
        return None
    R = planar_rotation_from_ego(lidar_to_ego)
    steer = can.steer_at(t_us)
    curvature = 0.0 if steer is None else math.tan(steer / cfg.steering_ratio) / cfg.wheelbase_m
    return EgoState(
        velocity_mps=R @ can.vel_mps[i, :2],
        accel_mps2=R @ can.accel_mps2[i, :2],
        yaw_rate_rps=float(can.rotation_rate_rps[i, 2]),
        length_m=cfg.ego_length_m,
        width_m=cfg.ego_width_m,
        can_speed_mps=float(can.vel_mps[i, 0]),
        curvature_per_m=curvature,
        source="can_bus",
    )


def ego_state_from_poses(poses: np.ndarray, times_s: np.ndarray, cfg: ConvertConfig) -> EgoState:
    """Ego status by backward differences of the current and previous LiDAR poses.

    poses: (K+1, 3) x, y [m], yaw [rad] of the LiDAR at keyframes t-K..t in the current
    planning frame, oldest first (the last row is (0, 0, 0)); times_s: (K+1,) [s].
    K = 0 (a scene's first frame): everything is 0. K = 1: velocity and yaw rate from the last
    interval, acceleration 0. K >= 2: acceleration = change of the last two interval
    velocities over the time between their midpoints. Velocity is that of the LiDAR origin;
    CAN speed = its forward (y) component; curvature = yaw rate / CAN speed when
    |CAN speed| >= cfg.min_speed_for_curvature_mps, else 0.
    """
    zero2 = np.zeros(2)
    vel, acc, yaw_rate = zero2, zero2, 0.0
    if len(poses) >= 2:
        dt = float(times_s[-1] - times_s[-2])
        vel = (poses[-1, :2] - poses[-2, :2]) / dt
        yaw_rate = float(wrap_angle(np.asarray(poses[-1, 2] - poses[-2, 2]))) / dt
        if len(poses) >= 3:
            dt_prev = float(times_s[-2] - times_s[-3])
            vel_prev = (poses[-2, :2] - poses[-3, :2]) / dt_prev
            acc = (vel - vel_prev) / (0.5 * (float(times_s[-1]) - float(times_s[-3])))
    speed = float(vel[1])
    curvature = yaw_rate / speed if abs(speed) >= cfg.min_speed_for_curvature_mps else 0.0
    return EgoState(
        velocity_mps=np.asarray(vel, dtype=np.float64),
        accel_mps2=np.asarray(acc, dtype=np.float64),
        yaw_rate_rps=yaw_rate,
        length_m=cfg.ego_length_m,
        width_m=cfg.ego_width_m,
        can_speed_mps=speed,
        curvature_per_m=curvature,
        source="poses",
    )


def can_bus_vector(
    ego_translation: Sequence[float],
    ego_rotation_wxyz: Sequence[float],
    can: CanTrack | None,
    pose_index: int | None,
) -> np.ndarray:
    """(18,) BEVFormer/VAD `can_bus` vector of a keyframe.

    [0:3] translation [m] and [3:7] rotation (w, x, y, z) of the LIDAR_TOP keyframe's
    ego_pose (global); [7:10] accel [m/s^2], [10:13] rotation_rate [rad/s], [13:16] vel [m/s]
    of the CAN `pose` message `pose_index` (ego frame; zeros without one); [16] ego yaw [rad]
    in [0, 2 pi) and [17] the same in degrees [0, 360) (VAD `get_data_info` convention).
    """
    out = np.zeros(18, dtype=np.float64)
    out[0:3] = ego_translation
    out[3:7] = ego_rotation_wxyz
    if can is not None and pose_index is not None:
        out[7:10] = can.accel_mps2[pose_index]
        out[10:13] = can.rotation_rate_rps[pose_index]
        out[13:16] = can.vel_mps[pose_index]
    # `geometry.quaternion_to_yaw`'s formula through libm: np.arctan2 differs by CPU (stable_atan2).
    w, x, y, z = (float(v) for v in ego_rotation_wxyz)
    yaw_deg = math.degrees(math.atan2(2.0 * (x * y + w * z), w * w + x * x - y * y - z * z))
    yaw_deg = yaw_deg + 360.0 if yaw_deg < 0 else yaw_deg
    out[16] = math.radians(yaw_deg)
    out[17] = yaw_deg
    return out
