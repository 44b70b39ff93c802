"""`ppad world` dataroots through the real devkit: determinism, loaders, detection eval with
the ground truth submitted as predictions, and cameras that show agents where boxes project."""

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from nuscenes.can_bus.can_bus_api import NuScenesCanBus
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.detection.evaluate import DetectionEval
from nuscenes.eval.detection.utils import category_to_detection_name
from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.geometry_utils import view_points

from ppad_opt.world.box_classes import class_color
from ppad_opt.world.generate import generate_world
from ppad_opt.world.presets import TINY


def _digest(root: Path) -> dict[str, str]:
    """sha256 of every file under a dataroot, by relative path."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def nusc(tiny_world: Path) -> NuScenes:
    return NuScenes(TINY.version, str(tiny_world), verbose=False)


def test_same_seed_is_byte_identical_and_other_seed_differs(tiny_world: Path, tmp_path: Path):
    again = generate_world(TINY, 0, tmp_path / "again", progress=False).dataroot
    other = generate_world(TINY, 1, tmp_path / "other", progress=False).dataroot
    ref = _digest(tiny_world)
    assert _digest(again) == ref
    assert any(name.endswith(".jpg") for name in ref) and any(n.endswith(".json") for n in ref)
    diff = _digest(other)
    table = f"{TINY.version}/sample_annotation.json"
    assert diff[table] != ref[table]
    front = sorted(n for n in ref if "/CAM_FRONT/" in n)
    assert [diff.get(n) for n in front] != [ref[n] for n in front]


def test_devkit_loaders_read_every_table_map_and_can_file(tiny_world: Path, nusc: NuScenes):
    assert len(nusc.scene) == TINY.num_train_scenes + TINY.num_val_scenes
    expected = int(TINY.scene_duration_s / (TINY.sim_dt_s * TINY.keyframe_every))
    assert all(s["nbr_samples"] == expected for s in nusc.scene)
    nmap = NuScenesMap(str(tiny_world), TINY.location)
    assert nmap.lane and nmap.lane_connector and nmap.ped_crossing and nmap.road_divider
    can = NuScenesCanBus(dataroot=str(tiny_world))
    for scene in nusc.scene:
        pose = can.get_messages(scene["name"], "pose")
        utime = np.array([m["utime"] for m in pose])
        assert np.allclose(np.diff(utime), 20_000)  # 50 Hz
        first = nusc.get("sample", scene["first_sample_token"])
        ego = nusc.get(
            "ego_pose", nusc.get("sample_data", first["data"]["LIDAR_TOP"])["ego_pose_token"]
        )
        k = int(np.searchsorted(utime, first["timestamp"]))
        assert utime[k] == first["timestamp"]
        assert np.allclose(pose[k]["pos"][:2], ego["translation"][:2], atol=1e-6)


def test_ground_truth_as_predictions_scores_one(tiny_world: Path, nusc: NuScenes, tmp_path: Path):
    """The devkit's detection evaluation on the val split, GT boxes submitted as predictions."""
    split = "mini_val"
    val_scenes = {s["token"] for s in nusc.scene if s["name"] in _split_names(split)}
    results: dict[str, list[dict]] = {}
    for sample in nusc.sample:
        if sample["scene_token"] not in val_scenes:
            continue
        boxes = results.setdefault(sample["token"], [])
        for token in sample["anns"]:
            ann = nusc.get("sample_annotation", token)
            name = category_to_detection_name(ann["category_name"])
            if name is None or ann["num_lidar_pts"] + ann["num_radar_pts"] == 0:
                continue  # the evaluation drops such GT boxes; a prediction there is a FP
            attrs = [nusc.get("attribute", a)["name"] for a in ann["attribute_tokens"]]
            boxes.append({
                "sample_token": sample["token"],
                "translation": ann["translation"],
                "size": ann["size"],
                "rotation": ann["rotation"],
                "velocity": list(nusc.box_velocity(token)[:2]),
                "detection_name": name,
                "detection_score": 1.0,
                "attribute_name": attrs[0] if attrs else "",
            })  # fmt: skip
    meta = {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False,
            "use_external": False}  # fmt: skip
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"meta": meta, "results": results}))
    ev = DetectionEval(
        nusc, config_factory("detection_cvpr_2019"), str(path), split, str(tmp_path / "eval"),
        verbose=False,
    )  # fmt: skip
    metrics = ev.main(plot_examples=0, render_curves=False)
    assert metrics["mean_ap"] == pytest.approx(1.0, abs=1e-9)
    assert metrics["nd_score"] == pytest.approx(1.0, abs=1e-9)
    assert set(metrics["mean_dist_aps"]) == {
        "car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian", "motorcycle",
        "bicycle", "traffic_cone", "barrier",
    }  # fmt: skip


def _split_names(split: str) -> set[str]:
    from nuscenes.utils.splits import create_splits_scenes

    return set(create_splits_scenes()[split])


def _hue(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr.reshape(-1, 1, 3).astype(np.uint8), cv2.COLOR_BGR2HSV)[:, 0]


def test_camera_shows_each_agent_where_its_box_projects(tiny_world: Path, nusc: NuScenes):
    """Project fully visible boxes with the devkit's calibration; the pixels around each
    projected centre carry the class colour (hue; shading only changes brightness)."""
    checked = matched = 0
    for sample in nusc.sample:
        for channel in ("CAM_FRONT", "CAM_BACK", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT"):
            sd_token = sample["data"][channel]
            path, boxes, k = nusc.get_sample_data(sd_token)
            image = cv2.imread(path)
            h, w = image.shape[:2]
            for box in boxes:
                ann = nusc.get("sample_annotation", box.token)
                depth = float(box.center[2])
                if (
                    ann["visibility_token"] != "4"
                    or ann["num_lidar_pts"] < 20
                    or not 4 < depth < 25
                ):
                    continue
                u, v = view_points(box.center[:, None], k, normalize=True)[:2, 0]
                if not (3 <= u < w - 3 and 3 <= v < h - 3):
                    continue
                patch = image[int(v) - 2 : int(v) + 3, int(u) - 2 : int(u) + 3]
                want = _hue(class_color(ann["category_name"]))[0]
                hsv = _hue(patch)
                dh = np.abs(hsv[:, 0].astype(int) - int(want[0]))
                dh = np.minimum(dh, 180 - dh)
                checked += 1
                matched += bool(np.any((dh <= 6) & (hsv[:, 1] > 60)))
    assert checked >= 10
    assert matched / checked >= 0.8
