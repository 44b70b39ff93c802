"""Drive one scenario: every `replan_every_s` the planner plans on the live frame (and the
refine layer refines the plan, in the `refined` variant), the LQR tracker follows the plan with
the kinematic bicycle at the 0.1 s step, and the world steps with the ego where the bicycle put
it (reactive) or replays the reference run (non-reactive).

Order within a step i (time t_i): place the ego in the world -> record the world at t_i ->
plan (on a replanning step) -> tracker command -> the world steps to t_{i+1} reacting to the
ego at t_i -> the bicycle moves the ego to t_{i+1}. A planner that raises or returns a
non-finite plan is a *planner failure* (`planning_step`): the step is recorded with its error,
the ego keeps following its last valid plan (on the very first call: a plan to stand still
where it is), and the scenario goes on.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ppad_opt.closedloop.bicycle import BicycleState, propagate
from ppad_opt.closedloop.context import LoopContext
from ppad_opt.closedloop.frames import LiveFrames
from ppad_opt.closedloop.live_log import LiveLog
from ppad_opt.closedloop.loop_planners import LoopPlanner
from ppad_opt.closedloop.lqr import Reference
from ppad_opt.closedloop.planning_step import (
    FUTURE_STEPS,
    LoopRefiner,
    PlannerCall,
    agent_futures_from,
    plan_step,
)
from ppad_opt.closedloop.route import Route
from ppad_opt.closedloop.scenario import Scenario, ego_junction_state
from ppad_opt.closedloop.tracks import AgentTracks, EgoTrack, JunctionTrace, ScenarioTrace
from ppad_opt.types import AgentFutures, SampleRecord
from ppad_opt.world.external_ego import ExternalEgo, LaneLocator
from ppad_opt.world.simulator import SceneRecorder, Simulator

__all__ = ["ScenarioRun", "drive"]


@dataclass(frozen=True)
class ScenarioRun:
    """A driven scenario: the trace the metrics score, the planner calls, the variant."""

    trace: ScenarioTrace
    calls: tuple[PlannerCall, ...]
    variant: str

    @property
    def planner_failures(self) -> int:
        return sum(c.status != "ok" for c in self.calls)


def drive(
    scenario: Scenario,
    planner: LoopPlanner,
    ctx: LoopContext,
    reactive: bool = True,
    refiner: LoopRefiner | None = None,
) -> ScenarioRun:
    """Drive `scenario` with `planner` (module docstring): the `raw` variant, or the `refined`
    one when a refiner is given."""
    cfg, dt = ctx.world_cfg, ctx.world_cfg.sim_dt_s
    steps, start = scenario.steps, scenario.start_step
    replan = max(1, round(ctx.replan_every_s / dt))
    stride = scenario.history.keyframe_every
    route = Route(scenario.reference.ego.xy[: steps + 1])
    log = LiveLog(scenario.history, steps)
    frames = LiveFrames(ctx, log, scenario, route)
    h = scenario.history.ego
    state = BicycleState(
        x_m=float(h.xy[-1, 0]),
        y_m=float(h.xy[-1, 1]),
        yaw_rad=float(h.yaw[-1]),
        speed_mps=float(h.speed_mps[-1]),
        accel_mps2=float(h.accel_mps2[-1]),
        steer_rad=float(h.steer_rad[-1]) / cfg.ego_vehicle.steering_ratio,
    )
    sim = scenario.fresh_world()
    locator = LaneLocator(sim.road_map, sim.tables)
    if reactive:
        ext = sim.drive_ego_externally(scenario.route_lanes)
    else:  # lane matching only, for the junction trace
        ext = ExternalEgo(locator, copy.deepcopy(sim.ego), scenario.route_lanes)
    rec = SceneRecorder(steps + 1, len(sim.vehicles) - 1, sim.statics, sim.peds)
    n_static = len(sim.statics)
    static = np.zeros(len(scenario.history.agents), dtype=bool)
    static[len(sim.vehicles) - 1 : len(sim.vehicles) - 1 + n_static] = True
    ego_rows = np.zeros((steps + 1, 5))  # x, y, yaw, speed, accel
    steer = np.zeros(steps + 1)
    junction = np.full(steps + 1, -1, dtype=np.int64)
    granted = np.zeros(steps + 1, dtype=bool)
    calls: list[PlannerCall] = []
    reference: Reference | None = None
    ra = cfg.ego_vehicle.rear_axle_to_center_m
    for i in range(steps + 1):
        g, t = start + i, i * dt
        heading = np.array([math.cos(state.yaw_rad), math.sin(state.yaw_rad)])
        rear = np.array([state.x_m, state.y_m])
        ext.place(rear + ra * heading, state.yaw_rad, state.speed_mps, state.accel_mps2)
        if reactive:
            rec.record(i, sim)
            ax, ayaw, aspeed, aattr = rec.xy[:, i], rec.yaw[:, i], rec.speed[:, i], rec.attr[:, i]
            junction[i], now_granted = ego_junction_state(sim)
        else:
            ragents = scenario.reference.agents
            ax, ayaw = ragents.xy[:, i], ragents.yaw[:, i]
            aspeed, aattr = ragents.speed_mps[:, i], ragents.attribute[:, i]
            junction[i] = sim.road_map.lanes[ext.ego.lane].intersection_id
            now_granted = _replayed_grant(scenario, i, int(ext.ego.junction))
        granted[i] = granted[i - 1] if junction[i] >= 0 and i > 0 else now_granted
        if i > 0:
            log.set_agents(g, ax, ayaw, aspeed, aattr)
            yaw_rate = state.speed_mps * math.tan(state.steer_rad) / ctx.bicycle.wheelbase_m
            log.set_ego(
                g,
                rear,
                state.yaw_rad,
                state.speed_mps,
                state.accel_mps2,
                yaw_rate,
                state.steer_rad * cfg.ego_vehicle.steering_ratio,
            )
        ego_rows[i] = (state.x_m, state.y_m, state.yaw_rad, state.speed_mps, state.accel_mps2)
        steer[i] = state.steer_rad
        if i == steps:
            break
        if i % replan == 0:
            futures = _true_futures(scenario, i, stride, sim if reactive else None, ext, state, ctx)
            reference, call = plan_step(
                planner, frames, scenario, g, i, t, state, reference, refiner, futures
            )
            calls.append(call)
        assert reference is not None
        accel, steer_rate = ctx.tracker.command(state, t, reference)
        if reactive:
            sim.step()
        state = propagate(state, accel, steer_rate, dt, ctx.bicycle)
    trace = _trace(scenario, ego_rows, steer, log, static, route, junction, granted, ctx)
    return ScenarioRun(trace, tuple(calls), "raw" if refiner is None else "refined")


def _true_futures(
    scenario: Scenario,
    i: int,
    stride: int,
    sim: Simulator | None,
    ext: ExternalEgo,
    state: BicycleState,
    ctx: LoopContext,
) -> Callable[[SampleRecord, Reference], AgentFutures]:
    """`--obstacles gt`: the agents' futures at t_i + 0.5 s k, k = 1..6, for a record. Without
    a world (non-reactive) the replayed reference; with one, a copy of the world run ahead
    with the ego following the raw plan (the agents react to that plan)."""
    steps = i + stride * np.arange(1, FUTURE_STEPS + 1)

    def replayed(record: SampleRecord, raw: Reference) -> AgentFutures:
        agents = scenario.reference.agents
        k = np.minimum(steps, agents.xy.shape[1] - 1)
        present = agents.present[:, k] & (steps < agents.xy.shape[1])[None]
        return agent_futures_from(record, agents.xy[:, k], agents.yaw[:, k], present)

    def simulated(record: SampleRecord, raw: Reference) -> AgentFutures:
        assert sim is not None
        world = copy.deepcopy(sim)
        assert world.external is not None
        horizon = stride * FUTURE_STEPS
        rec = SceneRecorder(horizon + 1, len(world.vehicles) - 1, world.statics, world.peds)
        s, dt, ra = state, ctx.world_cfg.sim_dt_s, ctx.world_cfg.ego_vehicle.rear_axle_to_center_m
        for k in range(horizon + 1):
            if k > 0:
                heading = np.array([math.cos(s.yaw_rad), math.sin(s.yaw_rad)])
                world.external.place(
                    np.array([s.x_m, s.y_m]) + ra * heading, s.yaw_rad, s.speed_mps, s.accel_mps2
                )
            rec.record(k, world)
            if k < horizon:
                accel, rate = ctx.tracker.command(s, (i + k) * dt, raw)
                world.step()
                s = propagate(s, accel, rate, dt, ctx.bicycle)
        at = stride * np.arange(1, FUTURE_STEPS + 1)
        present = np.ones((rec.xy.shape[0], FUTURE_STEPS), dtype=bool)
        return agent_futures_from(record, rec.xy[:, at], rec.yaw[:, at], present)

    return replayed if sim is None else simulated


def _replayed_grant(scenario: Scenario, i: int, junction: int) -> bool:
    """Non-reactive mode: whether the ego holds a grant for the junction it approaches at step
    i (`junction`, -1 for none): it may enter junction j if by step i of the reference
    run the expert held a grant for j or had entered it (from then on the replayed agents make
    room for it)."""
    if junction < 0:
        return False
    k = slice(0, i + 1)
    granted = (scenario.reference_approach[k] == junction) & scenario.reference_granted[k]
    return bool((granted | (scenario.reference_junction[k] == junction)).any())


def _trace(
    scenario: Scenario,
    ego_rows: np.ndarray,
    steer: np.ndarray,
    log: LiveLog,
    static: np.ndarray,
    route: Route,
    junction: np.ndarray,
    granted: np.ndarray,
    ctx: LoopContext,
) -> ScenarioTrace:
    ev, dt = ctx.world_cfg.ego_vehicle, ctx.world_cfg.sim_dt_s
    ego = EgoTrack(
        xy=ego_rows[:, :2].copy(),
        yaw=ego_rows[:, 2].copy(),
        speed_mps=ego_rows[:, 3].copy(),
        accel_mps2=ego_rows[:, 4].copy(),
        steer_rad=steer.copy(),
        dt_s=dt,
        length_m=ev.length_m,
        width_m=ev.width_m,
        rear_axle_to_center_m=ev.rear_axle_to_center_m,
    )
    r, n = scenario.reference.ego, scenario.steps + 1
    expert = EgoTrack(
        xy=r.xy[:n].copy(),
        yaw=np.unwrap(r.yaw[:n]),
        speed_mps=r.speed_mps[:n].copy(),
        accel_mps2=r.accel_mps2[:n].copy(),
        steer_rad=r.steer_rad[:n] / ev.steering_ratio,
        dt_s=dt,
        length_m=ev.length_m,
        width_m=ev.width_m,
        rear_axle_to_center_m=ev.rear_axle_to_center_m,
    )
    s = slice(scenario.start_step, scenario.start_step + scenario.steps + 1)
    agents = AgentTracks(
        category=scenario.history.agents.category,
        size_wlh_m=scenario.history.agents.size_wlh_m,
        xy=log.agent_xy[:, s].copy(),
        yaw=log.agent_yaw[:, s].copy(),
        speed_mps=log.agent_speed[:, s].copy(),
        present=log.agent_present[:, s].copy(),
        static=static,
    )
    return ScenarioTrace(
        scenario.name, ego, agents, expert, route.xy, JunctionTrace(junction, granted)
    )
