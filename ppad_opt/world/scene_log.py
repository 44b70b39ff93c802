"""What the simulator records for one scene, and what the exporter turns into nuScenes tables.

Time runs on a fixed simulation grid `t_s = k * dt_s` (k = 0..T-1) starting at the scene's
first keyframe; keyframes are every `keyframe_every` steps. Everything is in the map frame
(x east, y north, metres; yaw counter-clockwise from +x).
"""

from dataclasses import dataclass

import numpy as np

# nuScenes attribute names; `AgentLog.attribute` stores an index into this tuple (-1 = none)
ATTRIBUTE_NAMES: tuple[str, ...] = (
    "vehicle.moving",
    "vehicle.stopped",
    "vehicle.parked",
    "cycle.with_rider",
    "cycle.without_rider",
    "pedestrian.sitting_lying_down",
    "pedestrian.standing",
    "pedestrian.moving",
)


@dataclass(frozen=True)
class EgoLog:
    """The ego vehicle's pose = nuScenes `ego_pose` (rear-axle centre on the ground).

    xy: (T, 2) [m]; yaw: (T,) [rad]; speed_mps, accel_mps2: (T,) longitudinal;
    yaw_rate_rps: (T,); steer_rad: (T,) steering-wheel angle, left positive.
    """

    xy: np.ndarray
    yaw: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    yaw_rate_rps: np.ndarray
    steer_rad: np.ndarray


@dataclass(frozen=True)
class AgentLog:
    """All other road users and objects of a scene, A of them.

    category: (A,) nuScenes category names; size_wlh_m: (A, 3);
    xy: (A, T, 2) box centre [m]; z_m: (A,) box centre height; yaw: (A, T) [rad];
    speed_mps: (A, T); present: (A, T) bool (the agent exists in the world at that step);
    attribute: (A, T) int8 index into ATTRIBUTE_NAMES, -1 for none.
    """

    category: tuple[str, ...]
    size_wlh_m: np.ndarray
    xy: np.ndarray
    z_m: np.ndarray
    yaw: np.ndarray
    speed_mps: np.ndarray
    present: np.ndarray
    attribute: np.ndarray

    def __len__(self) -> int:
        return len(self.category)


@dataclass(frozen=True)
class SceneLog:
    """One simulated scene.

    name: `scene-NNNN` (decides the devkit split); t0_us: timestamp of the first keyframe
    [microseconds]; dt_s: simulation step; keyframe_every: steps between keyframes (2 Hz).
    """

    name: str
    description: str
    location: str
    t0_us: int
    dt_s: float
    keyframe_every: int
    ego: EgoLog
    agents: AgentLog

    @property
    def num_steps(self) -> int:
        return int(self.ego.xy.shape[0])

    @property
    def keyframe_steps(self) -> np.ndarray:
        """(K,) indices of the keyframes on the simulation grid."""
        return np.arange(0, self.num_steps, self.keyframe_every)

    def timestamp_us(self, step: int) -> int:
        return self.t0_us + round(step * self.dt_s * 1e6)
