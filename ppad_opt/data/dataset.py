"""`PlanningDataset`: a torch Dataset over a SampleRecord cache (../shared/design/DATA.md §3).

Each item is a dict of tensors padded to fixed sizes (see `Batch` for names and shapes);
`ppad_opt.data.batch.collate` stacks them. An item is `make_item` of the sample's temporal
queue (records from the cache) and its camera images (JPEG files of the dataroot read with
cv2, then `prepare_image`); the closed loop calls the same `make_item` on live records and
rendered images. What an item holds and how images are prepared: `ppad_opt.data.item`.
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
from ppad_opt.data.item import item_arrays, lidar_to_image, prepare_image, queue_frames
from ppad_opt.types import SampleRecord

__all__ = ["PlanningDataset", "lidar_to_image", "load_image", "make_item", "prepare_image"]


def load_image(
    path: Path, size_hw: tuple[int, int], mean: np.ndarray, std: np.ndarray
) -> np.ndarray:
    """(3, H, W) float32 normalised RGB of the image file at `path`, resized to `size_hw`."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return prepare_image(bgr, size_hw, mean, std)


def make_item(
    frames: Sequence[SampleRecord],
    queue_valid: np.ndarray,
    cfg: DataConfig,
    images: np.ndarray | None,
) -> dict[str, Any]:
    """The model input of the last of `frames` (oldest first) as tensors (float64 -> float32).

    queue_valid: (Q+1,) bool; images: (Q+1, C, 3, H, W) float32 from `prepare_image`, given
    exactly when `cfg.uses_images` (see `ppad_opt.data.item.item_arrays`).
    """
    return {k: _tensor(v) for k, v in item_arrays(frames, queue_valid, cfg, images).items()}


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

    def _previous(self, sample_token: str) -> SampleRecord | None:
        if sample_token not in self.cache:
            return None
        return self.cache.record(self.cache.index_of(sample_token))

    def queue(self, record: SampleRecord) -> tuple[list[SampleRecord], np.ndarray]:
        """The Q previous records + `record` (oldest first) and their (Q+1,) validity."""
        return queue_frames(record, self._previous, self.cfg.queue_length)

    def images(self, frames: Sequence[SampleRecord]) -> np.ndarray:
        """(Q+1, C, 3, H, W) float32 prepared images of every camera of `frames`."""
        size = self.cfg.image_size
        return np.stack(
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

    def __getitem__(self, item: int) -> dict[str, Any]:
        record = self.cache.record(self.indices[item])
        frames, queue_valid = self.queue(record)
        images = self.images(frames) if self.cfg.uses_images else None
        return make_item(frames, queue_valid, self.cfg, images)


def _tensor(value: Any) -> Any:
    """numpy -> torch (float64 -> float32); strings and None pass through."""
    if isinstance(value, np.ndarray | np.generic):
        t = torch.from_numpy(np.array(value))  # a contiguous, writeable copy; 0-d stays 0-d
        return t.float() if t.dtype == torch.float64 else t
    return value
