"""`ppad convert`: a nuScenes dataroot -> one SampleRecord per keyframe -> a cache directory.

Uses only nuscenes-devkit (`NuScenes`, `NuScenesMap`, `NuScenesCanBus`) and shapely
(../shared/design/DATA.md §2). Per scene the devkit records are read once into arrays (LiDAR
poses, annotations, CAN messages); per keyframe they are moved into its planning frame
(LiDAR_TOP of that keyframe: x right, y forward, z up, metres).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from nuscenes.can_bus.can_bus_api import NuScenesCanBus
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.splits import create_splits_scenes
from tqdm import tqdm

from ppad_opt.atomic import atomic_directory
from ppad_opt.data import agents as ag
from ppad_opt.data import ego
from ppad_opt.data.cache import CacheWriter
from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.data.dataroot import DatarootError, has_can_bus, open_dataroot
from ppad_opt.data.map_vectors import MapGeometry
from ppad_opt.geometry import invert_rigid, rigid_transform
from ppad_opt.types import CameraInfo, SampleRecord

__all__ = ["ConvertStats", "convert", "convert_scene", "scene_names_of_split"]


@dataclass(frozen=True)
class ConvertStats:
    """What a conversion produced and how long it took.

    seconds: wall time of the whole conversion, loading included; samples_per_s = samples /
    seconds; load_seconds: the part spent opening the devkit tables and building the map
    geometry; convert_samples_per_s = samples / (seconds - load_seconds), the per-keyframe rate.
    """

    samples: int
    scenes: int
    agents: int
    map_vectors: int
    seconds: float
    samples_per_s: float
    load_seconds: float
    convert_samples_per_s: float


def scene_names_of_split(split: str) -> list[str]:
    """Scene names of a devkit split (`train`, `val`, `mini_train`, ...); ValueError if unknown."""
    splits = create_splits_scenes()
    if split not in splits:
        raise ValueError(f"unknown split {split!r}; the devkit's splits are {sorted(splits)}")
    return list(splits[split])


def _sensor_poses(
    nusc: NuScenes, sds: list[dict[str, Any]]
) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """(K, 4, 4) ego_from_sensor, (K, 4, 4) global_from_ego and the calibrated_sensor
    records of K sample_data records (one batched quaternion conversion each)."""
    cs = [nusc.get("calibrated_sensor", sd["calibrated_sensor_token"]) for sd in sds]
    poses = [nusc.get("ego_pose", sd["ego_pose_token"]) for sd in sds]

    def rigid(records: list[dict[str, Any]]) -> np.ndarray:
        q = np.array([r["rotation"] for r in records], dtype=np.float64).reshape(-1, 4)
        t = np.array([r["translation"] for r in records], dtype=np.float64).reshape(-1, 3)
        return np.asarray(rigid_transform(q, t))

    return rigid(cs), rigid(poses), cs


def _cameras(
    nusc: NuScenes,
    samples: list[dict[str, Any]],
    lidar_from_global: np.ndarray,
    cfg: ConvertConfig,
) -> list[tuple[CameraInfo, ...]]:
    """The cameras of each sample; sensor_to_lidar uses each image's own ego_pose.

    lidar_from_global: (n, 4, 4) of the n samples.
    """
    sds = []
    for sample in samples:
        for channel in cfg.cameras:
            if channel not in sample["data"]:
                raise DatarootError(f"sample {sample['token']} has no {channel} keyframe image")
            sds.append(nusc.get("sample_data", sample["data"][channel]))
    ego_from_cam, global_from_ego, cs = _sensor_poses(nusc, sds)
    c = len(cfg.cameras)
    lidar_from_cam = np.repeat(lidar_from_global, c, axis=0) @ global_from_ego @ ego_from_cam
    out = []
    for i in range(len(samples)):
        out.append(
            tuple(
                CameraInfo(
                    channel=channel,
                    image_path=sds[j]["filename"],
                    intrinsics=np.asarray(cs[j]["camera_intrinsic"], np.float64).reshape(3, 3),
                    sensor_to_lidar=lidar_from_cam[j],
                    width=int(sds[j]["width"]),
                    height=int(sds[j]["height"]),
                    timestamp_us=int(sds[j]["timestamp"]),
                )
                for j, channel in ((i * c + k, ch) for k, ch in enumerate(cfg.cameras))
            )
        )
    return out


def _keyframes(nusc: NuScenes, scene: dict[str, Any]) -> list[dict[str, Any]]:
    samples, token = [], scene["first_sample_token"]
    while token:
        sample = nusc.get("sample", token)
        samples.append(sample)
        token = sample["next"]
    return samples


def convert_scene(
    nusc: NuScenes,
    scene: dict[str, Any],
    geometry: MapGeometry,
    can_bus: NuScenesCanBus | None,
    cfg: ConvertConfig,
) -> list[SampleRecord]:
    """SampleRecords of every keyframe of `scene` (a devkit scene record), in order."""
    samples = _keyframes(nusc, scene)
    tokens = [s["token"] for s in samples]
    location = nusc.get("log", scene["log_token"])["location"]
    times_us = np.array([s["timestamp"] for s in samples], dtype=np.int64)
    times_s = times_us * 1e-6
    n = len(samples)
    lidar_sds = [nusc.get("sample_data", s["data"]["LIDAR_TOP"]) for s in samples]
    L2E, E2G, _ = _sensor_poses(nusc, lidar_sds)
    ego_poses = [nusc.get("ego_pose", sd["ego_pose_token"]) for sd in lidar_sds]
    G_L = E2G @ L2E  # (n, 4, 4) global_from_lidar
    L_G = np.asarray(invert_rigid(G_L))  # (n, 4, 4) lidar_from_global
    cameras = _cameras(nusc, samples, L_G, cfg)
    anns = ag.SceneAnnotations.from_nusc(nusc, tokens, cfg.max_velocity_time_diff_s)
    track = None
    if can_bus is not None and has_can_bus(scene["name"]):
        track = ego.CanTrack.from_messages(
            can_bus.get_messages(scene["name"], "pose", print_warnings=False),
            can_bus.get_messages(scene["name"], "steeranglefeedback", print_warnings=False),
        )
    dt_s = float(np.median(np.diff(times_s))) if n > 1 else 0.5  # keyframe spacing [s]
    records = []
    for k, sample in enumerate(samples):
        future = ego.ego_future(
            L_G[k], G_L[k + 1 : k + 1 + cfg.future_steps], cfg.future_steps, dt_s
        )
        past = ego.ego_past(L_G[k], G_L[max(0, k - cfg.past_steps) : k], cfg.past_steps, dt_s)
        t_us = int(times_us[k])
        state = None
        pose_index = None
        if track is not None:
            state = ego.ego_state_from_can(track, t_us, L2E[k], cfg)
            pose_index = track.pose_index(t_us)
        if state is None:
            first = max(0, k - 2)
            poses = ego.lidar_poses_2d(L_G[k], G_L[first : k + 1])
            state = ego.ego_state_from_poses(poses, times_s[first : k + 1], cfg)
        rows = anns.rows_of_keyframe[k]
        records.append(
            SampleRecord(
                sample_token=sample["token"],
                scene_token=scene["token"],
                scene_name=scene["name"],
                location=location,
                timestamp_us=t_us,
                frame_index=k,
                prev_token=sample["prev"],
                next_token=sample["next"],
                lidar_to_ego=L2E[k],
                ego_to_global=E2G[k],
                ego_future=future,
                ego_past=past,
                command=ego.command_from_future(future, cfg.command_threshold_m),
                ego_state=state,
                can_bus=ego.can_bus_vector(
                    ego_poses[k]["translation"], ego_poses[k]["rotation"], track, pose_index
                ),
                agents=ag.agent_boxes(anns, rows, L_G[k]),
                agent_futures=ag.agent_futures(anns, k, L_G[k], cfg.future_steps, dt_s),
                future_boxes=ag.future_boxes(anns, k, L_G[k], cfg.future_steps),
                map_vectors=geometry.vectors(G_L[k], cfg),
                cameras=cameras[k],
                fut_valid=n - 1 - k >= cfg.future_steps,
                extras={"lidar_path": lidar_sds[k]["filename"]},
            )
        )
    return records


def _selected_scenes(nusc: NuScenes, split: str | None) -> list[dict[str, Any]]:
    if split is None:
        return list(nusc.scene)
    wanted = set(scene_names_of_split(split))
    scenes = [s for s in nusc.scene if s["name"] in wanted]
    if not scenes:
        present = ", ".join(sorted(s["name"] for s in nusc.scene)[:20])
        raise ValueError(f"split {split!r} selects none of the dataroot's scenes ({present})")
    return scenes


def _progress(items: list[dict[str, Any]], enabled: bool) -> Iterator[dict[str, Any]]:
    yield from tqdm(items, desc="convert", unit="scene", disable=not enabled)


def convert(
    dataroot: str | Path,
    version: str,
    out: str | Path,
    split: str | None = None,
    cfg: ConvertConfig = ConvertConfig(),  # noqa: B008 - frozen, so a shared default is safe
    progress: bool = True,
    overwrite: bool = False,
) -> ConvertStats:
    """Convert the keyframes of `split` (default: every scene) into a cache at `out`.

    Raises DatarootError (naming the file) for an incomplete dataroot, ValueError for an
    unknown or empty split, FileExistsError if `out` exists and not `overwrite`.
    """
    start = time.perf_counter()
    wanted = None if split is None else scene_names_of_split(split)
    nusc, maps, can_bus = open_dataroot(dataroot, version, scenes=wanted)
    scenes = _selected_scenes(nusc, split)
    locations = {nusc.get("log", s["log_token"])["location"] for s in scenes}
    geometry = {loc: MapGeometry.from_map(maps[loc]) for loc in sorted(locations)}
    load_seconds = time.perf_counter() - start
    with atomic_directory(out, overwrite=overwrite) as tmp:
        writer = CacheWriter(tmp)
        for scene in _progress(scenes, progress):
            location = nusc.get("log", scene["log_token"])["location"]
            records = convert_scene(nusc, scene, geometry[location], can_bus, cfg)
            if records:
                writer.add_scene(records)
        manifest = writer.finish(dataroot, version, split, cfg)
    seconds = time.perf_counter() - start
    counts = manifest["counts"]
    work = max(seconds - load_seconds, 1e-9)
    return ConvertStats(
        samples=counts["samples"],
        scenes=counts["scenes"],
        agents=counts["agents"],
        map_vectors=counts["map_vectors"],
        seconds=seconds,
        samples_per_s=counts["samples"] / max(seconds, 1e-9),
        load_seconds=load_seconds,
        convert_samples_per_s=counts["samples"] / work,
    )
