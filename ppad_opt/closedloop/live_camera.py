"""Camera images of a live closed-loop frame, as the model would read them from a dataroot.

At a step of the run recorded so far, the 6 cameras are rendered as `ppad world` renders a
keyframe (ppad_opt/world/exporter.py): the world's `CameraRenderer` with the ground texture
`generate_world` paints (`paint_ground_texture(road_map, seed=seed)`), at the ego pose of that
step with the boxes of the agents present then (`export_tables.box_set`). Each image then
makes the round trip the training images make: JPEG-encoded as the exporter encodes it
(`encode_jpeg`, `SensorConfig.jpeg_quality`), decoded as cv2 reads a file, and prepared as the
Dataset prepares it (`ppad_opt.data.item.prepare_image`).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from ppad_opt.data.data_config import DataConfig
from ppad_opt.data.item import prepare_image
from ppad_opt.types import CAMERA_CHANNELS
from ppad_opt.world.camera_renderer import CameraRenderer
from ppad_opt.world.export_tables import box_set
from ppad_opt.world.exporter import encode_jpeg
from ppad_opt.world.ground_texture import paint_ground_texture
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.scene_log import SceneLog
from ppad_opt.world.sensor_rig import build_rig
from ppad_opt.world.world_config import WorldConfig

__all__ = ["LiveCameras"]


class LiveCameras:
    """The world's cameras for live frames.

    road_map, world_cfg, seed: the world (the texture's noise uses `seed`, as `ppad world`);
    channels: the cameras, in the order of the records' `cameras` (`ConvertConfig.cameras`).
    """

    def __init__(
        self,
        road_map: RoadMap,
        world_cfg: WorldConfig,
        seed: int,
        channels: Sequence[str] = CAMERA_CHANNELS,
    ) -> None:
        rig = build_rig(world_cfg.sensors)
        known = {cam.channel for cam in rig.cameras}
        missing = [c for c in channels if c not in known]
        if missing:
            raise ValueError(f"channels: the rig has no {missing}")
        self.channels = tuple(channels)
        self.sensors = world_cfg.sensors
        texture = paint_ground_texture(road_map, seed=seed)
        self.renderer = CameraRenderer(road_map, rig, world_cfg.sensors, texture=texture)

    def decoded(self, log: SceneLog, step: int) -> dict[str, np.ndarray]:
        """channel -> (H, W, 3) uint8 BGR image at `step` after the JPEG round trip.

        H, W: the world's `SensorConfig` image size; reads step `step` of `log` only.
        """
        if not 0 <= step < log.num_steps:
            raise ValueError(f"step {step} is outside the log's steps 0..{log.num_steps - 1}")
        rendered = self.renderer.render(
            log.ego.xy[step], float(log.ego.yaw[step]), box_set(log, step)
        )
        out = {}
        for channel in self.channels:
            data = np.frombuffer(encode_jpeg(rendered[channel], channel, self.sensors), np.uint8)
            bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
            if bgr is None:
                raise RuntimeError(f"{channel}: JPEG decoding failed")
            out[channel] = bgr
        return out

    def images(self, log: SceneLog, step: int, data_cfg: DataConfig) -> np.ndarray:
        """(C, 3, H, W) float32 prepared images of the C cameras at `step`.

        H, W = `data_cfg.image_size`, normalised with its mean_rgb / std_rgb (`prepare_image`);
        one frame of `make_item`'s images.
        """
        mean = np.asarray(data_cfg.mean_rgb, dtype=np.float32)
        std = np.asarray(data_cfg.std_rgb, dtype=np.float32)
        decoded = self.decoded(log, step)
        return np.stack(
            [prepare_image(decoded[c], data_cfg.image_size, mean, std) for c in self.channels]
        )
