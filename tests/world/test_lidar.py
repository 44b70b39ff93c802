"""The LiDAR ray caster on hand-checkable scenes: flat ground, a wall, occlusion, wrap-around."""

import numpy as np
import pytest

from ppad_opt.geometry import rigid_transform, transform_points, yaw_to_quaternion
from ppad_opt.world.lidar import LidarSimulator
from ppad_opt.world.sensor_rig import BoxSet, LidarScan, SensorRig, build_rig
from ppad_opt.world.world_config import SensorConfig

CFG = SensorConfig()
EGO_XY = np.array([200.0, 100.0])
EGO_YAW = 0.7
WALL_WLH = (4.0, 0.5, 3.0)  # 4 m wide across the view, 0.5 m deep, 3 m high


@pytest.fixture(scope="module")
def rig() -> SensorRig:
    return build_rig(CFG)


@pytest.fixture(scope="module")
def lidar(rig: SensorRig) -> LidarSimulator:
    return LidarSimulator(rig, CFG)


def _map_from_lidar(rig: SensorRig) -> np.ndarray:
    ego = rigid_transform(yaw_to_quaternion(np.array(EGO_YAW)), np.array([*EGO_XY, 0.0]))
    return ego @ rig.ego_from_lidar


def _box_ahead_of_lidar(rig: SensorRig, forward_m: float, left_m: float, wlh: tuple[float, ...]):
    """Map-frame centre (3,) of a box standing on the ground `forward_m` ahead of (and
    `left_m` left of) the LiDAR, in ego axes, facing the ego's heading."""
    lidar_x, lidar_y = rig.lidar_translation[:2]
    c, s = np.cos(EGO_YAW), np.sin(EGO_YAW)
    fx, fy = lidar_x + forward_m, lidar_y + left_m
    return np.array([EGO_XY[0] + c * fx - s * fy, EGO_XY[1] + s * fx + c * fy, wlh[2] / 2])


def _boxes(*items: tuple[np.ndarray, tuple[float, ...], str]) -> BoxSet:
    if not items:
        return BoxSet(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), (), np.zeros(0, np.int64))
    c, wlh, cat = zip(*items, strict=True)
    n = len(items)
    return BoxSet(np.stack(c), np.asarray(wlh), np.full(n, EGO_YAW), cat, np.arange(n))


def _scan(lidar: LidarSimulator, boxes: BoxSet) -> LidarScan:
    return lidar.scan(EGO_XY, EGO_YAW, boxes)


def test_flat_ground_only(lidar: LidarSimulator, rig: SensorRig) -> None:
    scan = _scan(lidar, _boxes())
    pts = scan.points
    assert pts.dtype == np.float32 and pts.ndim == 2 and pts.shape[1] == 5
    world = transform_points(_map_from_lidar(rig), pts[:, :3].astype(np.float64))
    np.testing.assert_allclose(world[:, 2], 0.0, atol=2e-3)
    assert np.linalg.norm(pts[:, :3], axis=1).max() <= CFG.lidar_max_range_m + 1e-3
    assert ((pts[:, 3] >= 5.0) & (pts[:, 3] <= 15.0)).all()
    ring = pts[:, 4]
    assert np.array_equal(ring, np.round(ring)) and ring.min() >= 0 and ring.max() < CFG.lidar_beams
    # beams that reach the ground within range return (all of them), upward beams never
    # (1 degree of slack for the sensor's calibrated tilt)
    reach = np.arctan2(-rig.lidar_translation[2], CFG.lidar_max_range_m)
    seen = np.unique(ring).astype(int)
    assert set(np.flatnonzero(lidar.elevation < reach - np.deg2rad(1.0))) <= set(seen)
    assert (lidar.elevation[seen] < np.deg2rad(1.0)).all()
    assert scan.hits_per_box.shape == (0,) and scan.visible_fraction.shape == (0,)


def test_wall_10m_ahead(lidar: LidarSimulator, rig: SensorRig) -> None:
    """The near face of a wall centred 10 m ahead lies at y = 10 - l/2 in LIDAR_TOP, and the
    number of returns is the number of rays aimed at it (azimuths x beams within its extent)."""
    wall = _box_ahead_of_lidar(rig, 10.0, 0.0, WALL_WLH)
    scan = _scan(lidar, _boxes((wall, WALL_WLH, "movable_object.barrier")))
    pts = scan.points
    on_wall = pts[pts[:, 3] >= 20.0]
    assert scan.hits_per_box[0] == len(on_wall) > 0
    assert scan.visible_fraction[0] == pytest.approx(1.0)
    np.testing.assert_allclose(on_wall[:, 1], 10.0 - WALL_WLH[1] / 2, atol=0.05)
    assert np.abs(on_wall[:, 0]).max() <= WALL_WLH[0] / 2 + 0.05
    # by hand: azimuths within +-atan(2 / 9.75) of +y, beams between the wall's bottom and top
    near = 10.0 - WALL_WLH[1] / 2
    half_az = np.arctan2(WALL_WLH[0] / 2, near)
    n_az = 2 * int(half_az / (2 * np.pi / CFG.lidar_azimuth_steps)) + 1
    h = rig.lidar_translation[2]
    el = lidar.elevation
    n_beams = int(((el > np.arctan2(-h, near)) & (el < np.arctan2(WALL_WLH[2] - h, near))).sum())
    assert abs(scan.hits_per_box[0] - n_az * n_beams) <= 0.08 * n_az * n_beams
    # no ground returns in the wall's shadow
    world = transform_points(_map_from_lidar(rig), pts[:, :3].astype(np.float64))
    shadow = (np.abs(pts[:, 0]) < 1.0) & (pts[:, 1] > 10.5) & (pts[:, 1] < 30.0)
    assert not (shadow & (np.abs(world[:, 2]) < 0.01)).any()


def test_box_hidden_behind_a_bigger_one(lidar: LidarSimulator, rig: SensorRig) -> None:
    wall = (_box_ahead_of_lidar(rig, 10.0, 0.0, WALL_WLH), WALL_WLH, "movable_object.barrier")
    car_wlh = (1.8, 4.5, 1.5)
    car = (_box_ahead_of_lidar(rig, 20.0, 0.0, car_wlh), car_wlh, "vehicle.car")
    both = _scan(lidar, _boxes(wall, car))
    assert both.hits_per_box[1] == 0 and both.visible_fraction[1] == 0.0
    alone = _scan(lidar, _boxes(car))  # rays are aimed at it: alone it is seen
    assert alone.hits_per_box[0] > 0 and alone.visible_fraction[0] == pytest.approx(1.0)


def test_partly_hidden_box_has_a_fractional_visibility(
    lidar: LidarSimulator, rig: SensorRig
) -> None:
    wall = (_box_ahead_of_lidar(rig, 10.0, 0.0, WALL_WLH), WALL_WLH, "movable_object.barrier")
    car_wlh = (1.8, 4.5, 1.5)
    car = (_box_ahead_of_lidar(rig, 20.0, 4.5, car_wlh), car_wlh, "vehicle.car")
    scan = _scan(lidar, _boxes(wall, car))
    alone = _scan(lidar, _boxes(car))
    assert 0.0 < scan.visible_fraction[1] < 1.0
    assert scan.visible_fraction[1] == pytest.approx(scan.hits_per_box[1] / alone.hits_per_box[0])


def test_azimuth_wrap_around_on_the_right(lidar: LidarSimulator, rig: SensorRig) -> None:
    """A box straight right of the sensor straddles azimuth 0 (LIDAR_TOP +x); it must get as
    many returns as its mirror image on the left (azimuth pi)."""
    wlh = (1.8, 4.5, 1.5)
    right = _scan(lidar, _boxes((_box_ahead_of_lidar(rig, 0.0, -8.0, wlh), wlh, "vehicle.car")))
    left = _scan(lidar, _boxes((_box_ahead_of_lidar(rig, 0.0, 8.0, wlh), wlh, "vehicle.car")))
    assert right.hits_per_box[0] > 100
    assert (
        abs(int(right.hits_per_box[0]) - int(left.hits_per_box[0])) <= 0.05 * left.hits_per_box[0]
    )
    on_box = right.points[right.points[:, 3] >= 20.0]
    assert (on_box[:, 0] > 0).all() and on_box[:, 1].min() < 0 < on_box[:, 1].max()


def test_box_beyond_max_range_is_not_seen(lidar: LidarSimulator, rig: SensorRig) -> None:
    wlh = (2.9, 11.0, 3.5)
    bus = (
        _box_ahead_of_lidar(rig, CFG.lidar_max_range_m + 10.0, 0.0, wlh),
        wlh,
        "vehicle.bus.rigid",
    )
    scan = _scan(lidar, _boxes(bus))
    assert scan.hits_per_box[0] == 0 and scan.visible_fraction[0] == 0.0


def test_box_intensity_is_per_class_and_in_range(lidar: LidarSimulator, rig: SensorRig) -> None:
    wlh = (0.41, 0.41, 1.07)
    cone = (_box_ahead_of_lidar(rig, 6.0, 0.0, wlh), wlh, "movable_object.trafficcone")
    ped_wlh = (0.7, 0.7, 1.75)
    ped = (_box_ahead_of_lidar(rig, 6.0, 3.0, ped_wlh), ped_wlh, "human.pedestrian.adult")
    scan = _scan(lidar, _boxes(cone, ped))
    box_pts = scan.points[scan.points[:, 3] >= 20.0]
    assert scan.hits_per_box.min() > 0 and len(box_pts) == scan.hits_per_box.sum()
    assert box_pts[:, 3].max() <= 100.0
    cone_pts = box_pts[np.abs(box_pts[:, 0]) < 0.5]
    ped_pts = box_pts[box_pts[:, 0] < -2.0]
    assert cone_pts[:, 3].min() > ped_pts[:, 3].max()


def test_scan_is_deterministic(lidar: LidarSimulator, rig: SensorRig) -> None:
    wlh = (1.8, 4.5, 1.5)
    boxes = _boxes(
        (_box_ahead_of_lidar(rig, 12.0, 3.0, wlh), wlh, "vehicle.car"),
        (_box_ahead_of_lidar(rig, -9.0, -2.0, wlh), wlh, "vehicle.truck"),
    )
    a, b = _scan(lidar, boxes), LidarSimulator(rig, CFG).scan(EGO_XY, EGO_YAW, boxes)
    assert a.points.tobytes() == b.points.tobytes()
    assert np.array_equal(a.hits_per_box, b.hits_per_box)
    assert np.array_equal(a.visible_fraction, b.visible_fraction)
