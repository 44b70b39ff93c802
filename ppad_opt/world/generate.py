"""`ppad world`: road map -> simulated scenes -> rendered sensors -> a nuScenes dataroot.

Everything is a pure function of (config, seed): the map uses the stream `[seed, 0]`, scene k
the stream `[seed, 1, k, attempt]`, so adding scenes never changes the earlier ones. A scene
whose ego travels less than `min_ego_travel_m` is drawn again with the next attempt (clip
curation, like nuScenes' hand-picked scenes); the last attempt is kept regardless.
"""

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ppad_opt.config import config_hash
from ppad_opt.world.camera_renderer import CameraRenderer
from ppad_opt.world.exporter import export_dataroot
from ppad_opt.world.ground_texture import paint_ground_texture
from ppad_opt.world.lane_geometry import LaneTables
from ppad_opt.world.lidar import LidarSimulator
from ppad_opt.world.road_gen import generate_road_map
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.scene_log import SceneLog
from ppad_opt.world.scene_names import pick_scene_names
from ppad_opt.world.sensor_rig import build_rig
from ppad_opt.world.simulator import Simulator
from ppad_opt.world.world_config import WorldConfig

FIRST_SCENE_T0_US = 1_533_201_470_000_000  # 2018-08-02, like the n015 logs
SCENE_SPACING_US = 30 * 60 * 1_000_000  # one log every 30 minutes


@dataclass(frozen=True)
class WorldStats:
    """What `generate_world` did, with wall-clock seconds per stage."""

    dataroot: Path
    scenes: int
    samples: int
    simulate_s: float
    export_s: float

    @property
    def samples_per_s(self) -> float:
        return self.samples / max(self.simulate_s + self.export_s, 1e-9)


def build_map(cfg: WorldConfig, seed: int) -> tuple[RoadMap, LaneTables]:
    """The preset's road map and the simulator's lane tables."""
    road_map = generate_road_map(cfg.road_map, cfg.location, np.random.default_rng([seed, 0]))
    driver = cfg.traffic.driver
    tables = LaneTables(road_map, driver.max_lateral_accel_mps2, driver.comfort_decel_mps2)
    return road_map, tables


def simulate_scenes(
    cfg: WorldConfig, seed: int, road_map: RoadMap, tables: LaneTables, progress: bool = True
) -> list[SceneLog]:
    """One SceneLog per train and val scene, named so the devkit splits find them."""
    train, val = pick_scene_names(cfg.version, cfg.num_train_scenes, cfg.num_val_scenes)
    logs = []
    names = list(train) + list(val)
    for k, name in enumerate(tqdm(names, desc="simulate", disable=not progress, unit="scene")):
        t0_us = FIRST_SCENE_T0_US + k * SCENE_SPACING_US
        for attempt in range(max(cfg.curation_attempts, 1)):
            rng = np.random.default_rng([seed, 1, k, attempt])
            log = Simulator(road_map, tables, cfg, rng).run(name, t0_us)
            if ego_travel_m(log) >= cfg.min_ego_travel_m:
                break  # else: a clip where the ego barely moves; draw it again
        logs.append(log)
    return logs


def ego_travel_m(log: SceneLog) -> float:
    """Length of the ego's path over the scene [m]."""
    return float(np.linalg.norm(np.diff(log.ego.xy, axis=0), axis=1).sum())


def generate_world(
    cfg: WorldConfig, seed: int, out_dir: Path, overwrite: bool = False, progress: bool = True
) -> WorldStats:
    """Write the world `cfg` with `seed` (an integer >= 0) as a nuScenes dataroot at `out_dir`
    (FileExistsError if it exists, unless `overwrite`: replaced once the new one is complete)."""
    if seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed}")
    if not overwrite and Path(out_dir).exists():  # before the simulation, not after it
        raise FileExistsError(f"{out_dir} already exists (overwrite=True replaces it)")
    t0 = time.perf_counter()
    road_map, tables = build_map(cfg, seed)
    scenes = simulate_scenes(cfg, seed, road_map, tables, progress)
    t1 = time.perf_counter()
    rig = build_rig(cfg.sensors)
    texture = paint_ground_texture(road_map, seed=seed)
    renderer = CameraRenderer(road_map, rig, cfg.sensors, texture=texture)
    lidar = LidarSimulator(rig, cfg.sensors, ground=texture)
    namespace = f"ppad-world/{cfg.name}/{config_hash(cfg)}/{seed}"
    export_dataroot(
        Path(out_dir), cfg.version, road_map, scenes, rig, cfg.sensors, renderer, lidar,
        namespace, overwrite=overwrite, progress=progress,
    )  # fmt: skip
    samples = sum(len(s.keyframe_steps) for s in scenes)
    return WorldStats(Path(out_dir), len(scenes), samples, t1 - t0, time.perf_counter() - t1)
