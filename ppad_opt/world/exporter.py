"""Write a procedural world (road map + simulated scenes) as a genuine nuScenes dataroot.

Layout of `<out_dir>` (the dataroot, built in a temporary sibling and renamed into place only
when everything is written, so a crash leaves nothing that looks valid):

    <version>/{category,attribute,visibility,instance,sensor,calibrated_sensor,ego_pose,log,
               scene,sample,sample_data,sample_annotation,map}.json
    maps/expansion/<location>.json, maps/<map token>.png      (export_map)
    can_bus/scene-NNNN_{pose,steeranglefeedback,vehicle_monitor,ms_imu,route}.json
    samples/CAM_*/<logfile>__CAM_*__<t>.jpg, samples/LIDAR_TOP/...pcd.bin, sweeps/LIDAR_TOP/...
    ppad_world.json                                           (provenance: namespace, counts)

Record conventions are in `export_tables`; sensor files are whatever the renderer (BGR images,
JPEG-encoded at `SensorConfig.jpeg_quality`) and LiDAR ((N, 5) float32 LIDAR_TOP points)
return for the ego pose and the present agents' boxes at that simulation step.
"""

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
from tqdm import tqdm

from ppad_opt.atomic import atomic_directory, atomic_write_json
from ppad_opt.world.export_can import write_can_bus
from ppad_opt.world.export_map import write_map
from ppad_opt.world.export_tables import (
    TABLE_NAMES,
    KeyframeObservation,
    box_set,
    log_identity,
    map_table,
    scene_tables,
    sensor_filename,
    static_tables,
    sweep_steps,
    validate_scene,
)
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.scene_log import SceneLog
from ppad_opt.world.sensor_rig import BoxSet, LidarScan, SensorRig
from ppad_opt.world.world_config import SensorConfig

__all__ = ["PROVENANCE_FILE", "SUPPORTED_VERSIONS", "encode_jpeg", "export_dataroot"]

SUPPORTED_VERSIONS: tuple[str, ...] = ("v1.0-mini", "v1.0-trainval")
PROVENANCE_FILE = "ppad_world.json"
PROVENANCE_FORMAT = 1
_SCENE_NAME = re.compile(r"^scene-\d{4}$")


class Renderer(Protocol):
    """`CameraRenderer`: ego pose (x, y [m], yaw [rad]) + boxes -> channel: (H, W, 3) BGR."""

    def render(
        self, ego_xy: np.ndarray, ego_yaw: float, boxes: BoxSet
    ) -> dict[str, np.ndarray]: ...


class Lidar(Protocol):
    """`LidarSimulator`: ego pose + boxes -> one sweep (LIDAR_TOP points, hits per box)."""

    def scan(self, ego_xy: np.ndarray, ego_yaw: float, boxes: BoxSet) -> LidarScan: ...


def _validate(
    version: str, road_map: RoadMap, scenes: Sequence[SceneLog], sensor_cfg: SensorConfig
) -> None:
    if version not in SUPPORTED_VERSIONS:
        raise ValueError(f"version: expected one of {SUPPORTED_VERSIONS}, got {version!r}")
    if not scenes:
        raise ValueError("export_dataroot: no scenes to export")
    names = [s.name for s in scenes]
    if len(set(names)) != len(names):
        raise ValueError(f"export_dataroot: duplicate scene names in {names}")
    for s in scenes:
        if not _SCENE_NAME.match(s.name):
            raise ValueError(f"scene name must look like 'scene-0123', got {s.name!r}")
        if s.location != road_map.location:
            raise ValueError(
                f"{s.name}: location {s.location!r} differs from the road map's "
                f"{road_map.location!r}"
            )
        if s.num_steps < 1 or s.keyframe_every < 1:
            raise ValueError(f"{s.name}: needs >= 1 step and keyframe_every >= 1")
        sweep_steps(s, sensor_cfg.lidar_sweeps_per_keyframe)  # raises on a bad sweep count
        validate_scene(s)


def encode_jpeg(image: np.ndarray, channel: str, cfg: SensorConfig) -> bytes:
    """The JPEG file of one (H, W, 3) uint8 BGR camera image at `cfg.jpeg_quality`."""
    shape = (cfg.image_height, cfg.image_width, 3)
    if image.shape != shape or image.dtype != np.uint8:
        raise ValueError(
            f"{channel}: renderer returned {image.dtype}{image.shape}, expected uint8{shape}"
        )
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
    if not ok:
        raise RuntimeError(f"{channel}: JPEG encoding failed")
    return buf.tobytes()


def _pcd_bin(scan: LidarScan, n_boxes: int) -> bytes:
    pts = np.asarray(scan.points)
    if pts.ndim != 2 or pts.shape[1] != 5:
        raise ValueError(f"LIDAR_TOP: scan points must be (N, 5), got {pts.shape}")
    if len(scan.hits_per_box) != n_boxes or len(scan.visible_fraction) != n_boxes:
        raise ValueError(
            f"LIDAR_TOP: scan reports {len(scan.hits_per_box)} boxes, the BoxSet has {n_boxes}"
        )
    return np.ascontiguousarray(pts, dtype=np.float32).tobytes()


def _capture_scene(
    root: Path,
    scene: SceneLog,
    rig: SensorRig,
    cfg: SensorConfig,
    renderer: Renderer,
    lidar: Lidar,
    sweeps: list[int],
    bar: Any,
) -> list[KeyframeObservation]:
    """Render / scan every keyframe and sweep of a scene into root; keyframe observations.

    Sensor files are written plainly: the enclosing atomic_directory makes the whole
    dataroot appear at once, so per-file fsyncs would only cost time.
    """
    logfile, _ = log_identity(scene)
    keys = {int(k) for k in scene.keyframe_steps}
    channels = [cam.channel for cam in rig.cameras]
    observations = []
    for step in sorted(keys | set(sweeps)):
        is_key = step in keys
        ego_xy, ego_yaw = scene.ego.xy[step], float(scene.ego.yaw[step])
        boxes = box_set(scene, step)
        ts = scene.timestamp_us(step)
        files: dict[str, bytes] = {}
        if is_key:
            images = renderer.render(ego_xy, ego_yaw, boxes)
            missing = sorted(set(channels) - set(images))
            if missing:
                raise ValueError(f"{scene.name} step {step}: renderer returned no {missing}")
            for channel in channels:
                files[sensor_filename(logfile, channel, ts, True)] = encode_jpeg(
                    images[channel], channel, cfg
                )
        scan = lidar.scan(ego_xy, ego_yaw, boxes)
        files[sensor_filename(logfile, "LIDAR_TOP", ts, is_key)] = _pcd_bin(scan, len(boxes))
        for rel, data in files.items():
            path = root / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        if is_key:
            observations.append(
                KeyframeObservation(
                    agent_ids=np.asarray(boxes.instance_id),
                    hits_per_box=np.asarray(scan.hits_per_box),
                    visible_fraction=np.asarray(scan.visible_fraction),
                )
            )
            bar.update(1)
    return observations


def export_dataroot(
    out_dir: Path,
    version: str,
    road_map: RoadMap,
    scenes: Sequence[SceneLog],
    rig: SensorRig,
    sensor_cfg: SensorConfig,
    renderer: Renderer,
    lidar: Lidar,
    namespace: str,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Export `scenes` on `road_map` as the nuScenes dataroot `out_dir`; returns `out_dir`.

    version: 'v1.0-mini' or 'v1.0-trainval' (the table folder; pick scene names with
    `scene_names.pick_scene_names` so the devkit splits see them); namespace: seeds every
    token (use one per world, e.g. preset + seed). `out_dir` must not exist unless
    `overwrite`, which replaces it only once the new dataroot is complete. The output is a
    pure function of the inputs (byte-identical tables for identical inputs). tqdm shows
    progress over keyframe samples when `progress`.
    """
    _validate(version, road_map, scenes, sensor_cfg)
    tables: dict[str, list[dict[str, Any]]] = {name: [] for name in TABLE_NAMES}
    for name, records in static_tables().items():
        tables[name] = records
    total = sum(len(s.keyframe_steps) for s in scenes)
    out_dir = Path(out_dir)
    with (
        atomic_directory(out_dir, overwrite=overwrite) as root,
        tqdm(total=total, disable=not progress, desc="export", unit="sample") as bar,
    ):
        for scene in scenes:
            sweeps = sweep_steps(scene, sensor_cfg.lidar_sweeps_per_keyframe)
            obs = _capture_scene(root, scene, rig, sensor_cfg, renderer, lidar, sweeps, bar)
            for name, records in scene_tables(namespace, scene, rig, obs, sweeps).items():
                tables[name] += records
            write_can_bus(root, scene)
        tables["map"] = map_table(namespace, road_map.location, [r["token"] for r in tables["log"]])
        write_map(root, road_map, namespace, tables["map"][0]["token"])
        for name in TABLE_NAMES:
            atomic_write_json(root / version / f"{name}.json", tables[name])
        provenance = {
            "format": "ppad_world",
            "format_version": PROVENANCE_FORMAT,
            "namespace": namespace,
            "version": version,
            "location": road_map.location,
            "scene_names": [s.name for s in scenes],
            "counts": {name: len(tables[name]) for name in TABLE_NAMES},
            "sensors": {
                "image_width": sensor_cfg.image_width,
                "image_height": sensor_cfg.image_height,
                "jpeg_quality": sensor_cfg.jpeg_quality,
                "lidar_sweeps_per_keyframe": sensor_cfg.lidar_sweeps_per_keyframe,
            },
        }
        atomic_write_json(root / PROVENANCE_FILE, provenance, indent=2)
    return out_dir
