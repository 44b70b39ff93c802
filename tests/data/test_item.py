"""make_item / item_arrays: the pure item function the Dataset and the closed loop share.

The closed loop holds its records in a dict and its images in memory; built that way, the
item equals the Dataset's key by key (the hand-built tiny dataroot, camera and oracle modes,
with a full, a partial and an empty temporal queue).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import torch

from ppad_opt.data.cache import Cache
from ppad_opt.data.data_config import DataConfig
from ppad_opt.data.dataset import PlanningDataset, make_item
from ppad_opt.data.item import item_arrays, prepare_image, queue_frames
from ppad_opt.types import SampleRecord

CAMERA = DataConfig(image_size=(9, 16), queue_length=2, max_agents=8, max_map_vectors=12)
ORACLE = dataclasses.replace(CAMERA, perception="oracle")


def history_of(cache: Cache) -> dict[str, SampleRecord]:
    """Every record of the cache by sample token, as the closed loop keeps its past frames."""
    return {r.sample_token: r for r in (cache.record(i) for i in range(len(cache)))}


def images_in_memory(cache: Cache, frames: list[SampleRecord], cfg: DataConfig) -> np.ndarray:
    mean, std = np.asarray(cfg.mean_rgb, np.float32), np.asarray(cfg.std_rgb, np.float32)
    root = cache.manifest["dataroot"]
    return np.stack(
        [
            np.stack(
                [
                    prepare_image(cv2.imread(f"{root}/{c.image_path}"), cfg.image_size, mean, std)
                    for c in f.cameras
                ]
            )
            for f in frames
        ]
    )


@pytest.mark.parametrize("cfg", [CAMERA, ORACLE], ids=["camera", "oracle"])
@pytest.mark.parametrize("index", [0, 1, 5])  # queue: empty, one previous frame, full
def test_make_item_on_records_equals_the_dataset_item(
    tiny_cache: Cache, cfg: DataConfig, index: int
) -> None:
    expected = PlanningDataset(tiny_cache, cfg)[index]
    record = tiny_cache.record(index)
    frames, valid = queue_frames(record, history_of(tiny_cache).get, cfg.queue_length)
    assert valid.sum() == min(index, 2) + 1
    images = images_in_memory(tiny_cache, frames, cfg) if cfg.uses_images else None
    got = make_item(frames, valid, cfg, images)
    assert list(got) == list(expected)
    for key, want in expected.items():
        value = got[key]
        if isinstance(want, torch.Tensor):
            assert isinstance(value, torch.Tensor) and value.dtype == want.dtype, key
            assert torch.equal(value, want), key
        else:
            assert value == want, key
    assert (got["images"] is None) == (cfg.perception == "oracle")


def test_queue_frames_repeats_the_oldest_present_frame(tiny_cache: Cache) -> None:
    history = history_of(tiny_cache)
    record = tiny_cache.record(5)
    del history[tiny_cache.record(3).sample_token]  # frame 3 missing: the chain stops at 4
    frames, valid = queue_frames(record, history.get, 3)
    np.testing.assert_array_equal(valid, [False, False, True, True])
    assert [f.frame_index for f in frames] == [4, 4, 4, 5]


def test_prepare_image_by_hand() -> None:
    bgr = np.array([[[0, 0, 255], [255, 0, 0]]], dtype=np.uint8)  # a red and a blue pixel
    half = np.full(3, 0.5, dtype=np.float32)
    out = prepare_image(bgr, (1, 2), half, half)  # (x - 0.5) / 0.5: 0 -> -1, 255 -> +1
    assert out.shape == (3, 1, 2) and out.dtype == np.float32
    np.testing.assert_array_equal(out[:, 0], [[1, -1], [-1, -1], [-1, 1]])  # R, G, B rows
    solid = np.full((4, 6, 3), (0, 64, 255), dtype=np.uint8)
    small = prepare_image(solid, (2, 3), np.zeros(3, np.float32), np.ones(3, np.float32))
    np.testing.assert_allclose(small[:, 0, 0], [1.0, 64 / 255, 0.0], atol=1e-6)


def test_item_arrays_refuses_inconsistent_inputs(tiny_cache: Cache) -> None:
    frames, valid = queue_frames(tiny_cache.record(5), history_of(tiny_cache).get, 2)
    images = np.zeros((3, 6, 3, *CAMERA.image_size), dtype=np.float32)
    with pytest.raises(ValueError, match="uses camera images, got None"):
        item_arrays(frames, valid, CAMERA, None)
    with pytest.raises(ValueError, match="uses no camera images"):
        item_arrays(frames, valid, ORACLE, images)
    with pytest.raises(ValueError, match=r"expected shape \(3, 6, 3, 9, 16\)"):
        item_arrays(frames, valid, CAMERA, images[:, :, :, :4])
    with pytest.raises(ValueError, match="expected 3 frames"):
        item_arrays(frames[1:], valid[1:], CAMERA, images[1:])
