"""The traffic simulator: steps every agent of a map on a fixed grid and records a SceneLog.

Each step builds one shared view (lane occupancy, pedestrians on carriageways, busy zebras,
junction grants), lets every driver decide on that snapshot, then moves everyone, so the
result does not depend on update order. The ego expert is one of the vehicles.

Two opt-in modes serve the closed loop (`ppad_opt.closedloop`) and leave the worlds that
`ppad world` writes unchanged: `use_agent_streams` gives every agent its own random stream, so
two runs that differ only in the ego's behaviour draw the same decisions for every agent; and
`drive_ego_externally` hands the ego to the caller, who places it every step
(`ExternalEgo.place`) while the others react to its footprint.
"""

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ppad_opt.world.agent_classes import is_cycle
from ppad_opt.world.external_ego import ExternalEgo, LaneLocator
from ppad_opt.world.junction_control import Approach, JunctionControl
from ppad_opt.world.lane_geometry import LaneTables
from ppad_opt.world.pedestrians import GapCheck, Pedestrian, PedestrianModel
from ppad_opt.world.population import Populator, StaticAgent, spawn_ego, spawn_near, spawn_traffic
from ppad_opt.world.road_map import LaneKind, RoadMap
from ppad_opt.world.scene_log import ATTRIBUTE_NAMES, AgentLog, EgoLog, SceneLog
from ppad_opt.world.vehicle_state import TrafficView, Vehicle
from ppad_opt.world.vehicles import (
    advance,
    approach,
    consider_lane_change,
    decide_accel,
    lane_change_other_lane,
    path_ahead,
    plan_movement,
    pose,
)
from ppad_opt.world.world_config import WorldConfig

ATTR = {name: k for k, name in enumerate(ATTRIBUTE_NAMES)}
STOPPED_SPEED_MPS = 0.3
JAYWALK_MIN_DISTANCE_M = 40.0
JAYWALK_MIN_TIME_S = 6.0
COURTESY_WAIT_S = 3.0
SHOWCASE_MOVING = ("vehicle.bus.rigid", "vehicle.truck", "vehicle.motorcycle", "vehicle.bicycle")
YIELD_DECEL_MPS2 = 2.5  # a vehicle needing more than this to stop before a zebra is too close


class Simulator:
    """One scene's world: call `run()` to warm up, simulate and record."""

    def __init__(
        self, road_map: RoadMap, tables: LaneTables, cfg: WorldConfig, rng: np.random.Generator
    ) -> None:
        self.road_map, self.tables, self.cfg, self.rng = road_map, tables, cfg, rng
        self.dt = cfg.sim_dt_s
        self.t_s = -cfg.traffic.warmup_s
        self.junctions = JunctionControl(road_map)
        traffic = cfg.traffic
        self.ego = spawn_ego(road_map, cfg.ego_expert, cfg.ego_vehicle, rng)
        pop = Populator(road_map, traffic, rng)
        self.showcased = cfg.ego_expert.showcase and pop.showcase(self.ego)
        pop.random_construction_zones(traffic.construction_zones)
        pop.fill_parking()
        self.statics: list[StaticAgent] = pop.statics
        self.vehicles: list[Vehicle] = [self.ego]
        if cfg.ego_expert.showcase:
            for cat in SHOWCASE_MOVING:
                veh = spawn_near(
                    road_map, cat, self.ego, self.vehicles, traffic, rng, len(self.vehicles)
                )
                if veh is not None:
                    self.vehicles.append(veh)
        self.vehicles += spawn_traffic(road_map, traffic, self.vehicles, rng, len(self.vehicles))
        self.peds: list[Pedestrian] = pop.pedestrians(first_id=0)
        self.ped_model = PedestrianModel(road_map, traffic, rng)
        self.external: ExternalEgo | None = None
        view = self._view()
        for veh in self.vehicles:
            plan_movement(veh, view)
            veh.v = 0.6 * veh.speed_factor * road_map.lanes[veh.lane].speed_limit_mps
            if veh.idm.desired_speed_mps > 0:
                veh.v = min(veh.v, veh.idm.desired_speed_mps)

    # ------------------------------------------------------------------ closed-loop modes
    def use_agent_streams(self, key: Sequence[int]) -> None:
        """From now on every vehicle and pedestrian draws from its own stream
        `[*key, 0, vehicle id + 1]` / `[*key, 1, pedestrian id]` instead of the shared one."""
        for veh in self.vehicles:
            veh.rng = np.random.default_rng([*key, 0, veh.id + 1])  # the ego is -1
        for ped in self.peds:
            ped.rng = np.random.default_rng([*key, 1, ped.id])

    def drive_ego_externally(self, route: Sequence[int]) -> ExternalEgo:
        """Stop driving the ego: the caller places it before every `step` (see ExternalEgo).
        route: the expert route's lanes, preferred when matching the ego to lanes."""
        self.external = ExternalEgo(LaneLocator(self.road_map, self.tables), self.ego, route)
        x, y, yaw = pose(self.ego, self._view())
        self.external.place(np.array([x, y]), yaw, self.ego.v, self.ego.a)
        return self.external

    def ego_pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) of the ego's box centre [m, rad]."""
        if self.external is not None:
            return self.external.pose()
        return pose(self.ego, self._view())

    # ------------------------------------------------------------------ per-step view
    def _view(self) -> TrafficView:
        occupants: dict[int, list[tuple[float, Vehicle]]] = {}
        geom = self.tables.geom
        for veh in self.vehicles:
            if veh.external:
                continue  # its footprint's proxies stand in for it
            occupants.setdefault(veh.lane, []).append((veh.s, veh))
            other = lane_change_other_lane(veh)
            if other >= 0:
                s_other = veh.s * geom[other].length / geom[veh.lane].length
                occupants.setdefault(other, []).append((s_other, veh))
        for proxy in self.external.proxies if self.external is not None else []:
            occupants.setdefault(proxy.lane, []).append((proxy.s, proxy))
        for lst in occupants.values():
            lst.sort(key=lambda item: item[0])
        obstacles: dict[int, list[float]] = {}
        walkers: dict[int, list[tuple[float, int]]] = {}
        for ped in self.peds:
            road_id = self.ped_model.on_road(ped)
            if road_id < 0:
                continue
            xy = self.ped_model.position(ped)
            self._register_obstacle(road_id, xy, obstacles)
            crossing = self.ped_model.committed_crossing(ped)
            if crossing >= 0:
                d = self._lane_s_of(road_id, xy)[1]
                sign = -1 if ped.forward else 1  # zebra edges run from the +d side to the -d side
                walkers.setdefault(crossing, []).append((d, sign))
        return TrafficView(
            self.road_map,
            self.tables,
            self.junctions,
            occupants,
            obstacles,
            walkers,
            self.t_s,
            self.rng,
        )

    def _lane_s_of(self, road_id: int, xy: np.ndarray) -> tuple[float, float]:
        """(reference s, lateral d) of a point on a road."""
        road = self.road_map.roads[road_id]
        s, d = road.reference.project(xy[None])
        return float(s[0]), float(d[0])

    def _register_obstacle(self, road_id: int, xy: np.ndarray, out: dict[int, list[float]]) -> None:
        road = self.road_map.roads[road_id]
        s_ref, d_ref = self._lane_s_of(road_id, xy)
        span = road.s_end - road.s_start
        for direction, ids in ((1, road.lanes_fwd), (-1, road.lanes_bwd)):
            for lid in ids:
                lane = self.road_map.lanes[lid]
                if abs(d_ref - road.lane_offset_m(lane.index, direction)) < lane.width_m / 2 + 1.0:
                    frac = (
                        (s_ref - road.s_start) / span
                        if direction > 0
                        else (road.s_end - s_ref) / span
                    )
                    out.setdefault(lid, []).append(frac * self.tables.geom[lid].length)

    def _gap_check(self, paths: dict[int, list[tuple[int, float]]]) -> GapCheck:
        """GapCheck for pedestrians: may they step onto this zebra / carriageway now?"""
        lanes, roads, geom = self.road_map.lanes, self.road_map.roads, self.tables.geom

        def ok(road_id: int, crossing_id: int, xy: np.ndarray) -> bool:
            road = roads[road_id]
            s_ref = self._lane_s_of(road_id, xy)[0] if crossing_id < 0 else 0.0
            span = road.s_end - road.s_start
            for veh in self.vehicles:
                for lid, off in paths[id(veh)]:
                    lane = lanes[lid]
                    if lane.kind is not LaneKind.ROAD or lane.road_id != road_id:
                        continue
                    if crossing_id >= 0:
                        hits = [
                            c
                            for c in self.tables.crossings.get(lid, [])
                            if c.crossing_id == crossing_id
                        ]
                        if not hits or off + hits[0].s_exit < 0.0:
                            continue
                        dist = off + hits[0].s_enter - veh.length / 2 - 1.5
                        if dist <= 0.5 or veh.v * veh.v / (2 * dist) > YIELD_DECEL_MPS2:
                            return False
                        if dist < 10.0 and veh.stopped_s > COURTESY_WAIT_S:
                            return False  # let a car that has waited go first
                    else:
                        frac = (
                            (s_ref - road.s_start) / span
                            if lane.direction > 0
                            else (road.s_end - s_ref) / span
                        )
                        dist = off + frac * geom[lid].length
                        if dist > -veh.length and (
                            dist < JAYWALK_MIN_DISTANCE_M or dist < JAYWALK_MIN_TIME_S * veh.v
                        ):
                            return False
            return True

        return ok

    def _exit_room(self, view: TrafficView, inside: dict[int, list[int]]) -> dict[int, bool]:
        """Connector -> whether its exit lane has room for one more vehicle."""
        lanes = self.road_map.lanes
        demand: dict[int, float] = {}
        used = [c for conns in inside.values() for c in conns]
        used += [c for st in self.junctions.states.values() for c, _ in st.granted.values()]
        for conn in used:
            exit_lane = lanes[conn].successors[0]
            demand[exit_lane] = demand.get(exit_lane, 0.0) + 8.0
        out: dict[int, bool] = {}
        for junction in self.road_map.intersections:
            for conn in junction.connectors:
                exit_lane = lanes[conn].successors[0]
                occ = view.occupants.get(exit_lane, [])
                first = occ[0][0] - occ[0][1].length / 2 if occ else 1e9
                out[conn] = first - demand.get(exit_lane, 0.0) > 9.0
        return out

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        view = self._view()
        lanes = self.road_map.lanes
        approaching: dict[int, list[Approach]] = {}
        inside: dict[int, list[int]] = {}
        for veh in self.vehicles:
            lane = lanes[veh.lane]
            if lane.kind is LaneKind.CONNECTOR:
                inside.setdefault(lane.intersection_id, []).append(lane.id)
            else:
                app = approach(veh, view, self.dt)
                if app is not None and veh.external:
                    app = replace(app, committed=False)  # passage only by the junction's rule
                if app is not None:
                    approaching.setdefault(veh.junction, []).append(app)
        self.junctions.update(approaching, inside, self._exit_room(view, inside), self.t_s)
        driven = [veh for veh in self.vehicles if not veh.external]
        for veh in driven:
            consider_lane_change(veh, view, self.dt)
        for veh in driven:
            veh.a = decide_accel(veh, view)
        paths = {id(v): path_ahead(v, view) for v in self.vehicles}
        for veh in driven:
            advance(veh, view, self.dt)
        self.ped_model.step(self.peds, self.dt, self._gap_check(paths))
        self.t_s += self.dt

    def run(self, name: str, t0_us: int) -> SceneLog:
        """Warm up, then record `scene_duration_s` of the world."""
        while self.t_s < -1e-9:
            self.step()
        n = round(self.cfg.scene_duration_s / self.dt)
        rec = SceneRecorder(n, len(self.vehicles) - 1, self.statics, self.peds)
        for k in range(n):
            rec.record(k, self)
            self.step()
        return rec.scene_log(self, name, t0_us)


class SceneRecorder:
    """Accumulates per-step states into SceneLog arrays."""

    def __init__(
        self, n: int, n_moving: int, statics: list[StaticAgent], peds: list[Pedestrian]
    ) -> None:
        a = n_moving + len(statics) + len(peds)
        self.n = n
        self.ego = np.zeros((n, 4))  # centre x, y, yaw, speed
        self.xy = np.zeros((a, n, 2))
        self.yaw = np.zeros((a, n))
        self.speed = np.zeros((a, n))
        self.attr = np.full((a, n), -1, dtype=np.int8)
        self.n_moving = n_moving

    def record(self, k: int, sim: Simulator) -> None:
        view = None
        for j, veh in enumerate(sim.vehicles):
            view = view or TrafficView(
                sim.road_map, sim.tables, sim.junctions, {}, {}, {}, sim.t_s, sim.rng
            )
            x, y, yaw = sim.external.pose() if veh.external and sim.external else pose(veh, view)
            if veh.is_ego:
                self.ego[k] = (x, y, yaw, veh.v)
                continue
            i = j - 1
            self.xy[i, k], self.yaw[i, k], self.speed[i, k] = (x, y), yaw, veh.v
            moving = veh.v > STOPPED_SPEED_MPS
            if is_cycle(veh.category):
                self.attr[i, k] = ATTR["cycle.with_rider"]
            else:
                self.attr[i, k] = ATTR["vehicle.moving" if moving else "vehicle.stopped"]
        base = self.n_moving
        for st in sim.statics:
            i = base + st.id
            self.xy[i, k], self.yaw[i, k] = st.xy, st.yaw
            self.attr[i, k] = ATTR[st.attribute] if st.attribute else -1
        base += len(sim.statics)
        for ped in sim.peds:
            i = base + ped.id
            self.xy[i, k], self.yaw[i, k], self.speed[i, k] = (
                sim.ped_model.position(ped),
                ped.yaw,
                ped.speed,
            )
            self.attr[i, k] = ATTR[
                "pedestrian.moving" if ped.speed > 0.2 else "pedestrian.standing"
            ]

    def scene_log(self, sim: Simulator, name: str, t0_us: int) -> SceneLog:
        ego_cfg = sim.cfg.ego_vehicle
        dt = sim.dt
        yaw = np.unwrap(self.ego[:, 2])
        speed = self.ego[:, 3]
        center = self.ego[:, :2]
        rear = center - ego_cfg.rear_axle_to_center_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
        yaw_rate = np.gradient(yaw, dt)
        accel = np.gradient(speed, dt)
        curvature = np.where(speed > 0.5, yaw_rate / np.maximum(speed, 0.5), 0.0)
        steer = ego_cfg.steering_ratio * np.arctan(ego_cfg.wheelbase_m * curvature)
        cats = (
            [v.category for v in sim.vehicles[1:]]
            + [s.category for s in sim.statics]
            + [p.category for p in sim.peds]
        )
        sizes = (
            [v.size_wlh for v in sim.vehicles[1:]]
            + [s.size_wlh for s in sim.statics]
            + [p.size_wlh for p in sim.peds]
        )
        size = np.asarray(sizes, dtype=float).reshape(-1, 3)
        agents = AgentLog(
            category=tuple(cats),
            size_wlh_m=size,
            xy=self.xy,
            z_m=size[:, 2] / 2,
            yaw=np.angle(np.exp(1j * self.yaw)),
            speed_mps=self.speed,
            present=np.ones(self.xy.shape[:2], dtype=bool),
            attribute=self.attr,
        )
        ego = EgoLog(rear, np.angle(np.exp(1j * yaw)), speed, accel, yaw_rate, steer)
        desc = "procedural world" + (", construction zone ahead" if sim.showcased else "")
        return SceneLog(
            name, desc, sim.road_map.location, t0_us, dt, sim.cfg.keyframe_every, ego, agents
        )
