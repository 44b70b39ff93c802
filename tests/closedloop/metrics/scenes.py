"""Named hand-made scenes for the closed-loop metric tests: roads, ego tracks, agents.

straight_two_way_road: x in [0, 200] m, lane 0 eastbound (centre y = -1.75), lane 1
westbound (centre y = +1.75), 3.5 m lanes, drivable y in [-3.5, 3.5], limit 10 m/s.
road_through_junction: lane 0 east x in [0, 50], connector 1 x in [50, 70] inside the
junction square x in [50, 70], y in [-10, 10], lane 2 east x in [70, 120]; 0 -> 1 -> 2.
The ego is the nuScenes car: 4.084 x 1.85 m, box centre 1.3 m ahead of the rear axle.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon, box

from ppad_opt.closedloop.metrics import LaneArea, RoadIndex
from ppad_opt.closedloop.tracks import AgentTracks, EgoTrack, JunctionTrace, ScenarioTrace
from ppad_opt.world.generate import build_map
from ppad_opt.world.presets import TINY
from ppad_opt.world.road_map import RoadMap

DT = 0.1
EGO_L, EGO_W, EGO_AXLE = 4.084, 1.85, 1.3
LANE_W = 3.5
LIMIT = 10.0
CAR_WLH = (1.92, 4.62, 1.69)
CONE_WLH = (0.47, 0.45, 0.78)


def straight_two_way_road() -> RoadIndex:
    east = LaneArea.from_centerline(np.array([[0.0, -1.75], [200.0, -1.75]]), LANE_W, LIMIT)
    west = LaneArea.from_centerline(np.array([[200.0, 1.75], [0.0, 1.75]]), LANE_W, LIMIT)
    return RoadIndex(box(0.0, -3.5, 200.0, 3.5), (east, west))


def road_through_junction() -> RoadIndex:
    a = LaneArea.from_centerline(np.array([[0.0, -1.75], [50.0, -1.75]]), LANE_W, LIMIT,
                                 successors=(1,))  # fmt: skip
    c = LaneArea.from_centerline(np.array([[50.0, -1.75], [70.0, -1.75]]), LANE_W, LIMIT,
                                 is_connector=True, successors=(2,))  # fmt: skip
    b = LaneArea.from_centerline(np.array([[70.0, -1.75], [120.0, -1.75]]), LANE_W, LIMIT)
    square = box(50.0, -10.0, 70.0, 10.0)
    drivable = box(0.0, -3.5, 120.0, 0.0).union(square)
    return RoadIndex(drivable, (a, c, b), (Polygon(square.exterior.coords),))


def ego_track(
    xy: np.ndarray,
    yaw: np.ndarray | float = 0.0,
    speed: np.ndarray | float | None = None,
    accel: np.ndarray | float = 0.0,
) -> EgoTrack:
    """An ego rear-axle track (N, 2); speed defaults to the finite-difference speed."""
    xy = np.asarray(xy, dtype=np.float64)
    n = xy.shape[0]
    if speed is None:
        d = np.hypot(*np.diff(xy, axis=0).T) / DT
        speed = np.concatenate([d[:1], d]) if n > 1 else np.zeros(1)
    return EgoTrack(
        xy=xy,
        yaw=np.broadcast_to(np.asarray(yaw, dtype=np.float64), (n,)).copy(),
        speed_mps=np.broadcast_to(np.asarray(speed, dtype=np.float64), (n,)).copy(),
        accel_mps2=np.broadcast_to(np.asarray(accel, dtype=np.float64), (n,)).copy(),
        steer_rad=np.zeros(n),
        dt_s=DT,
        length_m=EGO_L,
        width_m=EGO_W,
        rear_axle_to_center_m=EGO_AXLE,
    )


def straight_line(x0: float, y: float, speed: float, n: int) -> np.ndarray:
    """(n, 2) points from (x0, y) moving along +x at `speed` [m/s] (negative: along -x)."""
    return np.stack([x0 + speed * DT * np.arange(n), np.full(n, y)], axis=-1)


@dataclass(frozen=True)
class AgentSpec:
    """One agent of a scene: xy (N, 2) moving or (2,) standing [m]; yaw [rad]; speed [m/s]."""

    category: str
    wlh: tuple[float, float, float]
    xy: np.ndarray
    yaw: float
    speed: float
    static: bool = False


def agent(
    category: str,
    wlh: tuple[float, float, float],
    xy: np.ndarray,
    yaw: float,
    speed: float,
    static: bool = False,
) -> AgentSpec:
    return AgentSpec(category, wlh, np.asarray(xy, dtype=np.float64), yaw, speed, static)


def agent_tracks(specs: list[AgentSpec], n: int) -> AgentTracks:
    """AgentTracks of `agent(...)` specs over n steps."""
    a = len(specs)
    return AgentTracks(
        category=tuple(s.category for s in specs),
        size_wlh_m=np.array([s.wlh for s in specs], dtype=np.float64).reshape(a, 3),
        xy=np.array([np.broadcast_to(s.xy, (n, 2)) for s in specs]).reshape(a, n, 2),
        yaw=np.array([[s.yaw] * n for s in specs]).reshape(a, n),
        speed_mps=np.array([[s.speed] * n for s in specs]).reshape(a, n),
        present=np.ones((a, n), dtype=bool),
        static=np.array([s.static for s in specs], dtype=bool),
    )


def trace(
    ego: EgoTrack,
    agents: AgentTracks | None = None,
    expert: EgoTrack | None = None,
    junction: JunctionTrace | None = None,
    name: str = "scene-0001@0s",
) -> ScenarioTrace:
    """A scenario; the expert defaults to the ego and the route to the expert's path."""
    n = len(ego)
    expert = ego if expert is None else expert
    return ScenarioTrace(
        name=name,
        ego=ego,
        agents=agent_tracks([], n) if agents is None else agents,
        expert=expert,
        route_xy=expert.xy.copy(),
        junction=junction
        if junction is not None
        else JunctionTrace(np.full(n, -1), np.zeros(n, dtype=bool)),
    )


@functools.lru_cache(maxsize=1)
def tiny_world_road() -> tuple[RoadMap, RoadIndex]:
    """The `tiny` preset's map (seed 0) and its RoadIndex, built once per test session."""
    road_map, _ = build_map(TINY, 0)
    return road_map, RoadIndex.from_road_map(road_map)
