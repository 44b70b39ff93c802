"""Pedestrians walking the sidewalk network, waiting, crossing at zebras and jaywalking.

A pedestrian steps onto a zebra only when every vehicle approaching it can still stop
comfortably (gap acceptance, decided by the simulator's `GapCheck`); from then on vehicles
must yield. Jaywalkers leave a sidewalk stretch straight across the road, only into a
generous gap, and vehicles brake for them as for any obstacle in their lane.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import numpy as np

from ppad_opt.world.polyline import Polyline
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.world_config import TrafficConfig

# GapCheck(road_id, crossing_id or -1 for a jaywalk, position (2,)) -> True if safe to go
GapCheck = Callable[[int, int, np.ndarray], bool]


class PedMode(Enum):
    WALK = "walk"  # on a network edge
    WAIT = "wait"  # standing at a node before `next_edge`
    JAYWALK = "jaywalk"  # on a one-off path across a road


@dataclass
class Pedestrian:
    """A walker. On an edge, s runs along the edge path in the walking direction."""

    id: int
    category: str
    size_wlh: np.ndarray
    edge: int
    forward: bool
    s: float
    desired_speed: float
    mode: PedMode = PedMode.WALK
    speed: float = 0.0
    yaw: float = 0.0
    wait_s: float = 0.0
    next_edge: int = -1
    path: Polyline | None = None  # the jaywalk path
    exit_edge: int = -1  # sidewalk stretch a jaywalk ends on, walked from exit_s
    exit_s: float = 0.0
    exit_forward: bool = True
    jaywalk_checked: bool = False
    xy: np.ndarray | None = None  # position after the last step (cache)
    rng: np.random.Generator | None = None  # its own stream (closed loop), else the model's


class PedestrianModel:
    """Steps all pedestrians of a road map."""

    def __init__(self, road_map: RoadMap, cfg: TrafficConfig, rng: np.random.Generator) -> None:
        self.road_map = road_map
        self.cfg = cfg
        self.rng = rng
        self.edges_at: dict[int, list[int]] = {}
        for e in road_map.ped_edges:
            self.edges_at.setdefault(e.node_a, []).append(e.id)
            self.edges_at.setdefault(e.node_b, []).append(e.id)

    # ------------------------------------------------------------------ geometry queries
    def _edge_path(self, ped: Pedestrian) -> Polyline:
        return (
            ped.path
            if ped.mode is PedMode.JAYWALK and ped.path
            else self.road_map.ped_edges[ped.edge].path
        )

    def position(self, ped: Pedestrian) -> np.ndarray:
        """(2,) map-frame position."""
        path = self._edge_path(ped)
        if ped.mode is PedMode.JAYWALK:
            return np.array(path.point_at(ped.s))
        return np.array(path.point_at(ped.s if ped.forward else path.length - ped.s))

    def on_road(self, ped: Pedestrian) -> int:
        """Road id whose carriageway the pedestrian is on (zebra or jaywalk), else -1."""
        if ped.mode is PedMode.JAYWALK:
            return self.road_map.ped_edges[ped.exit_edge].road_id
        edge = self.road_map.ped_edges[ped.edge]
        return edge.road_id if edge.crossing_id >= 0 and ped.mode is PedMode.WALK else -1

    def committed_crossing(self, ped: Pedestrian) -> int:
        """Zebra the pedestrian is walking on, else -1."""
        if ped.mode is not PedMode.WALK:
            return -1
        return self.road_map.ped_edges[ped.edge].crossing_id

    # ------------------------------------------------------------------ stepping
    def step(self, peds: list[Pedestrian], dt: float, gap_ok: GapCheck) -> None:
        for ped in peds:
            before = ped.xy if ped.xy is not None else self.position(ped)
            if ped.mode is PedMode.WAIT:
                self._wait(ped, dt, gap_ok)
            if ped.mode is PedMode.WAIT:
                ped.speed = 0.0
                continue
            ped.speed = ped.desired_speed
            ped.s += ped.speed * dt
            path = self._edge_path(ped)
            if ped.s >= path.length:
                self._arrive(ped)
            elif ped.mode is PedMode.WALK:
                self._maybe_jaywalk(ped, gap_ok)
            after = ped.xy = self.position(ped)
            dx, dy = after[0] - before[0], after[1] - before[1]
            if dx * dx + dy * dy > 1e-8:
                ped.yaw = math.atan2(dy, dx)

    def _wait(self, ped: Pedestrian, dt: float, gap_ok: GapCheck) -> None:
        ped.wait_s -= dt
        if ped.wait_s > 0.0:
            return
        edge = self.road_map.ped_edges[ped.next_edge]
        if edge.crossing_id >= 0 and not gap_ok(edge.road_id, edge.crossing_id, self.position(ped)):
            return
        node = self._reached_node(ped)
        ped.edge, ped.s, ped.forward = edge.id, 0.0, edge.node_a == node
        ped.mode, ped.next_edge, ped.jaywalk_checked = PedMode.WALK, -1, False

    def _reached_node(self, ped: Pedestrian) -> int:
        e = self.road_map.ped_edges[ped.edge]
        return e.node_b if ped.forward else e.node_a

    def _arrive(self, ped: Pedestrian) -> None:
        if ped.mode is PedMode.JAYWALK:
            ped.mode, ped.edge, ped.path = PedMode.WALK, ped.exit_edge, None
            ped.s, ped.forward = ped.exit_s, ped.exit_forward
            ped.jaywalk_checked = True
            return
        ped.s = self.road_map.ped_edges[ped.edge].path.length
        node = self._reached_node(ped)
        options = [e for e in self.edges_at.get(node, []) if e != ped.edge] or [ped.edge]
        rng = ped.rng if ped.rng is not None else self.rng
        ped.next_edge = options[int(rng.integers(len(options)))]
        ped.mode = PedMode.WAIT
        ped.wait_s = (
            float(rng.uniform(1.0, 6.0)) if rng.random() < self.cfg.pedestrian_wait_prob else 0.0
        )

    def _maybe_jaywalk(self, ped: Pedestrian, gap_ok: GapCheck) -> None:
        """Once per sidewalk stretch, with jaywalk_prob, cross straight over the road."""
        edge = self.road_map.ped_edges[ped.edge]
        if ped.jaywalk_checked or edge.road_id < 0 or edge.crossing_id >= 0:
            return
        if ped.s < 0.4 * edge.path.length:
            return
        ped.jaywalk_checked = True
        rng = ped.rng if ped.rng is not None else self.rng
        if rng.random() >= self.cfg.jaywalk_prob:
            return
        here = self.position(ped)
        if not gap_ok(edge.road_id, -1, here):
            return
        road = self.road_map.roads[edge.road_id]
        s_ref = float(road.reference.project(here[None])[0][0])
        d_mid = road.half_width_m + road.sidewalk_width_m / 2
        far = road.reference.interpolate(s_ref) - edge.side * d_mid * road.reference.normal(s_ref)
        target = next(
            (
                e
                for e in self.road_map.ped_edges
                if e.road_id == road.id
                and e.side == -edge.side
                and e.s_range[0] <= s_ref <= e.s_range[1]
            ),
            None,
        )
        if target is None:
            return
        ped.mode, ped.path, ped.s = (
            PedMode.JAYWALK,
            Polyline.from_points(np.stack([here, far])),
            0.0,
        )
        ped.exit_edge = target.id
        ped.exit_s = float(target.path.project(far[None])[0][0])
        ped.exit_forward = bool(rng.random() < 0.5)
        if not ped.exit_forward:
            ped.exit_s = target.path.length - ped.exit_s
