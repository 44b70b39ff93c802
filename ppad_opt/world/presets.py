"""The world presets: `tiny` (tests), `demo` (the README default), `bench` (val-size runs) and
`train40` (the shipped checkpoint's training world: 40 train scenes, no val; generated with
`--seed 1`, a town other than the demo's seed-0 town, so nothing it holds is a demo val clip).

`configs/world/<name>.yaml` mirrors each preset field by field (a test keeps them equal);
`ppad world --config FILE` runs any other world.
"""

from dataclasses import replace

from ppad_opt.world.world_config import (
    EgoExpertConfig,
    RoadMapConfig,
    SensorConfig,
    TrafficConfig,
    WorldConfig,
)

TINY = WorldConfig(
    name="tiny",
    version="v1.0-mini",
    num_train_scenes=1,
    num_val_scenes=1,
    scene_duration_s=5.0,
    road_map=RoadMapConfig(grid=(3, 3), spacing_m=(80.0, 100.0)),
    traffic=TrafficConfig(warmup_s=6.0),
    ego_expert=EgoExpertConfig(parking_road_prob=1.0),
    sensors=SensorConfig(image_width=160, lidar_azimuth_steps=540, lidar_sweeps_per_keyframe=0),
)

DEMO = WorldConfig(name="demo")

BENCH = replace(DEMO, name="bench", num_train_scenes=0, num_val_scenes=12)

TRAIN40 = replace(DEMO, name="train40", num_train_scenes=40, num_val_scenes=0)

PRESETS: dict[str, WorldConfig] = {
    "tiny": TINY, "demo": DEMO, "bench": BENCH, "train40": TRAIN40,
}  # fmt: skip


def preset(name: str) -> WorldConfig:
    """The named preset; ValueError listing the known names otherwise."""
    if name not in PRESETS:
        raise ValueError(f"unknown world preset {name!r}; known: {', '.join(sorted(PRESETS))}")
    return PRESETS[name]
