"""The 6-camera renderer on a small straight-road map: named scenes checked against the
nuScenes devkit projection of the same calibration."""

import cv2
import numpy as np
import pytest
from nuscenes.eval.detection.utils import category_to_detection_name
from nuscenes.utils.geometry_utils import view_points

from ppad_opt.geometry import invert_rigid, transform_points
from ppad_opt.world import ground_texture as gt
from ppad_opt.world.box_classes import CLASS_COLORS_BGR
from ppad_opt.world.box_painter import SKIN
from ppad_opt.world.camera_renderer import CameraRenderer, class_color, detection_class_of, mosaic
from ppad_opt.world.road_gen import generate_road_map
from ppad_opt.world.road_map import Lane, RoadMap
from ppad_opt.world.sensor_rig import CAMERA_CHANNELS, BoxSet, SensorRig, build_rig
from ppad_opt.world.world_config import RoadMapConfig, SensorConfig

CAR_WLH = (1.9, 4.6, 1.7)
BUS_WLH = (2.9, 11.0, 3.5)
PED_WLH = (0.7, 0.7, 1.75)
NUSCENES_CATEGORIES = (
    "human.pedestrian.adult human.pedestrian.child human.pedestrian.wheelchair "
    "human.pedestrian.stroller human.pedestrian.personal_mobility human.pedestrian.police_officer "
    "human.pedestrian.construction_worker animal vehicle.car vehicle.motorcycle vehicle.bicycle "
    "vehicle.bus.bendy vehicle.bus.rigid vehicle.truck vehicle.construction "
    "vehicle.emergency.ambulance vehicle.emergency.police vehicle.trailer movable_object.barrier "
    "movable_object.trafficcone movable_object.pushable_pullable movable_object.debris "
    "static_object.bicycle_rack"
).split()


@pytest.fixture(scope="module")
def road_map() -> RoadMap:
    return generate_road_map(
        RoadMapConfig(grid=(2, 2), curve_prob=0.0), "boston-seaport", np.random.default_rng(0)
    )


@pytest.fixture(scope="module")
def rig() -> SensorRig:
    return build_rig(SensorConfig())


@pytest.fixture(scope="module")
def renderer(road_map: RoadMap, rig: SensorRig) -> CameraRenderer:
    return CameraRenderer(road_map, rig, SensorConfig())


def _ego_lane(road_map: RoadMap) -> Lane:
    """The kerb-side forward lane of a straight 2 + 2 lane road."""
    road = next(r for r in road_map.roads if r.lanes_per_direction == 2)
    return road_map.lanes[road.lanes_fwd[0]]


def _ego_pose(road_map: RoadMap, s: float = 30.0) -> tuple[np.ndarray, float]:
    lane = _ego_lane(road_map)
    return lane.centerline.interpolate(s), float(lane.centerline.heading(s))


Item = tuple[tuple[float, float, float], tuple[float, ...], float, str]


def _boxes(*items: Item, ids: tuple[int, ...] | None = None) -> BoxSet:
    """Boxes from (centre, wlh, yaw, category) tuples; instance ids 0.. unless given."""
    if not items:
        return BoxSet(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), (), np.zeros(0, np.int64))
    c, wlh, yaw, cat = zip(*items, strict=True)
    inst = np.asarray(ids) if ids is not None else np.arange(len(items))
    return BoxSet(np.asarray(c), np.asarray(wlh), np.asarray(yaw), cat, inst)


def _ahead(xy: np.ndarray, yaw: float, forward_m: float, left_m: float = 0.0) -> np.ndarray:
    """Map point (2,) at ego-frame (forward, left) of pose (xy, yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return xy + forward_m * np.array([c, s]) + left_m * np.array([-s, c])


def _pixel(
    rig: SensorRig, channel: str, xy: np.ndarray, yaw: float, p_map: np.ndarray
) -> np.ndarray:
    """Devkit projection of a map point (3,) into `channel` at ego pose -> (u, v, depth)."""
    cam = rig.camera(channel)
    c, s = np.cos(yaw), np.sin(yaw)
    d = p_map[:2] - xy
    p_ego = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], p_map[2]])
    p_cam = transform_points(invert_rigid(cam.ego_from_sensor), p_ego[None])[0]
    uv = view_points(p_cam[:, None], cam.intrinsics, normalize=True)[:2, 0]
    return np.array([uv[0], uv[1], p_cam[2]])


def _in_image(px: np.ndarray, w: int = 400, h: int = 225) -> bool:
    return bool(px[2] > 0 and 0 <= px[0] < w and 0 <= px[1] < h)


def _at(img: np.ndarray, px: np.ndarray) -> np.ndarray:
    """The (3,) pixel of img nearest to image point px = (u, v, ...)."""
    return img[int(np.rint(px[1])), int(np.rint(px[0]))]


def _hue_deg(bgr: np.ndarray) -> float:
    return 2.0 * float(cv2.cvtColor(np.uint8(bgr).reshape(1, 1, 3), cv2.COLOR_BGR2HSV)[0, 0, 0])


def _hue_matches(img: np.ndarray, px: np.ndarray, category: str, tol_deg: float = 12.0) -> bool:
    u, v = int(np.rint(px[0])), int(np.rint(px[1]))
    patch = np.median(img[v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3), axis=0)
    diff = abs(_hue_deg(patch) - _hue_deg(class_color(category)))
    return min(diff, 360.0 - diff) <= tol_deg


def test_output_is_six_bgr_images_of_the_configured_size(
    renderer: CameraRenderer, road_map: RoadMap
) -> None:
    xy, yaw = _ego_pose(road_map)
    images = renderer.render(xy, yaw, _boxes())
    assert tuple(images) == CAMERA_CHANNELS
    for img in images.values():
        assert img.shape == (225, 400, 3) and img.dtype == np.uint8
    assert mosaic(images).shape == (450, 1200, 3)


def test_empty_road(renderer: CameraRenderer, rig: SensorRig, road_map: RoadMap) -> None:
    """Straight ahead below the horizon is asphalt; the top rows of every camera are sky."""
    xy, yaw = _ego_pose(road_map)
    images = renderer.render(xy, yaw, _boxes())
    px = _pixel(rig, "CAM_FRONT", xy, yaw, np.array([*_ahead(xy, yaw, 9.0), 0.0]))
    texel = _at(images["CAM_FRONT"], px).astype(int)
    assert np.abs(texel - np.asarray(gt.ASPHALT_BGR)).max() < 20, texel
    for channel, img in images.items():
        top = img[:5].reshape(-1, 3).astype(int)
        assert (top[:, 0] > top[:, 2] + 40).all(), channel  # blue sky (BGR)
        bottom = img[-1].astype(int)
        assert not (bottom[:, 0] > bottom[:, 2] + 40).all(), channel


def test_car_10m_ahead_on_straight_road(
    renderer: CameraRenderer, rig: SensorRig, road_map: RoadMap
) -> None:
    xy, yaw = _ego_pose(road_map)
    center = np.array([*_ahead(xy, yaw, 10.0), CAR_WLH[2] / 2])
    images = renderer.render(xy, yaw, _boxes((tuple(center), CAR_WLH, yaw, "vehicle.car")))
    px = _pixel(rig, "CAM_FRONT", xy, yaw, center)
    assert _in_image(px)
    assert _hue_matches(images["CAM_FRONT"], px, "vehicle.car")
    assert not _in_image(_pixel(rig, "CAM_BACK", xy, yaw, center))


def test_car_behind_the_ego_is_seen_by_cam_back_only(
    renderer: CameraRenderer, rig: SensorRig, road_map: RoadMap
) -> None:
    xy, yaw = _ego_pose(road_map)
    center = np.array([*_ahead(xy, yaw, -10.0), CAR_WLH[2] / 2])
    images = renderer.render(xy, yaw, _boxes((tuple(center), CAR_WLH, yaw, "vehicle.car")))
    empty = renderer.render(xy, yaw, _boxes())
    px = _pixel(rig, "CAM_BACK", xy, yaw, center)
    assert _in_image(px)
    assert _hue_matches(images["CAM_BACK"], px, "vehicle.car")
    for channel in ("CAM_FRONT", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT"):
        assert np.array_equal(images[channel], empty[channel]), channel


def test_pedestrian_has_a_skin_coloured_head(
    renderer: CameraRenderer, rig: SensorRig, road_map: RoadMap
) -> None:
    xy, yaw = _ego_pose(road_map)
    foot = _ahead(xy, yaw, 6.0)
    ped = ((*foot, PED_WLH[2] / 2), PED_WLH, yaw + np.pi, "human.pedestrian.adult")
    img = renderer.render(xy, yaw, _boxes(ped))["CAM_FRONT"]
    body = _pixel(rig, "CAM_FRONT", xy, yaw, np.array([*foot, 0.6 * PED_WLH[2]]))
    head = _pixel(rig, "CAM_FRONT", xy, yaw, np.array([*foot, 0.95 * PED_WLH[2]]))
    assert _hue_matches(img, body, "human.pedestrian.adult")
    skin = _at(img, head)
    d = abs(_hue_deg(skin) - _hue_deg(np.asarray(SKIN)))
    assert min(d, 360 - d) <= 8, skin
    assert int(skin[2]) - int(skin[0]) > 25, skin  # warm, unlike the grey kerb behind


def test_dashed_lane_divider_10m_ahead(
    renderer: CameraRenderer, rig: SensorRig, road_map: RoadMap
) -> None:
    """The ego stands so that a dash centre is 10 m ahead; it is white where projected, and
    the next gap (4.5 m further) is asphalt."""
    lane = _ego_lane(road_map)
    road = road_map.roads[lane.road_id]
    divider = next(
        m for m in road_map.markings
        if m.kind == "lane_divider" and m.road_id == road.id
        and abs(float(lane.centerline.project(m.line.xy[:1])[1][0])) < lane.width_m
    )  # fmt: skip
    dash, gap = gt.LANE_DASH_M
    s_dash = gap / 2 + dash / 2 + 4 * (dash + gap)
    s_ego = float(lane.centerline.project(divider.line.interpolate(s_dash)[None])[0][0]) - 10.0
    xy, yaw = lane.centerline.interpolate(s_ego), float(lane.centerline.heading(s_ego))
    img = renderer.render(xy, yaw, _boxes())["CAM_FRONT"]
    white = _pixel(rig, "CAM_FRONT", xy, yaw, np.array([*divider.line.interpolate(s_dash), 0.0]))
    nogap = divider.line.interpolate(s_dash + (dash + gap) / 2)
    plain = _pixel(rig, "CAM_FRONT", xy, yaw, np.array([*nogap, 0.0]))
    assert _in_image(white) and _in_image(plain)
    on_dash = _at(img, white).astype(int)
    in_gap = _at(img, plain).astype(int)
    assert on_dash.min() > 170, on_dash
    assert np.abs(in_gap - np.asarray(gt.ASPHALT_BGR)).max() < 25, in_gap


def test_near_box_occludes_far_box(
    renderer: CameraRenderer, rig: SensorRig, road_map: RoadMap
) -> None:
    xy, yaw = _ego_pose(road_map)
    car_c = np.array([*_ahead(xy, yaw, 10.0), CAR_WLH[2] / 2])
    bus_c = np.array([*_ahead(xy, yaw, 22.0), BUS_WLH[2] / 2])
    car = (tuple(car_c), CAR_WLH, yaw, "vehicle.car")
    bus = (tuple(bus_c), BUS_WLH, yaw, "vehicle.bus.rigid")
    img = renderer.render(xy, yaw, _boxes(bus, car, ids=(1, 0)))["CAM_FRONT"]
    car_px = _pixel(rig, "CAM_FRONT", xy, yaw, car_c)
    # the bus' centre projects inside the car's image: the car wins there ...
    bus_px = _pixel(rig, "CAM_FRONT", xy, yaw, bus_c)
    assert _hue_matches(img, car_px, "vehicle.car") and _hue_matches(img, bus_px, "vehicle.car")
    # ... while the bus' back face shows above the car's roof (above the rear window)
    back_top = np.array([*_ahead(xy, yaw, 22.0 - BUS_WLH[1] / 2), 0.95 * BUS_WLH[2]])
    bus_top = _pixel(rig, "CAM_FRONT", xy, yaw, back_top)
    assert _hue_matches(img, bus_top, "vehicle.bus.rigid")
    # and the draw order does not depend on the order of the BoxSet
    swapped = renderer.render(xy, yaw, _boxes(car, bus, ids=(0, 1)))["CAM_FRONT"]
    assert np.array_equal(img, swapped)


def test_box_through_the_camera_plane_is_clipped(
    renderer: CameraRenderer, rig: SensorRig, road_map: RoadMap
) -> None:
    """A 12 m trailer beside the ego reaches from behind to ahead of the right cameras; its
    near side face (1.85 m right of the ego) is drawn in both, clipped at the near plane."""
    xy, yaw = _ego_pose(road_map)
    center = np.array([*_ahead(xy, yaw, 1.0, -3.0), 1.9])
    images = renderer.render(
        xy, yaw, _boxes((tuple(center), (2.3, 12.0, 3.8), yaw, "vehicle.trailer"))
    )
    # ego-frame forward positions on the face roughly along each camera's optical axis
    for channel, forward in (("CAM_FRONT_RIGHT", 2.5), ("CAM_BACK_RIGHT", 0.3)):
        probe = np.array([*_ahead(xy, yaw, forward, -1.85), 1.5])
        px = _pixel(rig, channel, xy, yaw, probe)
        assert _in_image(px), channel
        assert _hue_matches(images[channel], px, "vehicle.trailer"), channel


def test_render_is_deterministic(
    renderer: CameraRenderer, road_map: RoadMap, rig: SensorRig
) -> None:
    xy, yaw = _ego_pose(road_map)
    center = (*_ahead(xy, yaw, 12.0, 3.0), CAR_WLH[2] / 2)
    boxes = _boxes((center, CAR_WLH, yaw + 0.3, "vehicle.car"))
    first = renderer.render(xy, yaw, boxes)
    again = CameraRenderer(road_map, rig, SensorConfig(), texture=renderer.texture).render(
        xy, yaw, boxes
    )
    for channel in CAMERA_CHANNELS:
        assert first[channel].tobytes() == again[channel].tobytes()


def test_class_mapping_matches_the_devkit() -> None:
    for category in NUSCENES_CATEGORIES:
        assert detection_class_of(category) == category_to_detection_name(category), category
    assert detection_class_of("vehicle.carriage") is None  # prefixes end at a '.'


def test_class_colours_have_distinct_hues() -> None:
    hues = {cls: _hue_deg(np.asarray(bgr)) for cls, bgr in CLASS_COLORS_BGR.items()}
    names = sorted(hues)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = abs(hues[a] - hues[b])
            assert min(d, 360 - d) >= 24, (a, b, hues[a], hues[b])
    grey = class_color("animal").astype(int)
    assert grey.max() - grey.min() == 0
