"""Minimal hand-built SampleRecords for the metric tests, and named scenes.

Planning frame: x right, y forward [m]; the ego LiDAR is at the origin heading +y. Agents are
given by their current box and a future (T = 6 steps at 0.5 s); their future keyframe boxes
(`future_boxes`) are derived from those futures unless a scene passes its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ppad_opt.types import (
    AgentBoxes,
    AgentFutures,
    Command,
    DetectionClass,
    EgoState,
    FutureBoxes,
    MapClass,
    MapVectors,
    SampleRecord,
    Trajectory,
)

T = 6
DT = 0.5
CAR_LENGTH, CAR_WIDTH = 4.5, 1.9  # [m] the stopped car of `stopped_car_10m_ahead`


@dataclass
class Agent:
    """One agent: current centre xy (2,), yaw (rad, CCW from +x), size, class; future xy
    (T, 2) / yaw (T,) / valid (T,) default to standing still."""

    xy: tuple[float, float]
    length: float = CAR_LENGTH
    width: float = CAR_WIDTH
    yaw: float = np.pi / 2
    category: str = "vehicle.car"
    label: DetectionClass = DetectionClass.CAR
    num_lidar_pts: int = 50
    future_xy: np.ndarray | None = None
    future_yaw: np.ndarray | None = None
    future_valid: np.ndarray | None = None
    extra: dict[str, str] = field(default_factory=dict)

    def futures(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xy = (
            np.tile(np.asarray(self.xy, float), (T, 1))
            if self.future_xy is None
            else self.future_xy
        )
        yaw = np.full(T, self.yaw) if self.future_yaw is None else self.future_yaw
        valid = np.ones(T, bool) if self.future_valid is None else self.future_valid
        return np.asarray(xy, float), np.asarray(yaw, float), np.asarray(valid, bool)


def _boxes(
    xy: np.ndarray, yaw: np.ndarray, agents: Sequence[Agent], idx: Sequence[int]
) -> AgentBoxes:
    n = len(idx)
    if n == 0:
        return AgentBoxes.empty()
    return AgentBoxes(
        center_m=np.column_stack([xy, np.full(n, 0.8)]),
        size_wlh_m=np.array([[agents[i].width, agents[i].length, 1.6] for i in idx]),
        yaw_rad=np.asarray(yaw, float),
        velocity_mps=np.zeros((n, 2)),
        label=np.array([int(agents[i].label) for i in idx], dtype=np.int64),
        category=tuple(agents[i].category for i in idx),
        instance_token=tuple(f"inst{i}" for i in idx),
        attribute=tuple("" for _ in idx),
        num_lidar_pts=np.array([agents[i].num_lidar_pts for i in idx], dtype=np.int64),
        visibility=np.full(n, 4, dtype=np.int64),
    )


def make_record(
    token: str = "sample0",
    ego_future_xy: np.ndarray | None = None,
    ego_future_valid: np.ndarray | None = None,
    agents: Sequence[Agent] = (),
    boundaries: Sequence[np.ndarray] = (),
    velocity_mps: tuple[float, float] = (0.0, 5.0),
    command: Command = Command.STRAIGHT,
) -> SampleRecord:
    """A minimal valid SampleRecord. Default ego future: straight ahead at 5 m/s, all valid;
    `fut_valid` = all future steps valid. boundaries: polylines (P, 2) [m] (MapClass.BOUNDARY)."""
    steps = np.arange(1, T + 1) * DT
    gt = np.column_stack([np.zeros(T), 5.0 * steps]) if ego_future_xy is None else ego_future_xy
    valid = np.ones(T, bool) if ego_future_valid is None else np.asarray(ego_future_valid, bool)
    n = len(agents)
    fut = [a.futures() for a in agents]
    cur = _boxes(
        np.array([a.xy for a in agents], float).reshape(n, 2),
        np.array([a.yaw for a in agents], float),
        agents,
        range(n),
    )
    futures = AgentFutures(
        xy=np.stack([f[0] for f in fut]) if n else np.zeros((0, T, 2)),
        yaw_rad=np.stack([f[1] for f in fut]) if n else np.zeros((0, T)),
        valid=np.stack([f[2] for f in fut]) if n else np.zeros((0, T), bool),
    )
    agent_idx, step_idx = np.nonzero(futures.valid)
    fboxes = FutureBoxes(
        boxes=_boxes(
            futures.xy[agent_idx, step_idx],
            futures.yaw_rad[agent_idx, step_idx],
            agents,
            list(agent_idx),
        ),
        step=(step_idx + 1).astype(np.int64),
    )
    points = (
        np.stack([np.asarray(b, float) for b in boundaries]) if boundaries else np.zeros((0, 2, 2))
    )
    eye = np.eye(4)
    return SampleRecord(
        sample_token=token,
        scene_token="scene0",
        scene_name="scene-0000",
        location="boston-seaport",
        timestamp_us=0,
        frame_index=0,
        prev_token="",
        next_token="",
        lidar_to_ego=eye,
        ego_to_global=eye,
        ego_future=Trajectory(np.asarray(gt, float), valid),
        ego_past=Trajectory(np.zeros((2, 2)), np.ones(2, bool)),
        command=command,
        ego_state=EgoState(
            velocity_mps=np.asarray(velocity_mps, float),
            accel_mps2=np.zeros(2),
            yaw_rate_rps=0.0,
            length_m=4.084,
            width_m=1.85,
            can_speed_mps=float(np.hypot(*velocity_mps)),
            curvature_per_m=0.0,
        ),
        can_bus=np.zeros(18),
        agents=cur,
        agent_futures=futures,
        future_boxes=fboxes,
        map_vectors=MapVectors(
            points_m=points, label=np.full(len(boundaries), int(MapClass.BOUNDARY), np.int64)
        ),
        cameras=(),
        fut_valid=bool(valid.all()),
    )


# ----------------------------------------------------------------------------- named scenes


def empty_road(token: str = "empty_road") -> SampleRecord:
    """No agents, no map; the expert drives straight at 5 m/s."""
    return make_record(token)


def stopped_car_10m_ahead(token: str = "stopped_car_10m_ahead") -> SampleRecord:
    """A 4.5 x 1.9 m car parked on the ego's path, centre 10 m ahead (rear at 7.75 m), heading
    +y; the expert has stopped: its GT future stays at the origin."""
    return make_record(
        token,
        ego_future_xy=np.zeros((T, 2)),
        agents=[Agent(xy=(0.0, 10.0))],
        velocity_mps=(0.0, 0.0),
    )


def pedestrian_ahead(token: str = "pedestrian_ahead") -> SampleRecord:
    """A 0.7 x 0.7 m pedestrian standing 8 m ahead; the expert stands still."""
    ped = Agent(
        xy=(0.0, 8.0),
        length=0.7,
        width=0.7,
        category="human.pedestrian.adult",
        label=DetectionClass.PEDESTRIAN,
    )
    return make_record(token, ego_future_xy=np.zeros((T, 2)), agents=[ped], velocity_mps=(0, 0))


def road_between_curbs(
    token: str = "road_between_curbs", half_width_m: float = 3.5
) -> SampleRecord:
    """Straight road boundaries at x = +-half_width_m from y = -20 to 60 m; expert straight."""
    ys = np.linspace(-20.0, 60.0, 20)
    left = np.column_stack([np.full_like(ys, -half_width_m), ys])
    right = np.column_stack([np.full_like(ys, half_width_m), ys])
    return make_record(token, boundaries=[left, right])


def straight_plan(speed_mps: float, x_m: float = 0.0) -> np.ndarray:
    """(T, 2) constant-speed straight-ahead plan at lateral offset x_m."""
    steps = np.arange(1, T + 1) * DT
    return np.column_stack([np.full(T, x_m), speed_mps * steps])
