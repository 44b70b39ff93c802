"""One model input from SampleRecords: the pure function shared by the Dataset and the closed loop.

`PlanningDataset` (records from a cache, images from JPEG files) and the closed loop (records
of the live frame, images rendered live) both call `item_arrays`, through
`ppad_opt.data.dataset.make_item`, so training and closed-loop inputs cannot drift apart.
Nothing here imports torch: the closed loop builds its frames and images without it.

Items (see `Batch` for names and shapes) are padded to fixed sizes: agents inside
`DataConfig.agent_range_m`, the `max_agents` nearest to the ego first; the `max_map_vectors`
map vectors nearest to the ego, kept in the converter's class order. Camera images are BGR
(as cv2 decodes them), resized to `DataConfig.image_size` with bilinear interpolation,
converted to RGB in [0, 1] and normalised; the intrinsics are scaled with them
(K' = diag(W/w, H/h, 1) K) to give lidar2img. The temporal queue holds the previous
`queue_length` keyframes of the same scene (followed through `prev_token`; a missing one
repeats the oldest present frame, invalid), each with its LiDAR -> current-LiDAR transform for
ego-motion-aligned BEV.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import cv2
import numpy as np

from ppad_opt.data.data_config import DataConfig
from ppad_opt.geometry import invert_rigid
from ppad_opt.types import CameraInfo, SampleRecord

__all__ = ["item_arrays", "lidar_to_image", "prepare_image", "queue_frames"]


def prepare_image(
    bgr: np.ndarray, size_hw: tuple[int, int], mean: np.ndarray, std: np.ndarray
) -> np.ndarray:
    """(h, w, 3) uint8 BGR -> (3, H, W) float32 normalised RGB resized to `size_hw` (H, W).

    mean, std: (3,) RGB statistics of images scaled to [0, 1].
    """
    h, w = size_hw
    if bgr.shape[:2] != (h, w):
        bgr = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_LINEAR)
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0
    return np.ascontiguousarray(((rgb - mean) / std).transpose(2, 0, 1), dtype=np.float32)


def lidar_to_image(camera: CameraInfo, size_hw: tuple[int, int]) -> np.ndarray:
    """(4, 4) planning-frame point -> (u d, v d, d, 1) pixels of the image resized to `size_hw`."""
    h, w = size_hw
    K = np.eye(4)
    K[:3, :3] = np.diag([w / camera.width, h / camera.height, 1.0]) @ camera.intrinsics
    return K @ np.asarray(invert_rigid(camera.sensor_to_lidar))


def queue_frames(
    record: SampleRecord,
    previous: Callable[[str], SampleRecord | None],
    queue_length: int,
) -> tuple[list[SampleRecord], np.ndarray]:
    """The `queue_length` previous records + `record` (oldest first) and their (Q+1,) validity.

    previous: sample token -> its record, None when it is not available (a cache lookup, or
    `dict.get` over the closed loop's history); an empty `prev_token` ends the chain.
    """
    frames = [record]
    valid = [True]
    for _ in range(queue_length):
        prev = frames[0].prev_token
        found = previous(prev) if prev else None
        if found is not None:
            frames.insert(0, found)
            valid.insert(0, True)
        else:
            frames.insert(0, frames[0])
            valid.insert(0, False)
    return frames, np.array(valid, dtype=bool)


def _pad(values: np.ndarray, size: int, fill: float | int = 0) -> np.ndarray:
    out = np.full((size, *values.shape[1:]), fill, dtype=values.dtype)
    out[: len(values)] = values[:size]
    return out


def _global_from_lidar(r: SampleRecord) -> np.ndarray:
    return r.ego_to_global @ r.lidar_to_ego


def _agents(r: SampleRecord, cfg: DataConfig) -> dict[str, np.ndarray]:
    a, f = r.agents, r.agent_futures
    hx, hy = cfg.agent_range_m
    keep = (np.abs(a.center_m[:, 0]) <= hx) & (np.abs(a.center_m[:, 1]) <= hy)
    idx = np.flatnonzero(keep)
    idx = idx[np.argsort(np.hypot(*a.center_m[idx, :2].T), kind="stable")][: cfg.max_agents]
    n = cfg.max_agents
    vel = a.velocity_mps[idx]
    vel_ok = np.isfinite(vel).all(axis=-1)
    return {
        "agent_center": _pad(a.center_m[idx], n),
        "agent_size_wlh": _pad(a.size_wlh_m[idx], n),
        "agent_yaw": _pad(a.yaw_rad[idx], n),
        "agent_velocity": _pad(np.where(vel_ok[:, None], vel, 0.0), n),
        "agent_velocity_valid": _pad(vel_ok, n, False),
        "agent_label": _pad(a.label[idx], n, -1),
        "agent_valid": _pad(np.ones(len(idx), dtype=bool), n, False),
        "agent_fut_xy": _pad(f.xy[idx], n),
        "agent_fut_yaw": _pad(f.yaw_rad[idx], n),
        "agent_fut_valid": _pad(f.valid[idx], n, False),
    }


def _map(r: SampleRecord, cfg: DataConfig) -> dict[str, np.ndarray]:
    m, n = r.map_vectors, cfg.max_map_vectors
    if len(m):
        dist = np.linalg.norm(m.points_m, axis=-1).min(axis=-1)
        idx = np.argsort(dist, kind="stable")[:n]
        idx.sort()  # keep the converter's class order among the nearest
    else:
        idx = np.zeros(0, dtype=np.int64)
    return {
        "map_points": _pad(m.points_m[idx], n),
        "map_label": _pad(m.label[idx], n, -1),
        "map_valid": _pad(np.ones(len(idx), dtype=bool), n, False),
    }


def item_arrays(
    frames: Sequence[SampleRecord],
    queue_valid: np.ndarray,
    cfg: DataConfig,
    images: np.ndarray | None,
) -> dict[str, Any]:
    """The model input of the last of `frames` as numpy arrays (`make_item` without tensors).

    frames: the Q+1 records of the temporal queue, oldest first, the current one last
    (`queue_frames`); queue_valid: (Q+1,) bool; images: (Q+1, C, 3, H, W) float32 prepared
    images (`prepare_image`) of each frame's C cameras in `record.cameras` order, H, W =
    `cfg.image_size`, given exactly when `cfg.uses_images` (else None).
    """
    q1 = cfg.queue_length + 1
    if len(frames) != q1 or np.shape(queue_valid) != (q1,):
        raise ValueError(
            f"expected {q1} frames and queue_valid of shape ({q1},) for queue_length "
            f"{cfg.queue_length}, got {len(frames)} frames and {np.shape(queue_valid)}"
        )
    record = frames[-1]
    size = cfg.image_size
    if images is None:
        if cfg.uses_images:
            raise ValueError("images: the config uses camera images, got None")
    else:
        if not cfg.uses_images:
            raise ValueError("images: the config uses no camera images (perception/load_images)")
        want = (q1, len(record.cameras), 3, *size)
        if images.shape != want:
            raise ValueError(f"images: expected shape {want}, got {images.shape}")
    current_from_global = np.asarray(invert_rigid(_global_from_lidar(record)))
    return {
        "sample_token": record.sample_token,
        "command": np.int64(record.command),
        "fut_valid": np.bool_(record.fut_valid),
        "ego_fut_xy": record.ego_future.xy,
        "ego_fut_valid": record.ego_future.valid,
        "ego_past_xy": record.ego_past.xy,
        "ego_past_valid": record.ego_past.valid,
        "ego_status": record.ego_state.as_vector(),
        "can_bus": record.can_bus,
        **_agents(record, cfg),
        **_map(record, cfg),
        "queue_to_current": np.stack([current_from_global @ _global_from_lidar(f) for f in frames]),
        "queue_valid": np.asarray(queue_valid, dtype=bool),
        "lidar2img": np.stack(
            [np.stack([lidar_to_image(c, size) for c in f.cameras]) for f in frames]
        ),
        "images": images,
    }
