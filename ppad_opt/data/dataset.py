"""`PlanningDataset`: a torch Dataset over a SampleRecord cache (../shared/design/DATA.md §3).

Each item is a dict of tensors padded to fixed sizes (see `Batch` for names and shapes);
`ppad_opt.data.batch.collate` stacks them. Camera images are read with cv2 (BGR -> RGB),
resized to `DataConfig.image_size` with bilinear interpolation, scaled to [0, 1] and
normalised; the intrinsics are scaled with them (K' = diag(W/w, H/h, 1) K) to give lidar2img.
The temporal queue holds the previous `queue_length` keyframes of the same scene (followed
through `prev_token`), each with its LiDAR -> current-LiDAR transform for ego-motion-aligned
BEV.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from ppad_opt.data.cache import Cache
from ppad_opt.data.data_config import DataConfig
from ppad_opt.geometry import invert_rigid
from ppad_opt.types import CameraInfo, SampleRecord

__all__ = ["PlanningDataset", "lidar_to_image", "load_image"]


def load_image(
    path: Path, size_hw: tuple[int, int], mean: np.ndarray, std: np.ndarray
) -> np.ndarray:
    """(3, H, W) float32 normalised RGB of the image file at `path`, resized to `size_hw`."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"cannot read image {path}")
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


def _pad(values: np.ndarray, size: int, fill: float | int = 0) -> np.ndarray:
    out = np.full((size, *values.shape[1:]), fill, dtype=values.dtype)
    out[: len(values)] = values[:size]
    return out


def _global_from_lidar(r: SampleRecord) -> np.ndarray:
    return r.ego_to_global @ r.lidar_to_ego


class PlanningDataset(Dataset[dict[str, Any]]):
    """Items of a SampleRecord cache as padded tensors.

    cache: an opened cache; cfg: DataConfig; indices: optional subset of cache samples (e.g.
    only `cache.fut_valid`); dataroot: where the images are (default: the manifest's).
    """

    def __init__(
        self,
        cache: Cache,
        cfg: DataConfig,
        indices: Sequence[int] | None = None,
        dataroot: str | Path | None = None,
    ) -> None:
        self.cache = cache
        self.cfg = cfg
        self.indices = list(range(len(cache))) if indices is None else [int(i) for i in indices]
        self.dataroot = Path(dataroot if dataroot is not None else cache.manifest["dataroot"])
        self._mean = np.asarray(cfg.mean_rgb, dtype=np.float32)
        self._std = np.asarray(cfg.std_rgb, dtype=np.float32)

    def __len__(self) -> int:
        return len(self.indices)

    def queue(self, record: SampleRecord) -> tuple[list[SampleRecord], np.ndarray]:
        """The Q previous records + `record` (oldest first) and their (Q+1,) validity."""
        frames = [record]
        valid = [True]
        for _ in range(self.cfg.queue_length):
            prev = frames[0].prev_token
            if prev and prev in self.cache:
                frames.insert(0, self.cache.record(self.cache.index_of(prev)))
                valid.insert(0, True)
            else:
                frames.insert(0, frames[0])
                valid.insert(0, False)
        return frames, np.array(valid, dtype=bool)

    def _agents(self, r: SampleRecord) -> dict[str, np.ndarray]:
        a, f, cfg = r.agents, r.agent_futures, self.cfg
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

    def _map(self, r: SampleRecord) -> dict[str, np.ndarray]:
        m, n = r.map_vectors, self.cfg.max_map_vectors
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

    def __getitem__(self, item: int) -> dict[str, Any]:
        record = self.cache.record(self.indices[item])
        frames, queue_valid = self.queue(record)
        current_from_global = np.asarray(invert_rigid(_global_from_lidar(record)))
        size = self.cfg.image_size
        out: dict[str, Any] = {
            "sample_token": record.sample_token,
            "command": np.int64(record.command),
            "fut_valid": np.bool_(record.fut_valid),
            "ego_fut_xy": record.ego_future.xy,
            "ego_fut_valid": record.ego_future.valid,
            "ego_past_xy": record.ego_past.xy,
            "ego_past_valid": record.ego_past.valid,
            "ego_status": record.ego_state.as_vector(),
            "can_bus": record.can_bus,
            **self._agents(record),
            **self._map(record),
            "queue_to_current": np.stack(
                [current_from_global @ _global_from_lidar(f) for f in frames]
            ),
            "queue_valid": queue_valid,
            "lidar2img": np.stack(
                [np.stack([lidar_to_image(c, size) for c in f.cameras]) for f in frames]
            ),
            "images": None,
        }
        if self.cfg.uses_images:
            out["images"] = np.stack(
                [
                    np.stack(
                        [
                            load_image(self.dataroot / c.image_path, size, self._mean, self._std)
                            for c in f.cameras
                        ]
                    )
                    for f in frames
                ]
            )
        return {k: _tensor(v) for k, v in out.items()}


def _tensor(value: Any) -> Any:
    """numpy -> torch (float64 -> float32); strings and None pass through."""
    if isinstance(value, np.ndarray | np.generic):
        t = torch.from_numpy(np.array(value))  # a contiguous, writeable copy; 0-d stays 0-d
        return t.float() if t.dtype == torch.float64 else t
    return value
