"""Configuration of the training/evaluation data (`PlanningDataset`), mirrored by
`configs/data/{tiny,camera}.yaml`. The image normalisation is part of it, so saving this config
next to a checkpoint stores the normalisation the network was trained with.
"""

from dataclasses import dataclass
from typing import Literal

# torchvision's ImageNet statistics of RGB images scaled to [0, 1]; VAD's img_norm_cfg
# (mean [123.675, 116.28, 103.53], std [58.395, 57.12, 57.375] on 0..255, to_rgb) is the same.
IMAGENET_MEAN_RGB: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD_RGB: tuple[float, float, float] = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class DataConfig:
    """What a batch contains and how images are prepared.

    image_size: (H, W) [pixels] every camera image is resized to (intrinsics scaled with it);
    mean_rgb / std_rgb: per-channel normalisation of RGB in [0, 1];
    queue_length: previous keyframes of the same scene fed to temporal BEV (0 = none);
    perception: `camera` (images are inputs) or `oracle` (ground-truth agents/map are the
    inputs, no images are loaded); max_agents / max_map_vectors: padded sizes, the nearest
    ones to the ego are kept; agent_range_m: (|x|, |y|) half extents of the kept agents [m];
    load_images: False skips image decoding in camera mode too (shape tests, planning-only).
    """

    image_size: tuple[int, int] = (360, 640)  # VAD-tiny: 0.4 x 1600 x 900
    mean_rgb: tuple[float, float, float] = IMAGENET_MEAN_RGB
    std_rgb: tuple[float, float, float] = IMAGENET_STD_RGB
    queue_length: int = 2  # VAD `queue_length = 3` frames = 2 previous + current
    perception: Literal["camera", "oracle"] = "camera"
    max_agents: int = 128
    max_map_vectors: int = 100  # VAD `map_num_vec = 100`
    agent_range_m: tuple[float, float] = (15.0, 30.0)  # VAD pc_range x +-15 m, y +-30 m
    load_images: bool = True

    def __post_init__(self) -> None:
        if min(self.image_size) < 1:
            raise ValueError(f"image_size must be positive (H, W), got {self.image_size}")
        if min(self.std_rgb) <= 0:
            raise ValueError(f"std_rgb must be > 0, got {self.std_rgb}")
        if self.queue_length < 0:
            raise ValueError(f"queue_length must be >= 0, got {self.queue_length}")
        if self.max_agents < 1 or self.max_map_vectors < 1:
            raise ValueError("max_agents and max_map_vectors must be >= 1")
        if min(self.agent_range_m) <= 0:
            raise ValueError(f"agent_range_m must be > 0, got {self.agent_range_m}")

    @property
    def uses_images(self) -> bool:
        """True when the dataset decodes camera images."""
        return self.perception == "camera" and self.load_images
