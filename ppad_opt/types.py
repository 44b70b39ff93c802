"""Core data types shared by the world, the data pipeline, the network and the refiner.

All arrays are numpy; the torch batch lives in `ppad_opt.data.batch`. Every array states its
shape and unit. Positions are in the *planning frame* (LiDAR_TOP of the current keyframe:
x right, y forward, z up, metres) unless a field says otherwise; headings are radians
counter-clockwise from +x of that frame. Each dataclass validates its shapes on construction
and raises ValueError naming the field.
"""

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

# ----------------------------------------------------------------------------- index enums


class Command(IntEnum):
    """Driving command, in VAD's one-hot order [Right, Left, Straight]."""

    RIGHT = 0
    LEFT = 1
    STRAIGHT = 2


class MapClass(IntEnum):
    """Vectorised map element classes (VAD / MapTR `CLASS2LABEL`)."""

    DIVIDER = 0
    PED_CROSSING = 1
    BOUNDARY = 2


class DetectionClass(IntEnum):
    """The 10 nuScenes detection classes, in the devkit's `DETECTION_NAMES` order."""

    CAR = 0
    TRUCK = 1
    BUS = 2
    TRAILER = 3
    CONSTRUCTION_VEHICLE = 4
    PEDESTRIAN = 5
    MOTORCYCLE = 6
    BICYCLE = 7
    TRAFFIC_CONE = 8
    BARRIER = 9

    @property
    def detection_name(self) -> str:
        """The devkit's detection name, e.g. `construction_vehicle`."""
        return self.name.lower()


class EgoStatusIndex(IntEnum):
    """Slots of the 9-value ego status vector (VAD's `gt_ego_lcf_feat` order)."""

    VX = 0
    VY = 1
    AX = 2
    AY = 3
    YAW_RATE = 4
    LENGTH = 5
    WIDTH = 6
    CAN_SPEED = 7
    CURVATURE = 8


class PoseIndex(IntEnum):
    """Slots of a planar pose vector."""

    X = 0
    Y = 1
    YAW = 2


# The six nuScenes cameras in VAD's / BEVFormer's order (`camera_types` in the VAD converter).
CAMERA_CHANNELS: tuple[str, ...] = (
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_FRONT_LEFT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_BACK_RIGHT",
)

VEHICLE_CLASSES: tuple[DetectionClass, ...] = (
    DetectionClass.CAR,
    DetectionClass.TRUCK,
    DetectionClass.BUS,
    DetectionClass.TRAILER,
    DetectionClass.CONSTRUCTION_VEHICLE,
    DetectionClass.MOTORCYCLE,
    DetectionClass.BICYCLE,
)


# ----------------------------------------------------------------------------- validation


def _check(name: str, arr: np.ndarray, shape: tuple[int | None, ...]) -> None:
    """Raise ValueError unless `arr` has `shape` (None matches any size)."""
    if not isinstance(arr, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(arr).__name__}")
    ok = arr.ndim == len(shape) and all(
        want is None or want == got for want, got in zip(shape, arr.shape, strict=True)
    )
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")


# ----------------------------------------------------------------------------- trajectories


@dataclass(frozen=True)
class Trajectory:
    """Positions at a fixed time step.

    xy: (T, 2) metres, absolute positions in the planning frame (not offsets).
    valid: (T,) bool, False where the step does not exist (scene ended, not observed).
    dt_s: time between consecutive steps [s]; step k is at (k + 1) * dt_s for futures.
    """

    xy: np.ndarray
    valid: np.ndarray
    dt_s: float = 0.5

    def __post_init__(self) -> None:
        _check("Trajectory.xy", self.xy, (None, 2))
        _check("Trajectory.valid", self.valid, (self.xy.shape[0],))
        if self.valid.dtype != np.bool_:
            raise ValueError(f"Trajectory.valid: expected bool, got {self.valid.dtype}")
        if self.dt_s <= 0:
            raise ValueError(f"Trajectory.dt_s: expected > 0, got {self.dt_s}")

    @property
    def num_steps(self) -> int:
        return int(self.xy.shape[0])


@dataclass(frozen=True)
class EgoState:
    """Ego status at the current keyframe, measured without looking into the future.

    Vectors are in the planning frame. `source` says where velocity/acceleration came from:
    `can_bus` (the CAN 'pose' message at or before the keyframe) or `poses` (backward
    difference of past ego poses; zero on a scene's first frame).
    """

    velocity_mps: np.ndarray  # (2,) [m/s]
    accel_mps2: np.ndarray  # (2,) [m/s^2]
    yaw_rate_rps: float  # [rad/s], counter-clockwise positive
    length_m: float
    width_m: float
    can_speed_mps: float  # longitudinal speed from the CAN bus [m/s]
    curvature_per_m: float  # from the steering angle [1/m], left positive
    source: str = "can_bus"

    def __post_init__(self) -> None:
        _check("EgoState.velocity_mps", self.velocity_mps, (2,))
        _check("EgoState.accel_mps2", self.accel_mps2, (2,))
        if self.source not in ("can_bus", "poses"):
            raise ValueError(f"EgoState.source: expected can_bus|poses, got {self.source!r}")

    def as_vector(self) -> np.ndarray:
        """(9,) float32 in `EgoStatusIndex` order."""
        out = np.zeros(len(EgoStatusIndex), dtype=np.float32)
        out[EgoStatusIndex.VX], out[EgoStatusIndex.VY] = self.velocity_mps
        out[EgoStatusIndex.AX], out[EgoStatusIndex.AY] = self.accel_mps2
        out[EgoStatusIndex.YAW_RATE] = self.yaw_rate_rps
        out[EgoStatusIndex.LENGTH] = self.length_m
        out[EgoStatusIndex.WIDTH] = self.width_m
        out[EgoStatusIndex.CAN_SPEED] = self.can_speed_mps
        out[EgoStatusIndex.CURVATURE] = self.curvature_per_m
        return out


# ----------------------------------------------------------------------------- agents and map


@dataclass(frozen=True)
class AgentBoxes:
    """N annotated 3D boxes in the planning frame.

    center_m: (N, 3); size_wlh_m: (N, 3) width, length, height; yaw_rad: (N,) of the length
    axis; velocity_mps: (N, 2), NaN where the devkit has none (single annotation);
    label: (N,) int `DetectionClass`, -1 for categories outside the 10 classes;
    category: nuScenes category names; instance_token; attribute: attribute name or "";
    num_lidar_pts: (N,) int; visibility: (N,) int level 1..4 (0 = unknown).
    """

    center_m: np.ndarray
    size_wlh_m: np.ndarray
    yaw_rad: np.ndarray
    velocity_mps: np.ndarray
    label: np.ndarray
    category: tuple[str, ...]
    instance_token: tuple[str, ...]
    attribute: tuple[str, ...]
    num_lidar_pts: np.ndarray
    visibility: np.ndarray

    def __post_init__(self) -> None:
        n = self.center_m.shape[0] if isinstance(self.center_m, np.ndarray) else -1
        _check("AgentBoxes.center_m", self.center_m, (None, 3))
        _check("AgentBoxes.size_wlh_m", self.size_wlh_m, (n, 3))
        _check("AgentBoxes.yaw_rad", self.yaw_rad, (n,))
        _check("AgentBoxes.velocity_mps", self.velocity_mps, (n, 2))
        _check("AgentBoxes.label", self.label, (n,))
        _check("AgentBoxes.num_lidar_pts", self.num_lidar_pts, (n,))
        _check("AgentBoxes.visibility", self.visibility, (n,))
        for name in ("category", "instance_token", "attribute"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"AgentBoxes.{name}: expected {n} entries")

    def __len__(self) -> int:
        return int(self.center_m.shape[0])

    @staticmethod
    def empty() -> "AgentBoxes":
        z = np.zeros
        return AgentBoxes(
            z((0, 3)), z((0, 3)), z(0), z((0, 2)), z(0, np.int64), (), (), (), z(0, np.int64),
            z(0, np.int64),
        )  # fmt: skip


@dataclass(frozen=True)
class AgentFutures:
    """Ground-truth futures of N agents (VAD's 6 steps at 0.5 s).

    xy: (N, T, 2) absolute positions in the current planning frame [m];
    yaw_rad: (N, T) headings in the current planning frame; valid: (N, T) bool.
    """

    xy: np.ndarray
    yaw_rad: np.ndarray
    valid: np.ndarray
    dt_s: float = 0.5

    def __post_init__(self) -> None:
        _check("AgentFutures.xy", self.xy, (None, None, 2))
        n, t = self.xy.shape[:2]
        _check("AgentFutures.yaw_rad", self.yaw_rad, (n, t))
        _check("AgentFutures.valid", self.valid, (n, t))


@dataclass(frozen=True)
class FutureBoxes:
    """All annotated boxes of the future keyframes, in the *current* planning frame.

    `step[i]` = k means the box belongs to keyframe t + k (k = 1..T); used by UniAD-style
    occupancy, which also sees agents that enter the scene later.
    """

    boxes: AgentBoxes
    step: np.ndarray  # (K,) int

    def __post_init__(self) -> None:
        _check("FutureBoxes.step", self.step, (len(self.boxes),))


@dataclass(frozen=True)
class MapVectors:
    """Vectorised map elements in the planning frame.

    points_m: (M, P, 2) polylines resampled to P points uniformly by arc length;
    label: (M,) int `MapClass`.
    """

    points_m: np.ndarray
    label: np.ndarray

    def __post_init__(self) -> None:
        _check("MapVectors.points_m", self.points_m, (None, None, 2))
        _check("MapVectors.label", self.label, (self.points_m.shape[0],))

    def __len__(self) -> int:
        return int(self.points_m.shape[0])


@dataclass(frozen=True)
class CameraInfo:
    """One camera image of a keyframe.

    image_path is relative to the dataroot; intrinsics: (3, 3) pixels for `width x height`;
    sensor_to_lidar: (4, 4) maps camera-frame points (x right, y down, z forward) into the
    planning frame.
    """

    channel: str
    image_path: str
    intrinsics: np.ndarray
    sensor_to_lidar: np.ndarray
    width: int
    height: int
    timestamp_us: int

    def __post_init__(self) -> None:
        _check(f"CameraInfo[{self.channel}].intrinsics", self.intrinsics, (3, 3))
        _check(f"CameraInfo[{self.channel}].sensor_to_lidar", self.sensor_to_lidar, (4, 4))


@dataclass(frozen=True)
class SampleRecord:
    """Everything the pipeline needs about one keyframe sample (DATA.md §2).

    lidar_to_ego / ego_to_global: (4, 4) rigid transforms of LiDAR_TOP at this keyframe.
    ego_future: 6 steps at 0.5 s of the LiDAR origin; ego_past: the 2 previous keyframes,
    oldest first. `fut_valid` is True iff all 6 future keyframes exist.
    can_bus: (18,) BEVFormer/VAD CAN vector: [0:3] translation and [3:7] rotation (w, x, y, z)
    of the LIDAR_TOP keyframe's ego_pose (global), then accel [7:10], rotation rate [10:13]
    and vel [13:16] (ego frame) of the last CAN 'pose' message at or before the keyframe
    (zeros without one), then the ego yaw in [0, 2 pi) [16] and in degrees [17]
    (`ppad_opt.data.ego.can_bus_vector`). extras: free-form strings (the converter stores
    `lidar_path`, relative to the dataroot).
    """

    sample_token: str
    scene_token: str
    scene_name: str
    location: str
    timestamp_us: int
    frame_index: int
    prev_token: str
    next_token: str
    lidar_to_ego: np.ndarray
    ego_to_global: np.ndarray
    ego_future: Trajectory
    ego_past: Trajectory
    command: Command
    ego_state: EgoState
    can_bus: np.ndarray
    agents: AgentBoxes
    agent_futures: AgentFutures
    future_boxes: FutureBoxes
    map_vectors: MapVectors
    cameras: tuple[CameraInfo, ...]
    fut_valid: bool
    extras: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check("SampleRecord.lidar_to_ego", self.lidar_to_ego, (4, 4))
        _check("SampleRecord.ego_to_global", self.ego_to_global, (4, 4))
        _check("SampleRecord.can_bus", self.can_bus, (18,))
        if self.agent_futures.xy.shape[0] != len(self.agents):
            raise ValueError(
                f"SampleRecord {self.sample_token}: {len(self.agents)} agents but "
                f"{self.agent_futures.xy.shape[0]} agent futures"
            )
