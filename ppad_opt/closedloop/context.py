"""What every scenario of one closed-loop run shares (built once per worker)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ppad_opt.closedloop.bicycle import BicycleConfig
from ppad_opt.closedloop.config import ClosedLoopConfig
from ppad_opt.closedloop.live_camera import LiveCameras
from ppad_opt.closedloop.live_record import LiveRecordBuilder
from ppad_opt.closedloop.lqr import LqrTracker
from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.world_config import WorldConfig

__all__ = ["LoopContext"]


@dataclass
class LoopContext:
    """world_cfg: the preset; builder: live frames -> SampleRecords; tracker / bicycle: the
    ego's control and dynamics; replan_every_s: time between planner calls [s];
    command_horizon_s / command_threshold_m: the route command (`route.Route.command`);
    cameras: live camera images (None when no planner reads them)."""

    world_cfg: WorldConfig
    builder: LiveRecordBuilder
    tracker: LqrTracker
    bicycle: BicycleConfig
    replan_every_s: float
    command_horizon_s: float
    command_threshold_m: float
    cameras: LiveCameras | None = None

    @staticmethod
    def build(
        road_map: RoadMap,
        world_cfg: WorldConfig,
        cfg: ClosedLoopConfig,
        seed: int = 0,
        cameras: bool = False,
    ) -> LoopContext:
        """The context of a world (`seed`: its ground texture); `cameras`: render images for
        planners that read them."""
        convert = ConvertConfig()
        return LoopContext(
            world_cfg=world_cfg,
            builder=LiveRecordBuilder(road_map, world_cfg, convert),
            tracker=LqrTracker(cfg.tracker, cfg.bicycle),
            bicycle=cfg.bicycle,
            replan_every_s=cfg.replan_every_s,
            command_horizon_s=cfg.command_horizon_s,
            command_threshold_m=convert.command_threshold_m,
            cameras=LiveCameras(road_map, world_cfg, seed) if cameras else None,
        )

    @property
    def lidar_to_ego(self) -> np.ndarray:
        return np.asarray(self.builder.lidar_to_ego)
