"""Who is in a scene at the start: the ego, moving traffic, parked vehicles, construction
zones, pedestrians, and a "showcase" that puts every detection class near the ego."""

from dataclasses import dataclass

import numpy as np

from ppad_opt.world.agent_classes import AGENT_CLASSES, sample_size
from ppad_opt.world.idm import IdmParams
from ppad_opt.world.pedestrians import Pedestrian, PedMode
from ppad_opt.world.road_map import LaneKind, Road, RoadMap
from ppad_opt.world.vehicle_state import Vehicle
from ppad_opt.world.world_config import (
    DriverConfig,
    EgoExpertConfig,
    EgoVehicleConfig,
    TrafficConfig,
)

MIN_SPAWN_GAP_M = 10.0


@dataclass
class StaticAgent:
    """A parked vehicle or a static object: box centre (2,), yaw, size wlh, attribute name."""

    id: int
    category: str
    size_wlh: np.ndarray
    xy: np.ndarray
    yaw: float
    attribute: str


def make_vehicle(
    vid: int, category: str, lane: int, s: float, driver: DriverConfig,
    turn_probs: tuple[float, float, float], rng: np.random.Generator,
    size: np.ndarray | None = None, is_ego: bool = False,
) -> Vehicle:  # fmt: skip
    """A vehicle with its own IDM parameters drawn from the driver ranges."""
    cls = AGENT_CLASSES[category]
    fixed = float(rng.uniform(*cls.speed_mps)) if cls.speed_mps else 0.0
    idm = IdmParams(
        desired_speed_mps=fixed,
        headway_s=float(rng.uniform(*driver.headway_s)),
        min_gap_m=driver.min_gap_m,
        max_accel_mps2=driver.max_accel_mps2 * (0.7 if category != "vehicle.car" else 1.0),
        comfort_decel_mps2=driver.comfort_decel_mps2,
    )
    return Vehicle(
        id=vid,
        category=category,
        size_wlh=sample_size(category, rng) if size is None else size,
        lane=lane,
        s=s,
        v=0.0,
        idm=idm,
        speed_factor=float(rng.uniform(*driver.speed_factor)),
        turn_probs=turn_probs,
        driver=driver,
        is_ego=is_ego,
    )


def _choice(mix: dict[str, float], rng: np.random.Generator) -> str:
    names = sorted(mix)
    p = np.array([mix[n] for n in names], dtype=float)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


def lane_is_free(
    vehicles: list[Vehicle], lane: int, s: float, gap: float = MIN_SPAWN_GAP_M
) -> bool:
    return all(v.lane != lane or abs(v.s - s) > gap for v in vehicles)


def spawn_ego(
    road_map: RoadMap, cfg: EgoExpertConfig, ego_cfg: EgoVehicleConfig, rng: np.random.Generator
) -> Vehicle:
    """The ego on a random road lane, preferring roads with a parking strip."""
    lanes = [ln for ln in road_map.lanes if ln.kind is LaneKind.ROAD and ln.length > 45.0]
    parking = [ln for ln in lanes if road_map.roads[ln.road_id].parking_width_m > 0]
    pool = parking if parking and rng.random() < cfg.parking_road_prob else lanes
    lane = pool[int(rng.integers(len(pool)))]
    s = float(rng.uniform(5.0, lane.length - 35.0))
    size = np.array([ego_cfg.width_m, ego_cfg.length_m, ego_cfg.height_m])
    return make_vehicle(-1, "vehicle.car", lane.id, s, cfg.driver, cfg.turn_probs, rng, size, True)


def parking_intervals(road_map: RoadMap, road: Road, side: int) -> list[tuple[float, float]]:
    """Reference arc-length stretches of a road's parking strip clear of zebras."""
    if road.parking_width_m <= 0:
        return []
    blocked = sorted(
        (c.s_m - c.width_m / 2 - 3.0, c.s_m + c.width_m / 2 + 3.0)
        for c in road_map.crossings
        if c.road_id == road.id
    )
    out, s = [], road.s_start + 3.0
    for b0, b1 in blocked:
        if b0 > s:
            out.append((s, b0))
        s = max(s, b1)
    if road.s_end - 3.0 > s:
        out.append((s, road.s_end - 3.0))
    return [(a, b) for a, b in out if b - a > 4.0]


def _strip_pose(road: Road, side: int, s: float, inset_m: float = 0.0) -> tuple[np.ndarray, float]:
    """Centre and heading of a parked box on a road's parking strip at reference s."""
    d = side * (road.lanes_per_direction * road.lane_width_m + road.parking_width_m / 2 - inset_m)
    xy = road.reference.interpolate(s) + d * road.reference.normal(s)
    yaw = float(road.reference.heading(s)) + (np.pi if side > 0 else 0.0)
    return xy, float(np.angle(np.exp(1j * yaw)))


class Populator:
    """Places static agents and pedestrians; keeps track of used parking-strip stretches."""

    def __init__(self, road_map: RoadMap, cfg: TrafficConfig, rng: np.random.Generator) -> None:
        self.road_map, self.cfg, self.rng = road_map, cfg, rng
        self.statics: list[StaticAgent] = []
        self.used: dict[tuple[int, int], list[tuple[float, float]]] = {}

    def _free(self, road: int, side: int, s0: float, s1: float) -> bool:
        return all(s1 <= a or s0 >= b for a, b in self.used.get((road, side), []))

    def _add(
        self,
        category: str,
        xy: np.ndarray,
        yaw: float,
        attribute: str,
        size: np.ndarray | None = None,
    ) -> None:
        size = sample_size(category, self.rng) if size is None else size
        self.statics.append(StaticAgent(len(self.statics), category, size, xy, yaw, attribute))

    def park(self, road: Road, side: int, s0: float, category: str) -> float:
        """Park one vehicle starting at reference s0 (towards +s); returns its end s."""
        size = sample_size(category, self.rng)
        s1 = s0 + float(size[1])
        xy, yaw = _strip_pose(road, side, 0.5 * (s0 + s1), inset_m=0.15)
        cycle = category in ("vehicle.bicycle", "vehicle.motorcycle")
        self._add(category, xy, yaw, "cycle.without_rider" if cycle else "vehicle.parked", size)
        self.used.setdefault((road.id, side), []).append((s0 - 0.5, s1 + 0.5))
        return s1

    def construction_zone(self, road: Road, side: int, s0: float, s1: float) -> None:
        """A construction vehicle with a cone line on the lane side and barriers at both ends."""
        ref = road.reference
        heading = float(ref.heading(0.5 * (s0 + s1)))
        self.park(road, side, s0 + 2.0, "vehicle.construction")
        edge = side * (road.lanes_per_direction * road.lane_width_m + 0.35)
        for s in np.arange(s0, s1, 2.5):
            self._add(
                "movable_object.trafficcone", ref.interpolate(s) + edge * ref.normal(s), heading, ""
            )
        for s in (s0 - 0.8, s1 + 0.8):
            xy, _ = _strip_pose(road, side, s)
            self._add("movable_object.barrier", xy, heading, "")
        self.used.setdefault((road.id, side), []).append((s0 - 2.0, s1 + 2.0))

    def fill_parking(self) -> None:
        """Kerb-side parking at `parked_fraction` occupancy on every strip."""
        for road in self.road_map.roads:
            for side in (1, -1):
                for a, b in parking_intervals(self.road_map, road, side):
                    s = a + float(self.rng.uniform(0.0, 3.0))
                    while s < b - 2.0:
                        if self.rng.random() < self.cfg.parked_fraction:
                            cat = _choice(self.cfg.parked_mix, self.rng)
                            length = AGENT_CLASSES[cat].size_wlh_m[1]
                            if s + length + 0.5 < b and self._free(road.id, side, s, s + length):
                                s = self.park(road, side, s, cat) + float(
                                    self.rng.uniform(0.8, 2.5)
                                )
                                continue
                        s += float(self.rng.uniform(3.0, 7.0))

    def random_construction_zones(self, count: int) -> None:
        spans = [
            (road, side, a, b)
            for road in self.road_map.roads
            for side in (1, -1)
            for a, b in parking_intervals(self.road_map, road, side)
            if b - a > 25.0
        ]
        for k in self.rng.permutation(len(spans))[:count]:
            road, side, a, b = spans[int(k)]
            s0 = float(self.rng.uniform(a, b - 20.0))
            if self._free(road.id, side, s0 - 2.0, s0 + 18.0):
                self.construction_zone(road, side, s0, s0 + 16.0)

    def showcase(self, ego: Vehicle) -> bool:
        """Every rare class in view of the ego: on its kerb side a parked motorcycle and a
        bicycle 6-12 m ahead and a construction zone 15-29 m ahead, a trailer parked on the
        opposite side 10-22 m ahead. Returns whether the construction zone found room."""
        lane = self.road_map.lanes[ego.lane]
        road = self.road_map.roads[lane.road_id]
        here = lane.centerline.interpolate(ego.s)
        s_ego = float(road.reference.project(here[None])[0][0])
        kerb = -1 if lane.direction > 0 else 1

        def span(d0: float, d1: float) -> tuple[float, float]:
            a, b = s_ego + lane.direction * d0, s_ego + lane.direction * d1
            return min(a, b), max(a, b)

        def room(side: int, lo: float, hi: float) -> bool:
            fits = any(a <= lo and hi <= b for a, b in parking_intervals(self.road_map, road, side))
            return fits and self._free(road.id, side, lo, hi)

        placed = False
        for side in (kerb, -kerb):
            zone = span(15.0, 29.0)
            if not placed and room(side, zone[0] - 2.0, zone[1] + 2.0):
                self.construction_zone(road, side, *zone)
                placed = True
                for cat, (d0, d1) in (
                    ("vehicle.motorcycle", (6.0, 8.5)),
                    ("vehicle.bicycle", (9.5, 11.5)),
                ):
                    lo, hi = span(d0, d1)
                    if room(side, lo, hi):
                        self.park(road, side, lo, cat)
        for side in (-kerb, kerb):
            lo, hi = span(10.0, 22.0)
            if room(side, lo, hi):
                self.park(road, side, lo, "vehicle.trailer")
                break
        return placed

    def pedestrians(self, first_id: int) -> list[Pedestrian]:
        """Walkers on the sidewalk network at the configured density."""
        edges = [e for e in self.road_map.ped_edges if e.crossing_id < 0]
        lengths = np.array([e.path.length for e in edges])
        n = round(self.cfg.pedestrians_per_sidewalk_km * lengths.sum() / 1000.0)
        out = []
        for k in range(n):
            e = edges[int(self.rng.choice(len(edges), p=lengths / lengths.sum()))]
            cat = "human.pedestrian.child" if self.rng.random() < 0.08 else "human.pedestrian.adult"
            ped = Pedestrian(
                id=first_id + k,
                category=cat,
                size_wlh=sample_size(cat, self.rng),
                edge=e.id,
                forward=bool(self.rng.random() < 0.5),
                s=float(self.rng.uniform(0.0, e.path.length)),
                desired_speed=float(self.rng.uniform(*self.cfg.pedestrian_speed_mps)),
                jaywalk_checked=bool(self.rng.random() < 0.5),
            )
            if self.rng.random() < 0.15:
                ped.mode, ped.next_edge, ped.wait_s = (
                    PedMode.WAIT,
                    e.id,
                    float(self.rng.uniform(2, 10)),
                )
                # standing at node_b as if it had just walked e forward: it then walks e
                # back from there (s = 0 backwards would "reach" node_a and teleport there)
                ped.s, ped.forward = e.path.length, True
            out.append(ped)
        return out


def spawn_traffic(
    road_map: RoadMap,
    cfg: TrafficConfig,
    vehicles: list[Vehicle],
    rng: np.random.Generator,
    first_id: int,
) -> list[Vehicle]:
    """Moving vehicles on road lanes at the configured density, clear of `vehicles`."""
    lanes = [ln for ln in road_map.lanes if ln.kind is LaneKind.ROAD]
    lengths = np.array([ln.length for ln in lanes])
    n = round(cfg.vehicles_per_lane_km * lengths.sum() / 1000.0)
    out: list[Vehicle] = []
    for _ in range(n * 3):
        if len(out) >= n:
            break
        lane = lanes[int(rng.choice(len(lanes), p=lengths / lengths.sum()))]
        s = float(rng.uniform(4.0, lane.length - 8.0))
        if not lane_is_free(vehicles + out, lane.id, s):
            continue
        veh = make_vehicle(
            first_id + len(out),
            _choice(cfg.vehicle_mix, rng),
            lane.id,
            s,
            cfg.driver,
            cfg.turn_probs,
            rng,
        )
        out.append(veh)
    return out


def spawn_near(
    road_map: RoadMap, category: str, ego: Vehicle, vehicles: list[Vehicle], cfg: TrafficConfig,
    rng: np.random.Generator, vid: int,
) -> Vehicle | None:  # fmt: skip
    """A moving vehicle of `category` on a lane of the ego's road, 15-50 m from the ego."""
    ego_lane = road_map.lanes[ego.lane]
    road = road_map.roads[ego_lane.road_id]
    ego_xy = ego_lane.centerline.interpolate(ego.s)
    for _ in range(40):
        lid = int(rng.choice(road.lanes_fwd + road.lanes_bwd))
        lane = road_map.lanes[lid]
        s = float(rng.uniform(4.0, lane.length - 8.0))
        dist = float(np.linalg.norm(lane.centerline.interpolate(s) - ego_xy))
        if 15.0 < dist < 50.0 and lane_is_free(vehicles, lid, s, 12.0):
            return make_vehicle(vid, category, lid, s, cfg.driver, cfg.turn_probs, rng)
    return None
