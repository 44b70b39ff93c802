"""LiveCameras: images rendered from a live frame equal the Dataset's images of the dataroot.

Both sides render the same pose and boxes with the same texture, encode with the exporter's
JPEG settings and decode with the same libjpeg, so the prepared images agree exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ppad_opt.closedloop.live_camera import LiveCameras
from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.data.converter import convert
from ppad_opt.data.data_config import DataConfig
from ppad_opt.data.dataset import PlanningDataset
from ppad_opt.types import CAMERA_CHANNELS
from ppad_opt.world.generate import build_map, simulate_scenes
from ppad_opt.world.presets import TINY
from ppad_opt.world.scene_log import SceneLog
from tests.closedloop.test_live_record import log_until

NATIVE_HW = (TINY.sensors.image_height, TINY.sensors.image_width)  # (90, 160)


@pytest.fixture(scope="module")
def val_world(
    tiny_world: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[LiveCameras, SceneLog, Cache]:
    """LiveCameras of the tiny world, its simulated val scene and the val cache of its dataroot."""
    road_map, tables = build_map(TINY, 0)
    log = simulate_scenes(TINY, 0, road_map, tables, progress=False)[-1]
    out = tmp_path_factory.mktemp("live_camera") / "val"
    convert(tiny_world, TINY.version, out, split="mini_val", progress=False)
    return LiveCameras(road_map, TINY, seed=0), log, open_cache(out)


@pytest.mark.parametrize("size_hw", [NATIVE_HW, (45, 80)], ids=["native", "resized"])
@pytest.mark.parametrize("keyframe", [3, 7])
def test_live_images_equal_the_dataset_images(
    val_world: tuple[LiveCameras, SceneLog, Cache], keyframe: int, size_hw: tuple[int, int]
) -> None:
    cameras, log, cache = val_world
    cfg = DataConfig(image_size=size_hw, queue_length=0)
    from_files = PlanningDataset(cache, cfg, indices=[keyframe])[0]["images"][-1].numpy()
    step = keyframe * log.keyframe_every
    live = cameras.images(log_until(log, step), step, cfg)
    assert live.shape == (6, 3, *size_hw) and live.dtype == np.float32
    np.testing.assert_array_equal(live, from_files)


def test_decoded_images_are_the_cameras_bgr_in_record_order(
    val_world: tuple[LiveCameras, SceneLog, Cache],
) -> None:
    cameras, log, _ = val_world
    decoded = cameras.decoded(log, 10)
    assert tuple(decoded) == CAMERA_CHANNELS
    for image in decoded.values():
        assert image.shape == (*NATIVE_HW, 3) and image.dtype == np.uint8
    # the sky is above the ground in the front camera: its top row is brighter and bluer
    front = decoded["CAM_FRONT"].astype(float)
    assert front[0].mean() > front[-1].mean()
    assert front[0, :, 0].mean() > front[0, :, 2].mean()  # BGR: blue over red


def test_bad_calls_are_refused(val_world: tuple[LiveCameras, SceneLog, Cache]) -> None:
    cameras, log, _ = val_world
    with pytest.raises(ValueError, match="step 50 is outside"):
        cameras.decoded(log, 50)
    with pytest.raises(ValueError, match="CAM_TOP"):
        LiveCameras(cameras.renderer.road_map, TINY, seed=0, channels=("CAM_TOP",))
