"""Closed-loop scenarios: the val scenes of a world preset and seed, each started at a keyframe.

A scenario re-simulates its scene exactly as `ppad world` did (same map, stream and curation
attempt, so up to the start it *is* the dataroot's scene, the one the open-loop eval scores),
keeps a snapshot of the whole world at the start keyframe, and from there drives one
*reference* run in which every agent draws from its own stream
(`Simulator.use_agent_streams`) and the ego is the recorded expert driver. The reference gives
the expert's route (its lanes and its driven path), its trajectory (the `expert` planner's
future and the progress yardstick) and the agents' log that the non-reactive mode replays.
After the start the reference differs from the dataroot's recording: the dataroot's agents
drew from one shared stream, which two planners could never share.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ppad_opt.world.generate import FIRST_SCENE_T0_US, SCENE_SPACING_US, build_map, ego_travel_m
from ppad_opt.world.lane_geometry import LaneTables
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.scene_log import SceneLog
from ppad_opt.world.scene_names import pick_scene_names
from ppad_opt.world.simulator import SceneRecorder, Simulator
from ppad_opt.world.world_config import WorldConfig

__all__ = [
    "REFERENCE_TAIL_S",
    "Scenario",
    "ScenarioWorld",
    "build_scenario",
    "reference_stream_key",
    "scenario_from_world",
]

REFERENCE_TAIL_S = 3.0  # the plans' horizon


def reference_stream_key(seed: int, scene_index: int) -> tuple[int, ...]:
    """The per-agent stream key of a scenario (`[seed, 2, scene index]`, disjoint from the
    world's `[seed, 0]` map and `[seed, 1, k, attempt]` scene streams)."""
    return (seed, 2, scene_index)


@dataclass
class Scenario:
    """One val scene started at a keyframe.

    name: `scene-NNNN@<start>s`; scene_name / scene_index: the scene and its index k in the
    world (stream `[seed, 1, k, attempt]`); start_step: the start on the scene's 0.1 s grid;
    steps: simulated steps after the start; start: the world at the start (copy it before
    stepping); history: the scene's log up to and including the start step (the ego's and the
    agents' past, as the dataroot recorded it); reference: the expert's run from the start,
    steps + 1 frames plus `REFERENCE_TAIL_S` more (so the expert's 3 s future exists at every
    planning step); route_lanes: the lanes the expert drove in the first steps + 1 frames;
    reference_junction / reference_granted: the expert at junctions, per frame of the
    reference: the junction whose connector it is on (-1: none) and whether it held a grant;
    reference_approach: the junction it was approaching (-1: none), so the non-reactive mode
    knows from when on the replayed agents made room for it.
    """

    name: str
    scene_name: str
    scene_index: int
    seed: int
    start_step: int
    steps: int
    start: Simulator
    history: SceneLog
    reference: SceneLog
    route_lanes: list[int]
    reference_junction: np.ndarray
    reference_granted: np.ndarray
    reference_approach: np.ndarray

    @property
    def stream_key(self) -> tuple[int, ...]:
        return reference_stream_key(self.seed, self.scene_index)

    def fresh_world(self) -> Simulator:
        """A copy of the world at the start, with per-agent streams switched on."""
        sim = copy.deepcopy(self.start)
        sim.use_agent_streams(self.stream_key)
        return sim


def ego_junction_state(sim: Simulator) -> tuple[int, bool]:
    """(junction of the connector the ego is on, -1 if none; whether the ego holds a grant
    for the junction it approaches)."""
    lane = sim.road_map.lanes[sim.ego.lane]
    granted = sim.ego.junction >= 0 and sim.junctions.is_granted(sim.ego.junction, sim.ego.id)
    return lane.intersection_id, bool(granted)


class ScenarioWorld:
    """The map and the val scenarios of one world preset and seed.

    start_keyframe: the keyframe each scenario starts at (its predecessors are the history);
    duration_s: simulated time after the start [s].
    """

    def __init__(self, cfg: WorldConfig, seed: int, start_keyframe: int, duration_s: float) -> None:
        if seed < 0:
            raise ValueError(f"--seed: expected an integer >= 0, got {seed}")
        if cfg.num_val_scenes < 1:
            raise ValueError(
                f"world preset {cfg.name!r} has no val scenes (num_val_scenes = "
                f"{cfg.num_val_scenes}): closed loop drives the val scenes"
            )
        start_step = start_keyframe * cfg.keyframe_every
        n_scene = round(cfg.scene_duration_s / cfg.sim_dt_s)
        if not 0 <= start_step < n_scene:
            raise ValueError(
                f"start_keyframe: {start_keyframe} is outside the {cfg.scene_duration_s:g} s "
                f"scenes of preset {cfg.name!r}"
            )
        if not duration_s > 0:
            raise ValueError(f"duration_s: expected > 0, got {duration_s}")
        self.cfg, self.seed = cfg, seed
        self.start_step = start_step
        self.steps = round(duration_s / cfg.sim_dt_s)
        self.road_map: RoadMap
        self.tables: LaneTables
        self.road_map, self.tables = build_map(cfg, seed)
        train, val = pick_scene_names(cfg.version, cfg.num_train_scenes, cfg.num_val_scenes)
        self.val_names = list(val)
        self._first_val = len(train)

    def __len__(self) -> int:
        return len(self.val_names)

    def __iter__(self) -> Iterator[Scenario]:
        for j in range(len(self)):
            yield self.scenario(j)

    def scenario(self, j: int) -> Scenario:
        """The j-th val scenario (re-simulated: ~1 s per scene on the demo preset)."""
        cfg, k = self.cfg, self._first_val + j
        name = self.val_names[j]
        t0_us = FIRST_SCENE_T0_US + k * SCENE_SPACING_US
        n = round(cfg.scene_duration_s / cfg.sim_dt_s)
        for attempt in range(max(cfg.curation_attempts, 1)):
            rng = np.random.default_rng([self.seed, 1, k, attempt])
            sim = Simulator(self.road_map, self.tables, cfg, rng)
            log, start = _run_with_snapshot(sim, name, t0_us, n, self.start_step)
            if ego_travel_m(log) >= cfg.min_ego_travel_m:
                break  # the attempt `generate.simulate_scenes` keeps
        history = _prefix(log, self.start_step + 1)
        scenario_name = f"{name}@{self.start_step * cfg.sim_dt_s:g}s"
        return build_scenario(start, history, scenario_name, name, k, self.seed, self.steps)


def build_scenario(
    start: Simulator,
    history: SceneLog,
    name: str,
    scene_name: str,
    scene_index: int,
    seed: int,
    steps: int,
) -> Scenario:
    """A Scenario from the world at its start and the log up to it (its last frame is the
    start): drives the reference run (expert ego, per-agent streams `[seed, 2, scene_index]`)."""
    sim = copy.deepcopy(start)
    sim.use_agent_streams(reference_stream_key(seed, scene_index))
    n = steps + 1 + round(REFERENCE_TAIL_S / sim.dt)
    rec = SceneRecorder(n, len(sim.vehicles) - 1, sim.statics, sim.peds)
    lanes: list[int] = []
    junction = np.full(n, -1, dtype=np.int64)
    granted = np.zeros(n, dtype=bool)
    approach = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        rec.record(i, sim)
        if i <= steps and (not lanes or lanes[-1] != sim.ego.lane):
            lanes.append(sim.ego.lane)
        junction[i], granted[i] = ego_junction_state(sim)
        approach[i] = sim.ego.junction
        if i < n - 1:
            sim.step()
    start_step = history.num_steps - 1
    t_start = history.timestamp_us(start_step)
    return Scenario(
        name=name,
        scene_name=scene_name,
        scene_index=scene_index,
        seed=seed,
        start_step=start_step,
        steps=steps,
        start=start,
        history=history,
        reference=rec.scene_log(sim, scene_name, t_start),
        route_lanes=lanes,
        reference_junction=junction,
        reference_granted=granted,
        reference_approach=approach,
    )


def scenario_from_world(
    sim: Simulator, name: str, history_steps: int, steps: int, seed: int = 0
) -> Scenario:
    """A hand-made scenario (tests, named scenes): `sim` runs `history_steps` steps from its
    current state as the history, and the scenario starts there."""
    rec = SceneRecorder(history_steps + 1, len(sim.vehicles) - 1, sim.statics, sim.peds)
    for k in range(history_steps + 1):
        rec.record(k, sim)
        if k < history_steps:
            sim.step()
    history = rec.scene_log(sim, "scene-0001", 0)
    return build_scenario(copy.deepcopy(sim), history, name, "scene-0001", 0, seed, steps)


def _run_with_snapshot(
    sim: Simulator, name: str, t0_us: int, n: int, snapshot_step: int
) -> tuple[SceneLog, Simulator]:
    """`Simulator.run` (the same log, step for step) plus a copy of the world at
    `snapshot_step` (taken after that step is recorded, before it is stepped)."""
    while sim.t_s < -1e-9:
        sim.step()
    rec = SceneRecorder(n, len(sim.vehicles) - 1, sim.statics, sim.peds)
    snapshot = sim
    for k in range(n):
        rec.record(k, sim)
        if k == snapshot_step:
            snapshot = copy.deepcopy(sim)
        sim.step()
    return rec.scene_log(sim, name, t0_us), snapshot


def _prefix(log: SceneLog, n: int) -> SceneLog:
    """The first n steps of a log."""
    e, a = log.ego, log.agents
    ego = type(e)(*(getattr(e, f)[:n] for f in e.__dataclass_fields__))
    agents = type(a)(
        category=a.category,
        size_wlh_m=a.size_wlh_m,
        xy=a.xy[:, :n],
        z_m=a.z_m,
        yaw=a.yaw[:, :n],
        speed_mps=a.speed_mps[:, :n],
        present=a.present[:, :n],
        attribute=a.attribute[:, :n],
    )
    return SceneLog(
        log.name,
        log.description,
        log.location,
        log.t0_us,
        log.dt_s,
        log.keyframe_every,
        ego,
        agents,
    )
