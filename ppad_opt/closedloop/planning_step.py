"""One planning call of the loop: the planner on the live frames, optionally the refine layer
on its plan, and the tracker's new reference.

Refinement (`--refine`) uses the refine layer exactly as `ppad refine` does
(`ppad_opt.jobs.refine.refine_input`): obstacles are the planner's own forecasts
(`predicted`; a planner without forecasts is refined against kinematics and road boundaries
only) or the agents' true futures (`gt`, an upper bound: in non-reactive mode the replayed
log, in reactive mode the world run 3 s ahead on a copy with the ego following the raw plan).
An accepted refinement is tracked at its 0.1 s knots as they are: their poses, and their speed
and acceleration (fed forward, `lqr.Reference`), rather than a speed fitted to the poses. A
fallback tracks the raw plan as the raw variant does (waypoints, the LQR's speed regulator),
with the refiner's status recorded either way. (Tracking a fallback at the knots of the raw
plan's densification instead was tried: their acceleration starts wherever the spline puts it,
not at the ego's, and the switch gave a 19 m/s^3 jerk where the regulator gives 11.)

A planner with `uses_route` (`pdm-closed`) is also given the route ahead (`route_ahead`): the
scenario route from the projection of the ego's rear axle to `ROUTE_AHEAD_M` ahead, in the
current record's planning frame.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Literal, cast

import numpy as np

from ppad_opt.closedloop.bicycle import BicycleState
from ppad_opt.closedloop.frames import LiveFrames
from ppad_opt.closedloop.loop_planners import LoopPlanner
from ppad_opt.closedloop.lqr import Reference
from ppad_opt.closedloop.plan_reference import plan_reference
from ppad_opt.closedloop.route import Route
from ppad_opt.closedloop.scenario import Scenario
from ppad_opt.geometry import invert_rigid, transform_points, transform_yaw
from ppad_opt.types import AgentFutures, SampleRecord, Trajectory

__all__ = [
    "PLAN_DT_S",
    "LoopRefiner",
    "PlannerCall",
    "global_from_lidar",
    "plan_step",
    "route_ahead",
]

PLAN_DT_S = 0.5
ROUTE_AHEAD_M = 60.0  # [m] route handed to a `uses_route` planner
ROUTE_STEP_M = 0.5  # [m] its point spacing
FUTURE_STEPS = 6
Obstacles = Literal["predicted", "gt"]


@dataclass(frozen=True)
class PlannerCall:
    """One planning step: step (after the start); status ("ok" or "planner failure: ...");
    planner_s: the planner's wall time [s]; refine_status: the refiner's status (None without
    refinement or when the planner failed); refine_s: its wall time [s]."""

    step: int
    status: str
    planner_s: float
    refine_status: str | None = None
    refine_s: float = 0.0


@dataclass
class LoopRefiner:
    """The refine layer in the loop: `refiner` (a `refine` Refiner) and the obstacle source."""

    refiner: Any
    obstacles: Obstacles = "predicted"


def global_from_lidar(rear_xy: np.ndarray, yaw: float, lidar_to_ego: np.ndarray) -> np.ndarray:
    """(4, 4) LiDAR -> map of an ego pose (rear axle on the ground, yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    e2g = np.array([[c, -s, 0, rear_xy[0]], [s, c, 0, rear_xy[1]], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    return e2g @ lidar_to_ego


def expert_future(
    record: SampleRecord, scenario: Scenario, i: int, lidar_to_ego: np.ndarray, stride: int
) -> Trajectory:
    """The reference expert's LiDAR origins at t_i + 0.5 s k (k = 1..6) in the record's frame."""
    ref = scenario.reference.ego
    steps = i + stride * np.arange(1, FUTURE_STEPS + 1)
    valid = steps < len(ref.xy)
    steps = np.minimum(steps, len(ref.xy) - 1)
    origins = np.stack(
        [global_from_lidar(ref.xy[k], float(ref.yaw[k]), lidar_to_ego)[:3, 3] for k in steps]
    )
    local = transform_points(
        np.asarray(invert_rigid(record.ego_to_global @ record.lidar_to_ego)), origins
    )[:, :2]
    return Trajectory(local, valid, PLAN_DT_S)


def route_ahead(route: Route, record: SampleRecord, ahead_m: float = ROUTE_AHEAD_M) -> np.ndarray:
    """(R, 2) [m] the route from the projection of the record's ego (rear axle) to `ahead_m`
    ahead (less at the route's end: the last segment at least), in its planning frame, at the
    LiDAR's height as plans are (`plan_reference` reads them at z = 0 of the LiDAR frame)."""
    s = float(route.progress_m(record.ego_to_global[:2, 3][None])[0])
    end = min(s + ahead_m, route.length_m)
    if end - s > ROUTE_STEP_M:
        xy = route.line.slice(s, end, ROUTE_STEP_M).xy
    else:
        xy = route.line.xy[-2:]
    global_from_lidar = record.ego_to_global @ record.lidar_to_ego
    pts = np.concatenate([xy, np.full((len(xy), 1), global_from_lidar[2, 3])], axis=1)
    lidar_from_global = np.asarray(invert_rigid(global_from_lidar))
    return np.asarray(transform_points(lidar_from_global, pts))[:, :2]


def agent_futures_from(
    record: SampleRecord, xy: np.ndarray, yaw: np.ndarray, present: np.ndarray
) -> AgentFutures:
    """The record's agents' futures from map-frame tracks: xy (A, 6, 2), yaw (A, 6), present
    (A, 6) indexed by AgentLog index (the records' `agent-<index>` instance tokens)."""
    idx = np.array([int(t.rsplit("-", 1)[1]) for t in record.agents.instance_token], dtype=int)
    lidar_from_global = np.asarray(invert_rigid(record.ego_to_global @ record.lidar_to_ego))
    n = len(idx)
    pts = np.concatenate([xy[idx], np.zeros((n, FUTURE_STEPS, 1))], axis=-1).reshape(-1, 3)
    local = transform_points(lidar_from_global, pts)[:, :2].reshape(n, FUTURE_STEPS, 2)
    local_yaw = np.asarray(transform_yaw(lidar_from_global, yaw[idx]))
    return AgentFutures(local, local_yaw.reshape(n, FUTURE_STEPS), present[idx].copy(), PLAN_DT_S)


def plan_step(
    planner: LoopPlanner,
    frames: LiveFrames,
    scenario: Scenario,
    g: int,
    i: int,
    t: float,
    state: BicycleState,
    last: Reference | None,
    refiner: LoopRefiner | None,
    true_futures: Any = None,
) -> tuple[Reference, PlannerCall]:
    """One planning call at scene step g (= start + i, time t), timed, failures caught.

    true_futures: with `refiner.obstacles == "gt"`, a callable (record, raw Reference) ->
    AgentFutures of the record's agents."""
    ctx = frames.ctx
    lidar_to_ego, stride = ctx.lidar_to_ego, scenario.history.keyframe_every
    lidar_ahead = float(lidar_to_ego[0, 3])
    rear = np.array([state.x_m, state.y_m])
    t0 = time.perf_counter()
    try:
        queue, valid = frames.queue(g, planner.queue_length)
        if planner.privileged:
            future = expert_future(queue[-1], scenario, i, lidar_to_ego, stride)
            queue[-1] = replace(queue[-1], ego_future=future)
        data_cfg = planner.data_config
        images = frames.images(queue, data_cfg) if data_cfg and data_cfg.uses_images else None
        if getattr(planner, "uses_route", False):
            route_xy = route_ahead(frames.route, queue[-1])
            plan = cast(Any, planner).plan(queue, valid, images, route_xy=route_xy)
        else:
            plan = planner.plan(queue, valid, images)
        xy = np.asarray(plan.ego_plan, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 1:
            raise ValueError(f"plan of shape {xy.shape}, expected (T, 2)")
        if not np.isfinite(xy).all():
            raise ValueError("plan has non-finite values")
        g_l = queue[-1].ego_to_global @ queue[-1].lidar_to_ego
        ref = plan_reference(xy, PLAN_DT_S, g_l, t, rear, state.yaw_rad, lidar_ahead)
    except Exception as err:
        status = f"planner failure: {type(err).__name__}: {err}"
        fallback = last if last is not None else _stand_still(rear, state.yaw_rad, t)
        return fallback, PlannerCall(i, status, time.perf_counter() - t0)
    planner_s = time.perf_counter() - t0
    if refiner is None:
        return ref, PlannerCall(i, "ok", planner_s)
    return _refined(
        refiner, queue[-1], plan, ref, g_l, t, rear, state, lidar_ahead, i, planner_s, true_futures
    )


def _refined(
    refiner: LoopRefiner,
    record: SampleRecord,
    plan: Any,
    raw: Reference,
    g_l: np.ndarray,
    t: float,
    rear: np.ndarray,
    state: BicycleState,
    lidar_ahead: float,
    i: int,
    planner_s: float,
    true_futures: Any,
) -> tuple[Reference, PlannerCall]:
    from ppad_opt.jobs.refine import refine_input
    from ppad_opt.refine_status import FALLBACK_PREFIX

    t0 = time.perf_counter()
    if refiner.obstacles == "gt":
        record = replace(record, agent_futures=true_futures(record, raw))
    result = refiner.refiner.refine(refine_input(record, plan, refiner.obstacles))
    refine_s = time.perf_counter() - t0
    if not result.found:
        status = f"{FALLBACK_PREFIX}{result.fallback_reason}"
        return raw, PlannerCall(i, "ok", planner_s, status, refine_s)
    knots = np.asarray(result.xy, dtype=np.float64)
    velocity = np.asarray(result.velocity_mps, dtype=np.float64)
    accel = np.asarray(result.accel_mps2, dtype=np.float64)
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    along = np.where(speed[:, None] > 1e-3, velocity / np.maximum(speed, 1e-3)[:, None], 0.0)
    lon_accel = (accel * along).sum(axis=1)  # along the velocity: the bicycle's acceleration
    dt = float(result.t_s[1] - result.t_s[0])
    ref = plan_reference(knots[1:], dt, g_l, t, rear, state.yaw_rad, lidar_ahead, speed, lon_accel)
    return ref, PlannerCall(i, "ok", planner_s, str(result.status), refine_s)


def _stand_still(rear: np.ndarray, yaw: float, t: float) -> Reference:
    """The reference before any valid plan: stay where it is."""
    return Reference(np.array([t, t + 3.0]), np.stack([rear, rear]), np.array([yaw, yaw]))
