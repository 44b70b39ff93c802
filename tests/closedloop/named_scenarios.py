"""Named closed-loop scenarios built by hand on the tiny map (no traffic, no pedestrians), and
small planners whose behaviour is known in advance.

- `stopped_car_ahead`: the ego at 8 m/s, a car standing 40 m ahead in its lane (its desired
  speed is 0: it creeps at IDM's 0.1 m/s floor at most). The expert brakes behind it.
- `empty_road`: the same lane with nothing on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cache

import numpy as np

from ppad_opt.closedloop.config import ClosedLoopConfig
from ppad_opt.closedloop.context import LoopContext
from ppad_opt.closedloop.metrics import RoadIndex
from ppad_opt.closedloop.scenario import Scenario, scenario_from_world
from ppad_opt.plans.format import PlanRecord
from ppad_opt.types import SampleRecord
from ppad_opt.world import presets
from ppad_opt.world.generate import build_map
from ppad_opt.world.population import make_vehicle
from ppad_opt.world.road_map import LaneKind
from ppad_opt.world.simulator import Simulator
from ppad_opt.world.vehicles import plan_movement

CFG = replace(presets.TINY, traffic=replace(presets.TINY.traffic, warmup_s=0.0))
LOOP = ClosedLoopConfig()
HISTORY_STEPS = 20  # 2 s: the ego's past and a temporal queue exist


@cache
def world() -> tuple[object, object]:
    return build_map(presets.TINY, 0)


@cache
def context() -> LoopContext:
    road_map, _ = world()
    return LoopContext.build(road_map, CFG, LOOP)  # type: ignore[arg-type]


@cache
def road_index() -> RoadIndex:
    road_map, _ = world()
    return RoadIndex.from_road_map(road_map)  # type: ignore[arg-type]


def _longest_road_lane(sim: Simulator) -> int:
    lanes = [ln for ln in sim.road_map.lanes if ln.kind is LaneKind.ROAD]
    return max(lanes, key=lambda ln: ln.length).id


def _bare_world() -> Simulator:
    road_map, tables = world()
    sim = Simulator(road_map, tables, CFG, np.random.default_rng(0))  # type: ignore[arg-type]
    sim.vehicles, sim.peds = [sim.ego], []
    sim.statics = []
    return sim


def _scenario(with_car: bool, steps: int) -> Scenario:
    sim = _bare_world()
    lane = _longest_road_lane(sim)
    assert sim.road_map.lanes[lane].length > 70.0
    ego = sim.ego
    ego.lane, ego.s, ego.v, ego.d, ego.lc_target = lane, 5.0, 8.0, 0.0, -1
    plan_movement(ego, sim._view())
    if with_car:
        car = make_vehicle(1, "vehicle.car", lane, 45.0, CFG.traffic.driver, (1.0, 0.0, 0.0),
                           np.random.default_rng(1))  # fmt: skip
        car.speed_factor, car.v = 0.0, 0.0
        sim.vehicles.append(car)
        plan_movement(car, sim._view())
    name = "stopped_car_ahead" if with_car else "empty_road"
    return scenario_from_world(sim, name, HISTORY_STEPS, steps)


@cache
def stopped_car_ahead(steps: int = 80) -> Scenario:
    return _scenario(True, steps)


@cache
def empty_road(steps: int = 50) -> Scenario:
    return _scenario(False, steps)


@dataclass
class _TestPlanner:
    """What the loop asks of a planner, for planners that read the current record only."""

    name: str = "test"
    privileged: bool = False
    queue_length: int = 0
    data_config: None = None


@dataclass
class SwerveRight(_TestPlanner):
    """Plans 1 m further right every 0.5 s at 6 m/s forward: off the road within seconds."""

    def plan(
        self, frames: Sequence[SampleRecord], queue_valid: np.ndarray, images: np.ndarray | None
    ) -> PlanRecord:
        k = np.arange(1, 7, dtype=np.float64)
        plan = np.stack([1.0 * k, 3.0 * k], axis=1)
        return PlanRecord(frames[-1].sample_token, frames[-1].command, plan)


@dataclass
class Flaky(_TestPlanner):
    """Wraps a planner: every `every`-th call returns NaN (the others are the inner plan)."""

    inner: object = None
    every: int = 2
    calls: int = 0

    def plan(
        self, frames: Sequence[SampleRecord], queue_valid: np.ndarray, images: np.ndarray | None
    ) -> PlanRecord:
        self.calls += 1
        rec: PlanRecord = self.inner.plan(frames, queue_valid, images)  # type: ignore[attr-defined]
        if self.calls % self.every == 0:
            return replace(rec, ego_plan=np.full_like(rec.ego_plan, np.nan))
        return rec
