"""The sensor rig of the simulated ego car: 6 cameras and LIDAR_TOP with nuScenes calibrations,
plus the box set handed to the sensor simulators and what the LiDAR returns.

Calibrations are those of the Singapore car n015 (log n015-2018-08-02-17-16-37+0800, see
../shared/research/world_facts.md §2); rotations are sensor -> ego, quaternions [w, x, y, z].
"""

from dataclasses import dataclass

import numpy as np

from ppad_opt.geometry import rigid_transform
from ppad_opt.types import CAMERA_CHANNELS
from ppad_opt.world.world_config import SensorConfig

FULL_WIDTH, FULL_HEIGHT = 1600, 900


# channel: (translation [m], rotation wxyz, (fx, cx, cy) at 1600 x 900)
_N015 = {
    "CAM_FRONT": (
        (1.70079118954, 0.0159456324149, 1.51095763913),
        (0.4998015430569128, -0.5030316162024876, 0.4997798114386805, -0.49737083824542755),
        (1266.417203046554, 816.2670197447984, 491.50706579294757),
    ),
    "CAM_FRONT_RIGHT": (
        (1.5508477543, -0.493404796419, 1.49574800619),
        (0.2060347966337182, -0.2026940577919598, 0.6824507824531167, -0.6713610884174485),
        (1260.8474446004698, 807.968244525554, 495.3344268742088),
    ),
    "CAM_FRONT_LEFT": (
        (1.52387798135, 0.494631336551, 1.50932822144),
        (0.6757265034669446, -0.6736266522251881, 0.21214015046209478, -0.21122827103904068),
        (1272.5979470598488, 826.6154927353808, 479.75165386361925),
    ),
    "CAM_BACK": (
        (0.0283260309358, 0.00345136761476, 1.57910346144),
        (0.5037872666382278, -0.49740249788611096, -0.4941850223835201, 0.5045496097725578),
        (809.2209905677063, 829.2196003259838, 481.77842384512485),
    ),
    "CAM_BACK_LEFT": (
        (1.03569100218, 0.484795032713, 1.59097014818),
        (0.6924185592174665, -0.7031619420114925, -0.11648342771943819, 0.11203317912370753),
        (1256.7414812095406, 792.1125740759628, 492.7757465151356),
    ),
    "CAM_BACK_RIGHT": (
        (1.0148780988, -0.480568219723, 1.56239545128),
        (0.12280980120078765, -0.132400842670559, -0.7004305821388234, 0.690496031265798),
        (1259.5137405846733, 807.2529053838625, 501.19579884916527),
    ),
}
_LIDAR_TOP = (
    (0.943713, 0.0, 1.84023),
    (0.7077955119163518, -0.006492242056004365, 0.010646214713995808, -0.7063073142877817),
)
LOG_NAME = "n015-2018-08-02-17-16-37+0800"
VEHICLE = "n015"


@dataclass(frozen=True)
class CameraCalibration:
    """One camera: ego_from_camera (4, 4); intrinsics (3, 3) for width x height pixels."""

    channel: str
    translation: tuple[float, float, float]
    rotation_wxyz: tuple[float, float, float, float]
    intrinsics: np.ndarray
    width: int
    height: int

    @property
    def ego_from_sensor(self) -> np.ndarray:
        return rigid_transform(np.asarray(self.rotation_wxyz), np.asarray(self.translation))


@dataclass(frozen=True)
class SensorRig:
    """All calibrated sensors of the ego car."""

    cameras: tuple[CameraCalibration, ...]
    lidar_translation: tuple[float, float, float]
    lidar_rotation_wxyz: tuple[float, float, float, float]

    @property
    def ego_from_lidar(self) -> np.ndarray:
        return rigid_transform(
            np.asarray(self.lidar_rotation_wxyz), np.asarray(self.lidar_translation)
        )

    def camera(self, channel: str) -> CameraCalibration:
        for cam in self.cameras:
            if cam.channel == channel:
                return cam
        raise KeyError(f"no camera {channel!r} in the rig")


def build_rig(cfg: SensorConfig) -> SensorRig:
    """The n015 rig with intrinsics scaled to the configured image size."""
    scale_x = cfg.image_width / FULL_WIDTH
    scale_y = cfg.image_height / FULL_HEIGHT
    cams = []
    for channel in CAMERA_CHANNELS:
        t, q, (f, cx, cy) = _N015[channel]
        k = np.array(
            [[f * scale_x, 0.0, cx * scale_x], [0.0, f * scale_y, cy * scale_y], [0, 0, 1]]
        )
        cams.append(CameraCalibration(channel, t, q, k, cfg.image_width, cfg.image_height))
    return SensorRig(tuple(cams), _LIDAR_TOP[0], _LIDAR_TOP[1])


@dataclass(frozen=True)
class BoxSet:
    """The boxes visible to the sensors at one instant, in the map frame.

    center: (A, 3) [m] (z = box centre height); size_wlh: (A, 3) [m]; yaw: (A,) [rad];
    category: (A,) nuScenes category names; instance_id: (A,) int, for per-instance colour
    variation; the ego car itself is never part of it.
    """

    center: np.ndarray
    size_wlh: np.ndarray
    yaw: np.ndarray
    category: tuple[str, ...]
    instance_id: np.ndarray

    def __len__(self) -> int:
        return len(self.category)


@dataclass(frozen=True)
class LidarScan:
    """One LiDAR sweep.

    points: (N, 5) float32 in the LIDAR_TOP frame (x, y, z [m], intensity, ring index), the
    nuScenes `.pcd.bin` layout; hits_per_box: (A,) number of points on each box of the BoxSet;
    visible_fraction: (A,) share of the rays aimed at a box that reach it unoccluded (0..1;
    0 when no ray is aimed at it).
    """

    points: np.ndarray
    hits_per_box: np.ndarray
    visible_fraction: np.ndarray
