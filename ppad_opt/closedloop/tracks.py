"""What one closed-loop scenario leaves behind: the executed ego, the other agents, the expert.

Everything is on the 0.1 s simulation grid (N steps, step k at k * dt_s from the scenario
start) in the map frame (x east, y north [m], yaw counter-clockwise from +x [rad]). The ego
pose is the rear-axle centre (nuScenes `ego_pose`); boxes are centred `rear_axle_to_center_m`
ahead of it. These arrays are what the metrics read and what `trajectories/*.npz` holds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ppad_opt.geometry import box_corners_2d

__all__ = ["AgentTracks", "EgoTrack", "JunctionTrace", "ScenarioTrace"]


@dataclass(frozen=True)
class EgoTrack:
    """An ego trajectory (executed or the expert's).

    xy: (N, 2) rear-axle centre [m]; yaw: (N,) [rad]; speed_mps: (N,) longitudinal, >= 0;
    accel_mps2: (N,) longitudinal; steer_rad: (N,) road-wheel angle, left positive;
    dt_s: grid step [s]; length_m, width_m: the box; rear_axle_to_center_m: box centre ahead
    of the rear axle [m].
    """

    xy: np.ndarray
    yaw: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    steer_rad: np.ndarray
    dt_s: float
    length_m: float
    width_m: float
    rear_axle_to_center_m: float

    def __post_init__(self) -> None:
        n = self.xy.shape[0]
        if self.xy.shape != (n, 2):
            raise ValueError(f"EgoTrack.xy: expected (N, 2), got {self.xy.shape}")
        for name in ("yaw", "speed_mps", "accel_mps2", "steer_rad"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"EgoTrack.{name}: expected ({n},)")

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    @property
    def center_xy(self) -> np.ndarray:
        """(N, 2) box centre [m]."""
        heading = np.stack([np.cos(self.yaw), np.sin(self.yaw)], axis=-1)
        return self.xy + self.rear_axle_to_center_m * heading

    @property
    def velocity_mps(self) -> np.ndarray:
        """(N, 2) velocity vector of the rear axle [m/s] (speed along the heading)."""
        return self.speed_mps[:, None] * np.stack([np.cos(self.yaw), np.sin(self.yaw)], -1)

    def corners(self) -> np.ndarray:
        """(N, 4, 2) box corners in `geometry.box_corners_2d`'s order (front-right,
        front-left, rear-left, rear-right)."""
        return np.asarray(box_corners_2d(self.center_xy, self.length_m, self.width_m, self.yaw))


@dataclass(frozen=True)
class AgentTracks:
    """The other A agents over the scenario (moving, parked, static objects, pedestrians).

    category: (A,) nuScenes category names; size_wlh_m: (A, 3) width, length, height;
    xy: (A, N, 2) box centre [m]; yaw: (A, N) [rad]; speed_mps: (A, N) along the yaw;
    present: (A, N) bool, the agent exists at that step; static: (A,) bool, a parked or
    static object that never moves in the scenario (cones, barriers, parked cars).
    """

    category: tuple[str, ...]
    size_wlh_m: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    speed_mps: np.ndarray
    present: np.ndarray
    static: np.ndarray

    def __len__(self) -> int:
        return len(self.category)

    @property
    def velocity_mps(self) -> np.ndarray:
        """(A, N, 2) velocity vectors [m/s]."""
        return self.speed_mps[..., None] * np.stack([np.cos(self.yaw), np.sin(self.yaw)], -1)

    def corners(self, step: int) -> np.ndarray:
        """(A, 4, 2) box corners at `step`."""
        size = self.size_wlh_m
        return np.asarray(
            box_corners_2d(self.xy[:, step], size[:, 1], size[:, 0], self.yaw[:, step])
        )


@dataclass(frozen=True)
class JunctionTrace:
    """The ego at junctions, per step.

    junction: (N,) int, the junction whose connector the ego is matched to (-1: not in one);
    granted: (N,) bool, the junction controller had granted the ego passage at that step
    (a right-of-way violation = entering a junction without a grant).
    """

    junction: np.ndarray
    granted: np.ndarray


@dataclass(frozen=True)
class ScenarioTrace:
    """One driven scenario: what the metrics score.

    name: scenario name (`scene-NNNN@t`); ego: the executed ego; agents: the others, as they
    moved in this run; expert: the recorded expert over the same steps (the reference for
    progress); route_xy: (R, 2) the expert route's lane centrelines, in driving order, from
    the start [m]; junction: the ego at junctions.
    """

    name: str
    ego: EgoTrack
    agents: AgentTracks
    expert: EgoTrack
    route_xy: np.ndarray
    junction: JunctionTrace
