"""A hand-built nuScenes dataroot for the data-pipeline tests (independent of ppad_opt.world).

Map `boston-seaport`: an east-west road (y 193..207 m, x 100..400 m) with two eastbound lanes
(y 193..196.5, 196.5..200; lane divider at 196.5), one westbound lane (200..207; road divider
at 200), a side road going north at x 170..184 and a zebra crossing at x 190..194.
Ego: drives east along y = 198.25 at `EGO_SPEED` m/s, yaw 0, LIDAR_TOP with an ideal
calibration (yaw -90 deg, so planning x = ego right, y = ego forward).
Agents (global frame): `lead` car 15 m ahead at 4 m/s; `parked` truck; `walker` pedestrian
crossing northwards at 1.2 m/s; `gappy` car at 5 m/s, 8 m behind in the other lane and NOT
annotated on keyframe GAP_KEYFRAME; `cone` annotated on keyframe 0 only (NaN velocity);
`dog` (animal, outside the 10 classes).
Scenes: scene-0061 and scene-0553 (mini_train, CAN bus), scene-0103 (mini_val, CAN bus) and
scene-0161 (CAN-blacklisted: no CAN files).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ppad_opt.geometry import yaw_to_quaternion
from ppad_opt.types import CAMERA_CHANNELS

VERSION = "v1.0-mini"
LOCATION = "boston-seaport"
EGO_SPEED = 5.0
LEAD_SPEED = 4.0
EGO_Y = 198.25
EGO_X0 = 150.0
KEYFRAMES = 10
GAP_KEYFRAME = 3
T0_US = 1_533_151_603_547_590
CAMERAS = CAMERA_CHANNELS
IMAGE_W, IMAGE_H = 32, 18
IMAGE_FILE, LIDAR_FILE, MASK_FILE = "samples/image.jpg", "samples/lidar.pcd.bin", "maps/mask.png"
LIDAR_T = (0.94, 0.0, 1.84)
LIDAR_Q = (float(np.cos(-np.pi / 4)), 0.0, 0.0, float(np.sin(-np.pi / 4)))  # yaw -90 deg
# Camera i looks along ego yaw CAM_YAW[i]; camera frame z forward, x right, y down.
CAM_YAW = (0.0, -np.pi / 3, np.pi / 3, np.pi, 2 * np.pi / 3, -2 * np.pi / 3)
SCENES = ("scene-0061", "scene-0553", "scene-0103", "scene-0161")
CATEGORIES = (
    "human.pedestrian.adult",
    "vehicle.car",
    "vehicle.truck",
    "animal",
    "movable_object.trafficcone",
)
ATTRIBUTES = ("vehicle.moving", "vehicle.parked", "pedestrian.moving")


def tok(*parts: object) -> str:
    return hashlib.md5("/".join(map(str, parts)).encode()).hexdigest()


def _cam_rotation(yaw: float) -> list[float]:
    """wxyz of ego_from_camera for a camera looking along ego yaw `yaw`."""
    base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # cam -> ego, yaw 0
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ base
    from ppad_opt.geometry import matrix_to_quaternion

    return [float(v) for v in matrix_to_quaternion(R)]


def _map_json() -> dict[str, Any]:
    nodes: list[dict[str, Any]] = []
    m: dict[str, Any] = {k: [] for k in (
        "polygon", "line", "drivable_area", "road_segment", "road_block", "lane", "ped_crossing",
        "walkway", "stop_line", "carpark_area", "road_divider", "lane_divider", "traffic_light",
        "lane_connector",
    )}  # fmt: skip
    m.update(version="1.3", canvas_edge=[2979.5, 2118.1], arcline_path_3={}, connectivity={})

    def node(x: float, y: float) -> str:
        t = tok("node", len(nodes))
        nodes.append({"token": t, "x": float(x), "y": float(y)})
        return t

    def polygon(x0: float, y0: float, x1: float, y1: float) -> str:
        t = tok("polygon", len(m["polygon"]))
        ring = [node(x0, y0), node(x1, y0), node(x1, y1), node(x0, y1)]
        m["polygon"].append({"token": t, "exterior_node_tokens": ring, "holes": []})
        return t

    def line(x0: float, y0: float, x1: float, y1: float) -> str:
        t = tok("line", len(m["line"]))
        n = int(np.ceil(np.hypot(x1 - x0, y1 - y0) / 2.0)) + 1  # nodes <= 2 m apart
        pts = [
            node(x, y) for x, y in zip(np.linspace(x0, x1, n), np.linspace(y0, y1, n), strict=True)
        ]
        m["line"].append({"token": t, "node_tokens": pts})
        return t

    for i, box in enumerate([(100, 193, 400, 207), (170, 207, 184, 300)]):
        m["road_segment"].append(
            {"token": tok("rs", i), "polygon_token": polygon(*box), "is_intersection": False,
             "drivable_area_token": ""}
        )  # fmt: skip
    for i, (y0, y1) in enumerate([(193, 196.5), (196.5, 200), (200, 207)]):
        m["lane"].append(
            {"token": tok("lane", i), "polygon_token": polygon(100, y0, 400, y1),
             "lane_type": "CAR", "from_edge_line_token": "", "to_edge_line_token": "",
             "left_lane_divider_segments": [], "right_lane_divider_segments": []}
        )  # fmt: skip
    m["drivable_area"].append(
        {"token": tok("da"), "polygon_tokens": [m["road_segment"][0]["polygon_token"]]}
    )
    m["lane_divider"].append(
        {
            "token": tok("ld"),
            "line_token": line(100, 196.5, 400, 196.5),
            "lane_divider_segments": [],
        }
    )
    m["road_divider"].append(
        {"token": tok("rd"), "line_token": line(100, 200, 400, 200), "road_segment_token": ""}
    )
    m["ped_crossing"].append(
        {"token": tok("pc"), "polygon_token": polygon(190, 193, 194, 207), "road_segment_token": ""}
    )
    m["node"] = nodes
    return m


def _agent_states(
    k: int, t_s: float
) -> list[tuple[str, str, list[float], float, list[float], str]]:
    """(name, category, centre xyz, yaw, wlh, attribute) of the agents annotated on keyframe k."""
    ego_x = EGO_X0 + EGO_SPEED * t_s
    out = [
        ("lead", "vehicle.car", [EGO_X0 + 15 + LEAD_SPEED * t_s, EGO_Y, 0.8], 0.0,
         [1.9, 4.6, 1.7], "vehicle.moving"),
        ("parked", "vehicle.truck", [200.0, 194.5, 1.5], 0.0, [2.5, 7.0, 3.0], "vehicle.parked"),
        ("walker", "human.pedestrian.adult", [192.0, 190.0 + 1.2 * t_s, 0.9], np.pi / 2,
         [0.7, 0.7, 1.8], "pedestrian.moving"),
        ("dog", "animal", [ego_x + 5, 210.0, 0.3], 0.0, [0.3, 0.8, 0.5], ""),
    ]  # fmt: skip
    if k == 0:  # a single annotation: the devkit's box_velocity is NaN
        out.append(
            ("cone", "movable_object.trafficcone", [160.0, 192.0, 0.4], 0.0, [0.4, 0.4, 0.8], "")
        )
    if k != GAP_KEYFRAME:
        out.append(("gappy", "vehicle.car", [EGO_X0 - 8 + EGO_SPEED * t_s, 194.75, 0.8], 0.0,
                    [1.9, 4.6, 1.7], "vehicle.moving"))  # fmt: skip
    return out


def write_tiny_dataroot(root: Path, scenes: tuple[str, ...] = SCENES) -> Path:
    """Write the dataroot described in the module docstring under `root`; returns `root`."""
    tables: dict[str, list[dict[str, Any]]] = {k: [] for k in (
        "category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
        "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map",
    )}  # fmt: skip
    tables["category"] = [
        {"token": tok("cat", c), "name": c, "description": ""} for c in CATEGORIES
    ]
    tables["attribute"] = [
        {"token": tok("attr", a), "name": a, "description": ""} for a in ATTRIBUTES
    ]
    tables["visibility"] = [
        {"token": str(i + 1), "level": lvl, "description": ""}
        for i, lvl in enumerate(("v0-40", "v40-60", "v60-80", "v80-100"))
    ]
    channels = ("LIDAR_TOP", *CAMERAS)
    for ch in channels:
        tables["sensor"].append(
            {
                "token": tok("sensor", ch),
                "channel": ch,
                "modality": "lidar" if ch == "LIDAR_TOP" else "camera",
            }
        )
    K = [[8.0, 0.0, 16.0], [0.0, 8.0, 9.0], [0.0, 0.0, 1.0]]
    for i, ch in enumerate(channels):
        lidar = ch == "LIDAR_TOP"
        tables["calibrated_sensor"].append({
            "token": tok("cs", ch), "sensor_token": tok("sensor", ch),
            "translation": list(LIDAR_T) if lidar else [1.0, 0.0, 1.5],
            "rotation": list(LIDAR_Q) if lidar else _cam_rotation(CAM_YAW[i - 1]),
            "camera_intrinsic": [] if lidar else K,
        })  # fmt: skip
    (root / "samples").mkdir(parents=True, exist_ok=True)
    (root / "maps" / "expansion").mkdir(parents=True, exist_ok=True)
    (root / "can_bus").mkdir(exist_ok=True)
    (root / "maps" / "expansion" / f"{LOCATION}.json").write_text(json.dumps(_map_json()))
    cv2.imwrite(str(root / MASK_FILE), np.zeros((10, 10), np.uint8))
    image = np.full((IMAGE_H, IMAGE_W, 3), (0, 64, 255), np.uint8)  # BGR: orange
    cv2.imwrite(str(root / IMAGE_FILE), image)

    for s_i, name in enumerate(scenes):
        log, t0 = tok("log", name), T0_US + s_i * 100_000_000
        tables["log"].append({"token": log, "logfile": name, "vehicle": "n015",
                              "date_captured": "2018-08-01", "location": LOCATION})  # fmt: skip
        sample_tokens = [tok("sample", name, k) for k in range(KEYFRAMES)]
        tables["scene"].append({
            "token": tok("scene", name), "name": name, "description": "tiny", "log_token": log,
            "nbr_samples": KEYFRAMES, "first_sample_token": sample_tokens[0],
            "last_sample_token": sample_tokens[-1],
        })  # fmt: skip
        prev_ann: dict[str, str] = {}
        for k, st in enumerate(sample_tokens):
            t_us = t0 + k * 500_000
            tables["sample"].append({
                "token": st, "timestamp": t_us, "scene_token": tok("scene", name),
                "prev": sample_tokens[k - 1] if k else "",
                "next": sample_tokens[k + 1] if k + 1 < KEYFRAMES else "",
            })  # fmt: skip
            for c_i, ch in enumerate(channels):
                ts = t_us + 10_000 * c_i  # each camera fires a bit later, with its own ego pose
                ep = tok("ep", name, k, ch)
                x = EGO_X0 + EGO_SPEED * (ts - t0) * 1e-6
                tables["ego_pose"].append({"token": ep, "timestamp": ts,
                                           "translation": [x, EGO_Y, 0.0],
                                           "rotation": [1.0, 0.0, 0.0, 0.0]})  # fmt: skip
                tables["sample_data"].append({
                    "token": tok("sd", name, k, ch), "sample_token": st, "ego_pose_token": ep,
                    "calibrated_sensor_token": tok("cs", ch), "timestamp": ts,
                    "fileformat": "pcd" if ch == "LIDAR_TOP" else "jpg", "is_key_frame": True,
                    "height": 0 if ch == "LIDAR_TOP" else IMAGE_H,
                    "width": 0 if ch == "LIDAR_TOP" else IMAGE_W,
                    "filename": LIDAR_FILE if ch == "LIDAR_TOP" else IMAGE_FILE,
                    "prev": tok("sd", name, k - 1, ch) if k else "",
                    "next": tok("sd", name, k + 1, ch) if k + 1 < KEYFRAMES else "",
                })  # fmt: skip
            for a_name, cat, center, yaw, wlh, attr in _agent_states(k, k * 0.5):
                inst = tok("inst", name, a_name)
                at = tok("ann", name, a_name, k)
                if a_name in prev_ann:
                    prev_rec = next(
                        r for r in tables["sample_annotation"] if r["token"] == prev_ann[a_name]
                    )
                    prev_rec["next"] = at
                tables["sample_annotation"].append({
                    "token": at, "sample_token": st, "instance_token": inst,
                    "translation": center, "size": wlh,
                    "rotation": [float(v) for v in yaw_to_quaternion(np.float64(yaw))],
                    "attribute_tokens": [tok("attr", attr)] if attr else [],
                    "visibility_token": "4", "num_lidar_pts": 10, "num_radar_pts": 0,
                    "prev": prev_ann.get(a_name, ""), "next": "",
                })  # fmt: skip
                prev_ann[a_name] = at
                if not any(r["token"] == inst for r in tables["instance"]):
                    tables["instance"].append({"token": inst, "category_token": tok("cat", cat),
                                               "nbr_annotations": 0, "first_annotation_token": at,
                                               "last_annotation_token": ""})  # fmt: skip
        if name != "scene-0161":
            _write_can(root, name, t0)
    (root / LIDAR_FILE).write_bytes(np.zeros((4, 5), np.float32).tobytes())
    logs = [r["token"] for r in tables["log"]]
    tables["map"] = [
        {
            "token": tok("map"),
            "filename": MASK_FILE,
            "category": "semantic_prior",
            "log_tokens": logs,
        }
    ]
    (root / VERSION).mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():
        (root / VERSION / f"{name}.json").write_text(json.dumps(rows))
    return root


def _write_can(root: Path, name: str, t0: int) -> None:
    """CAN `pose` at 50 Hz and `steeranglefeedback` at 100 Hz from 1 s before the scene."""
    pose = []
    for i in range(-50, 50 * (KEYFRAMES // 2 + 1)):
        u = t0 + i * 20_000
        x = EGO_X0 + EGO_SPEED * (u - t0) * 1e-6
        pose.append({"utime": u, "pos": [x, EGO_Y, 0.0], "orientation": [1.0, 0.0, 0.0, 0.0],
                     "vel": [EGO_SPEED, 0.0, 0.0], "accel": [0.0, 0.0, 9.81],
                     "rotation_rate": [0.0, 0.0, 0.0]})  # fmt: skip
    steer = [
        {"utime": t0 + i * 10_000, "value": 0.0} for i in range(-100, 100 * (KEYFRAMES // 2 + 1))
    ]
    (root / "can_bus" / f"{name}_pose.json").write_text(json.dumps(pose))
    (root / "can_bus" / f"{name}_steeranglefeedback.json").write_text(json.dumps(steer))
