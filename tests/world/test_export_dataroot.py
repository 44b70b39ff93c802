"""The exported dataroot through the devkit's own loaders, on the named fixture scenes."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from nuscenes import NuScenes
from nuscenes.prediction import PredictHelper
from nuscenes.utils.data_classes import LidarPointCloud
from pyquaternion import Quaternion

from ppad_opt.world.export_tables import TABLE_NAMES
from ppad_opt.world.exporter import PROVENANCE_FILE, export_dataroot
from ppad_opt.world.sensor_rig import CAMERA_CHANNELS, BoxSet, LidarScan, build_rig
from tests.fixtures.named_scenes import (
    EGO_SPEED_MPS,
    FIXTURE_NAMESPACE,
    FIXTURE_SENSORS,
    FIXTURE_VERSION,
    LEAD_GAP_M,
    LEAD_SPEED_MPS,
    NUM_KEYFRAMES,
    TRAIN_SCENE,
    LaneFrame,
    ego_lane,
    export_named_scenes,
    named_scenes,
    straight_road_map,
)

LEAD, TRUCK, PEDESTRIAN = 0, 1, 2  # agent indices of ego_constant_speed_with_lead_car


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_named_scenes(tmp_path_factory.mktemp("export") / "nuscenes")


@pytest.fixture(scope="module")
def nusc(dataroot: Path) -> NuScenes:
    return NuScenes(FIXTURE_VERSION, str(dataroot), verbose=False)


def _scene_samples(nusc: NuScenes, name: str) -> list[dict]:
    scene = next(s for s in nusc.scene if s["name"] == name)
    out, token = [], scene["first_sample_token"]
    while token:
        out.append(nusc.get("sample", token))
        token = out[-1]["next"]
    return out


def _lead_ann(nusc: NuScenes, sample: dict) -> dict:
    anns = [nusc.get("sample_annotation", t) for t in sample["anns"]]
    return next(a for a in anns if a["category_name"] == "vehicle.car")


def test_layout_and_counts(dataroot: Path, nusc: NuScenes) -> None:
    assert sorted(p.name for p in (dataroot / FIXTURE_VERSION).iterdir()) == sorted(
        f"{t}.json" for t in TABLE_NAMES
    )
    assert len(nusc.scene) == 2 and len(nusc.sample) == 2 * NUM_KEYFRAMES
    assert len(nusc.sample_data) == len(nusc.ego_pose) == 2 * (NUM_KEYFRAMES * 8 - 1)
    assert len(nusc.log) == 2 and len(nusc.map) == 1 and nusc.map[0]["category"] == "semantic_prior"
    assert len(nusc.instance) == 3 + 10 and len(nusc.sample_annotation) == 13 * NUM_KEYFRAMES
    prov = json.loads((dataroot / PROVENANCE_FILE).read_text())
    assert prov["namespace"] == FIXTURE_NAMESPACE and prov["scene_names"] == [
        s.name for s in named_scenes()
    ]
    assert prov["counts"]["sample"] == len(nusc.sample)


def test_sensor_files_decode(dataroot: Path, nusc: NuScenes) -> None:
    for sd in nusc.sample_data[:: len(nusc.sample_data) // 17]:
        path = dataroot / sd["filename"]
        if sd["fileformat"] == "jpg":
            img = cv2.imread(str(path))
            assert img.shape == (FIXTURE_SENSORS.image_height, FIXTURE_SENSORS.image_width, 3)
            assert (sd["width"], sd["height"]) == (img.shape[1], img.shape[0])
        else:
            assert LidarPointCloud.from_file(str(path)).points.shape[0] == 4
    sample = nusc.sample[0]
    assert len(sample["data"]) == 7
    assert len({nusc.get("sample_data", t)["timestamp"] for t in sample["data"].values()}) == 1
    assert nusc.get("sample_data", sample["data"]["LIDAR_TOP"])["timestamp"] == sample["timestamp"]


def test_lidar_boxes_of_the_lead_car_scene(nusc: NuScenes) -> None:
    sample = _scene_samples(nusc, TRAIN_SCENE)[0]
    _, boxes, _ = nusc.get_sample_data(sample["data"]["LIDAR_TOP"])
    assert len(boxes) == 3
    lead = next(b for b in boxes if b.name == "vehicle.car")
    lidar = nusc.get(
        "calibrated_sensor",
        nusc.get("sample_data", sample["data"]["LIDAR_TOP"])["calibrated_sensor_token"],
    )
    # the lead car is 15 m straight ahead of the ego pose; LIDAR_TOP is x right, y forward
    in_ego = np.array([LEAD_GAP_M, 0.0, lead.wlh[2] / 2]) - lidar["translation"]
    expected = Quaternion(lidar["rotation"]).inverse.rotate(in_ego)
    assert lead.center == pytest.approx(expected, abs=1e-6)
    assert lead.center[:2] == pytest.approx([0.0, LEAD_GAP_M - lidar["translation"][0]], abs=0.05)


def test_lead_car_velocity_and_future(nusc: NuScenes) -> None:
    samples = _scene_samples(nusc, TRAIN_SCENE)
    frame = LaneFrame(ego_lane(straight_road_map()))
    ann = _lead_ann(nusc, samples[3])
    assert nusc.box_velocity(ann["token"]) == pytest.approx([*(LEAD_SPEED_MPS * frame.u), 0.0])
    helper = PredictHelper(nusc)
    future = helper.get_future_for_agent(ann["instance_token"], samples[0]["token"], 3, True)
    expected = [[0.0, LEAD_SPEED_MPS * 0.5 * k] for k in range(1, 7)]  # agent frame: y forward
    assert future == pytest.approx(np.array(expected), abs=1e-6)


def test_ego_lidar_advances_2_5_m_per_keyframe(nusc: NuScenes) -> None:
    positions = []
    for sample in _scene_samples(nusc, TRAIN_SCENE):
        sd = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        calib = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        positions.append(
            Quaternion(pose["rotation"]).rotate(calib["translation"]) + pose["translation"]
        )
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert steps == pytest.approx(np.full(NUM_KEYFRAMES - 1, EGO_SPEED_MPS * 0.5), abs=1e-9)


def test_sweeps_interpolate_boxes(nusc: NuScenes) -> None:
    scene = named_scenes()[0]
    sample = _scene_samples(nusc, TRAIN_SCENE)[1]
    sweep = nusc.get("sample_data", nusc.get("sample_data", sample["data"]["LIDAR_TOP"])["prev"])
    assert not sweep["is_key_frame"] and sweep["sample_token"] == sample["token"]
    step = round((sweep["timestamp"] - scene.t0_us) / 1e5)
    lead = next(b for b in nusc.get_boxes(sweep["token"]) if b.name == "vehicle.car")
    assert lead.center[:2] == pytest.approx(scene.agents.xy[LEAD, step], abs=1e-6)


def test_annotation_records(nusc: NuScenes) -> None:
    attributes = {a["token"]: a["name"] for a in nusc.attribute}
    for ann in nusc.sample_annotation:
        assert ann["num_lidar_pts"] > 0 and ann["num_radar_pts"] == 0
        assert ann["visibility_token"] in {"1", "2", "3", "4"}
        assert all(t in attributes for t in ann["attribute_tokens"])
    truck = [a for a in nusc.sample_annotation if a["category_name"] == "vehicle.truck"]
    assert {attributes[a["attribute_tokens"][0]] for a in truck} == {
        "vehicle.parked",
        "vehicle.moving",
    }
    for inst in nusc.instance:
        first = nusc.get("sample_annotation", inst["first_annotation_token"])
        assert first["prev"] == "" and inst["nbr_annotations"] == NUM_KEYFRAMES


def test_same_inputs_give_identical_files(dataroot: Path, tmp_path: Path) -> None:
    again = export_named_scenes(tmp_path / "again")
    files = sorted(p.relative_to(dataroot) for p in dataroot.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    for rel in files:
        assert (dataroot / rel).read_bytes() == (again / rel).read_bytes(), rel


class _FlatRenderer:
    """Flat grey images; raises on call number `fail_at` (never if None)."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.calls, self.fail_at = 0, fail_at

    def render(self, ego_xy: np.ndarray, ego_yaw: float, boxes: BoxSet) -> dict[str, np.ndarray]:
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("renderer crashed")
        shape = (FIXTURE_SENSORS.image_height, FIXTURE_SENSORS.image_width, 3)
        return {cam: np.full(shape, 128, np.uint8) for cam in CAMERA_CHANNELS}


class _GroundLidar:
    """A few ground points, 5 hits and full visibility on every box."""

    def scan(self, ego_xy: np.ndarray, ego_yaw: float, boxes: BoxSet) -> LidarScan:
        points = np.zeros((4, 5), np.float32)
        points[:, 2] = -1.84
        return LidarScan(points, np.full(len(boxes), 5), np.ones(len(boxes)))


def test_crash_leaves_nothing_behind(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="renderer crashed"):
        export_named_scenes(tmp_path / "nuscenes", _FlatRenderer(fail_at=3), _GroundLidar())
    assert list(tmp_path.iterdir()) == []


def test_existing_dataroot_needs_overwrite(tmp_path: Path) -> None:
    target = tmp_path / "nuscenes"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(FileExistsError):
        export_named_scenes(target, _FlatRenderer(), _GroundLidar())
    export_named_scenes(target, _FlatRenderer(), _GroundLidar(), overwrite=True)
    assert not (target / "old.txt").exists()
    assert (target / FIXTURE_VERSION / "sample.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nuscenes"]


@pytest.mark.parametrize(
    ("version", "duplicate", "match"),
    [("v2.0", False, "version"), (FIXTURE_VERSION, True, "duplicate")],
)
def test_inputs_are_validated(tmp_path: Path, version: str, duplicate: bool, match: str) -> None:
    scenes = named_scenes() * (2 if duplicate else 1)
    with pytest.raises(ValueError, match=match):
        export_dataroot(
            tmp_path / "a",
            version,
            straight_road_map(),
            scenes,
            build_rig(FIXTURE_SENSORS),
            FIXTURE_SENSORS,
            _FlatRenderer(),
            _GroundLidar(),
            "ns",
        )
    assert not (tmp_path / "a").exists()
