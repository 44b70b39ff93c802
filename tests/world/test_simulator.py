"""The traffic simulator: properties of short recorded scenes on the tiny map, then named scenes
built by placing agents by hand (`pedestrian_on_zebra_ahead`, `stopped_car_ahead`).

Scene properties use `SCENE_CFG` (the tiny preset, 6 s recorded after 3 s of warm-up) on the
3 x 3 map of seed 0, for the scene seeds in SCENE_SEEDS.
"""

from dataclasses import replace
from functools import cache

import numpy as np
import pytest
import shapely

from ppad_opt.geometry import box_corners_2d
from ppad_opt.world import presets
from ppad_opt.world.agent_classes import AGENT_CLASSES, is_cycle
from ppad_opt.world.generate import build_map
from ppad_opt.world.lane_geometry import LaneCrossing, LaneTables
from ppad_opt.world.pedestrians import Pedestrian, PedMode
from ppad_opt.world.population import make_vehicle
from ppad_opt.world.road_map import LaneKind, RoadMap
from ppad_opt.world.scene_log import ATTRIBUTE_NAMES, SceneLog
from ppad_opt.world.simulator import STOPPED_SPEED_MPS, Simulator
from ppad_opt.world.vehicle_state import Vehicle
from ppad_opt.world.vehicles import CROSSING_STOP_GAP_M, advance, plan_movement, pose
from ppad_opt.world.world_config import WorldConfig

SCENE_CFG = replace(
    presets.TINY,
    scene_duration_s=6.0,
    traffic=replace(presets.TINY.traffic, warmup_s=3.0),
)
SCENE_SEEDS = (0, 1, 2)
# named scenes: no warm-up; the map of seed 5 has a mid-block zebra on a one-lane road
NAMED_CFG = replace(presets.TINY, traffic=replace(presets.TINY.traffic, warmup_s=0.0))
NAMED_MAP_SEED = 5
ATTR = {name: k for k, name in enumerate(ATTRIBUTE_NAMES)}


@cache
def tiny_map(seed: int) -> tuple[RoadMap, LaneTables]:
    return build_map(presets.TINY, seed)


@cache
def scene(seed: int) -> tuple[SceneLog, int]:
    """(log, number of moving vehicles other than the ego) of scene `seed` on map 0."""
    road_map, tables = tiny_map(0)
    sim = Simulator(road_map, tables, SCENE_CFG, np.random.default_rng([0, 1, seed]))
    return sim.run("scene-0001", 1_000_000), len(sim.vehicles) - 1


def agent_boxes(log: SceneLog) -> np.ndarray:
    """(A, T) shapely polygons of every agent's footprint."""
    ag = log.agents
    shape = ag.xy.shape[:2]
    length = np.broadcast_to(ag.size_wlh_m[:, None, 1], shape)
    width = np.broadcast_to(ag.size_wlh_m[:, None, 0], shape)
    return shapely.polygons(box_corners_2d(ag.xy, length, width, ag.yaw))


def ego_boxes(log: SceneLog, cfg: WorldConfig) -> np.ndarray:
    """(T,) ego footprints: ego_pose is the rear axle, the box centre is ahead of it."""
    ev = cfg.ego_vehicle
    heading = np.stack([np.cos(log.ego.yaw), np.sin(log.ego.yaw)], axis=1)
    center = log.ego.xy + ev.rear_axle_to_center_m * heading
    return shapely.polygons(box_corners_2d(center, ev.length_m, ev.width_m, log.ego.yaw))


# ---------------------------------------------------------------- recorded scenes
def test_same_seeds_give_identical_scene_logs() -> None:
    road_map, tables = tiny_map(0)
    logs = [
        Simulator(road_map, tables, SCENE_CFG, np.random.default_rng([0, 1, 0])).run("s", 0)
        for _ in range(2)
    ]
    a, b = logs
    for field in ("xy", "yaw", "speed_mps", "accel_mps2", "yaw_rate_rps", "steer_rad"):
        np.testing.assert_array_equal(getattr(a.ego, field), getattr(b.ego, field))
    for field in ("size_wlh_m", "xy", "z_m", "yaw", "speed_mps", "present", "attribute"):
        np.testing.assert_array_equal(getattr(a.agents, field), getattr(b.agents, field))
    assert a.agents.category == b.agents.category
    other = scene(1)[0]
    assert not np.array_equal(a.ego.xy, other.ego.xy)


@pytest.mark.parametrize("seed", SCENE_SEEDS)
def test_ego_never_overlaps_another_agent(seed: int) -> None:
    log, _ = scene(seed)
    ego = ego_boxes(log, SCENE_CFG)
    hits = shapely.intersects(ego[None, :], agent_boxes(log))
    assert not hits.any(), [
        (log.agents.category[a], k) for a, k in zip(*np.nonzero(hits), strict=True)
    ][:5]


def test_moving_vehicles_essentially_never_overlap_each_other() -> None:
    """Measured: 0 of 22.6k vehicle pairs x steps here; 8 of 302k (2.6e-5) over twelve 15 s
    scenes, all a rigid bus turning right while a car turns left next to it (<= 0.9 m^2)."""
    overlaps = pairs = 0
    for seed in SCENE_SEEDS:
        log, n_moving = scene(seed)
        boxes = agent_boxes(log)[:n_moving]
        i, j = np.triu_indices(n_moving, k=1)
        overlaps += int(shapely.intersects(boxes[i], boxes[j]).sum())
        pairs += len(i) * log.num_steps
    assert pairs > 10_000
    assert overlaps / pairs < 1e-3


@pytest.mark.parametrize("seed", SCENE_SEEDS)
def test_speeds_are_non_negative_and_ego_accel_within_driver_limits(seed: int) -> None:
    log, _ = scene(seed)
    driver = SCENE_CFG.ego_expert.driver
    assert (log.ego.speed_mps >= 0.0).all() and (log.agents.speed_mps >= 0.0).all()
    assert log.ego.accel_mps2.min() >= -driver.max_decel_mps2 - 1e-9
    assert log.ego.accel_mps2.max() <= driver.max_accel_mps2 + 1e-9


@pytest.mark.parametrize("seed", SCENE_SEEDS)
def test_ego_heading_follows_its_motion(seed: int) -> None:
    log, _ = scene(seed)
    step = np.diff(log.ego.xy, axis=0)
    moving = np.linalg.norm(step, axis=1) / log.dt_s > 1.0
    assert moving.any()
    motion_yaw = np.arctan2(step[:, 1], step[:, 0])
    err = np.abs(np.angle(np.exp(1j * (motion_yaw - log.ego.yaw[:-1]))))
    assert np.rad2deg(err[moving]).max() < 20.0


def test_keyframes_are_half_a_second_apart() -> None:
    log, _ = scene(0)
    assert log.num_steps == round(SCENE_CFG.scene_duration_s / SCENE_CFG.sim_dt_s)
    stamps = np.array([log.timestamp_us(int(k)) for k in log.keyframe_steps])
    assert stamps[0] == 1_000_000
    np.testing.assert_array_equal(np.diff(stamps), 500_000)
    assert len(stamps) == 12


@pytest.mark.parametrize("seed", SCENE_SEEDS)
def test_attributes_match_categories_and_motion(seed: int) -> None:
    log, _ = scene(seed)
    ag = log.agents
    allowed = {
        "vehicle": {"vehicle.moving", "vehicle.stopped", "vehicle.parked"},
        "cycle": {"cycle.with_rider", "cycle.without_rider"},
        "human": {"pedestrian.moving", "pedestrian.standing", "pedestrian.sitting_lying_down"},
    }
    for a, cat in enumerate(ag.category):
        assert cat in AGENT_CLASSES
        attrs = ag.attribute[a]
        if cat.startswith("movable_object."):
            assert (attrs == -1).all(), cat
            continue
        group = "cycle" if is_cycle(cat) else cat.split(".")[0]
        assert (attrs >= 0).all(), cat
        names = {ATTRIBUTE_NAMES[k] for k in np.unique(attrs)}
        assert names <= allowed[group], (cat, names)
        parked = (attrs == ATTR["vehicle.parked"]) | (attrs == ATTR["cycle.without_rider"])
        if parked.any():  # parked agents are parked all scene and never move
            assert parked.all() and (ag.speed_mps[a] == 0.0).all()
            assert (ag.xy[a] == ag.xy[a, :1]).all()
        elif group == "vehicle":
            moving = ag.speed_mps[a] > STOPPED_SPEED_MPS
            np.testing.assert_array_equal(attrs == ATTR["vehicle.moving"], moving)
        if group == "human":
            np.testing.assert_array_equal(attrs == ATTR["pedestrian.moving"], ag.speed_mps[a] > 0.2)


@pytest.mark.parametrize("seed", SCENE_SEEDS)
def test_pedestrians_walk_at_the_configured_speeds_without_jumps(seed: int) -> None:
    log, _ = scene(seed)
    lo, hi = SCENE_CFG.traffic.pedestrian_speed_mps
    peds = np.array([c.startswith("human.pedestrian") for c in log.agents.category])
    speed = log.agents.speed_mps[peds]
    moving = speed > 0.0
    assert moving.any()
    assert (speed[moving] >= lo - 1e-9).all() and (speed[moving] <= hi + 1e-9).all()
    # one step never moves a walker further than its speed allows (no teleports), up to the
    # few cm by which sidewalk-stretch ends miss their network nodes (measured <= 4.4 cm)
    hop = np.linalg.norm(np.diff(log.agents.xy[peds], axis=1), axis=2)
    assert hop.max() <= hi * log.dt_s + 0.05


# ---------------------------------------------------------------- named scenes
def _named_simulator() -> Simulator:
    """A simulator on the named-scene map with no traffic and no pedestrians."""
    road_map, tables = tiny_map(NAMED_MAP_SEED)
    sim = Simulator(road_map, tables, NAMED_CFG, np.random.default_rng(0))
    sim.vehicles, sim.peds = [sim.ego], []
    return sim


def _place(sim: Simulator, veh: Vehicle, lane: int, s: float, v: float) -> None:
    veh.lane, veh.s, veh.v, veh.a = lane, s, v, 0.0
    veh.d, veh.d_rate, veh.lc_target = 0.0, 0.0, -1
    plan_movement(veh, sim._view())


def _one_lane_road_lanes(road_map: RoadMap) -> list[int]:
    return [
        ln.id
        for ln in road_map.lanes
        if ln.kind is LaneKind.ROAD and road_map.roads[ln.road_id].lanes_per_direction == 1
    ]


def _zebra_ahead(road_map: RoadMap, tables: LaneTables) -> tuple[int, LaneCrossing]:
    """(lane, its zebra) on a one-lane road, > 40 m into the lane, mid-block ones first."""
    found = [
        (road_map.crossings[zc.crossing_id].intersection_id >= 0, lid, zc)
        for lid in _one_lane_road_lanes(road_map)
        for zc in tables.crossings[lid]
        if zc.s_enter > 40.0
    ]
    assert found, "the named-scene map has no zebra 40 m into a one-lane road: change its seed"
    _, lane, zebra = min(found, key=lambda f: (f[0], f[1]))
    return lane, zebra


def _pedestrian_on_zebra(
    sim: Simulator, lane: int, zebra: LaneCrossing, speed: float, at_lane: bool
) -> Pedestrian:
    """A walker on the zebra walking towards -d: in the middle of `lane`, or at the +d kerb."""
    road_map = sim.road_map
    edge = next(e for e in road_map.ped_edges if e.crossing_id == zebra.crossing_id)
    road = road_map.roads[edge.road_id]
    start_d = road.half_width_m + road.sidewalk_width_m / 2  # zebra edges run from +d to -d
    s = start_d - sim.tables.lane_offset[lane] if at_lane else road.sidewalk_width_m / 2
    size = np.array(AGENT_CLASSES["human.pedestrian.adult"].size_wlh_m)
    ped = Pedestrian(0, "human.pedestrian.adult", size, edge.id, True, s, speed, PedMode.WALK)
    sim.peds = [ped]
    return ped


def _ego_front(sim: Simulator, lane: int) -> float:
    """Arc length of the ego's front bumper on `lane` (inf once it has left the lane)."""
    ego = sim.ego
    return ego.s + ego.length / 2 if ego.lane == lane else float("inf")


def test_pedestrian_on_zebra_ahead_stops_the_ego_before_the_zebra() -> None:
    """pedestrian_on_zebra_ahead: a walker stands on a zebra 30 m ahead of the ego (8 m/s) in
    the middle of its lane. The view reports the zebra as blocking; the ego brakes and stops
    just before it (CROSSING_STOP_GAP_M + IDM s0 = 0.3 m) and stays there."""
    sim = _named_simulator()
    lane, zebra = _zebra_ahead(sim.road_map, sim.tables)
    _place(sim, sim.ego, lane, zebra.s_enter - 30.0, 8.0)
    _pedestrian_on_zebra(sim, lane, zebra, speed=0.0, at_lane=True)
    sim.step()
    assert sim._view().crossing_blocks(zebra.crossing_id, lane)
    assert sim.ego.a < 0.0
    stop_at = zebra.s_enter - CROSSING_STOP_GAP_M
    for _ in range(150):
        sim.step()
        assert _ego_front(sim, lane) < stop_at
    assert sim.ego.v < 0.05
    assert stop_at - _ego_front(sim, lane) < 1.0


def test_same_scene_without_the_pedestrian_drives_over_the_zebra() -> None:
    sim = _named_simulator()
    lane, zebra = _zebra_ahead(sim.road_map, sim.tables)
    _place(sim, sim.ego, lane, zebra.s_enter - 30.0, 8.0)
    assert not sim._view().crossing_blocks(zebra.crossing_id, lane)
    for _ in range(60):
        sim.step()
    assert _ego_front(sim, lane) > zebra.s_exit
    assert sim.ego.v > 8.0


def test_pedestrian_crossing_zebra_ahead_is_let_across_then_the_ego_goes() -> None:
    """pedestrian_crossing_zebra_ahead: a walker steps onto the zebra from its +d kerb at
    1.2 m/s. The ego never enters the zebra while the walker has not passed its lane by 1.8 m
    (TrafficView.crossing_blocks), and drives over it afterwards."""
    sim = _named_simulator()
    lane, zebra = _zebra_ahead(sim.road_map, sim.tables)
    _place(sim, sim.ego, lane, zebra.s_enter - 30.0, 8.0)
    _pedestrian_on_zebra(sim, lane, zebra, speed=1.2, at_lane=False)
    blocked_steps = 0
    for _ in range(200):
        blocking = sim._view().crossing_blocks(zebra.crossing_id, lane)
        sim.step()
        if blocking:
            blocked_steps += 1
            assert _ego_front(sim, lane) < zebra.s_enter
    assert blocked_steps > 30  # the walker needs several seconds to pass the lane
    assert _ego_front(sim, lane) > zebra.s_exit  # it went on once the walker had passed


def test_stopped_car_ahead_stops_the_ego_behind_it() -> None:
    """stopped_car_ahead: a car stands 25 m ahead on a one-lane road (no overtaking); the ego
    (8 m/s) stops behind it at about the IDM minimum gap s0 = 2 m, never touching it."""
    sim = _named_simulator()
    road_map, cfg = sim.road_map, NAMED_CFG
    lane = max(_one_lane_road_lanes(road_map), key=lambda lid: road_map.lanes[lid].length)
    assert road_map.lanes[lane].length > 60.0
    _place(sim, sim.ego, lane, 5.0, 8.0)
    driver, rng = cfg.traffic.driver, np.random.default_rng(1)
    lead = make_vehicle(1, "vehicle.car", lane, 30.0, driver, (1.0, 0.0, 0.0), rng)
    lead.speed_factor = 0.0  # desired speed 0 ...
    sim.vehicles.append(lead)
    _place(sim, lead, lane, 30.0, 0.0)
    min_gap = cfg.ego_expert.driver.min_gap_m
    for _ in range(150):
        sim.step()
        lead.v, lead.s = 0.0, 30.0  # ... held: idm_free floors v0 at 0.1 m/s, it would creep
        gap = lead.s - sim.ego.s - (lead.length + sim.ego.length) / 2
        assert gap > 0.5 * min_gap
        assert sim.ego.a >= -cfg.ego_expert.driver.max_decel_mps2
    assert sim.ego.v < 0.05
    assert gap == pytest.approx(min_gap, abs=0.5)


@pytest.mark.parametrize("speed", [2.5, 8.0])
def test_lane_change_heading_follows_the_motion(speed: float) -> None:
    """slow_and_town_speed_lane_change: a vehicle a third into a lane change to the left, at
    constant speed; its pose yaw must point where its box centre moves (below
    LC_FULL_RATE_SPEED_MPS the manoeuvre is slowed down, and so must its lateral rate be)."""
    sim = _named_simulator()
    road_map = sim.road_map
    lane = next(
        ln
        for ln in road_map.lanes
        if ln.kind is LaneKind.ROAD and ln.left_id is not None and ln.length > 40.0
    )
    ego = sim.ego
    _place(sim, ego, lane.id, 10.0, speed)
    ego.lc_target, ego.lc_source, ego.lc_sign = lane.left_id, lane.id, 1
    ego.lc_progress, ego.lc_switched = 0.35, False
    view = sim._view()
    advance(ego, view, sim.dt)  # sets d and d_rate for that progress
    errors = []
    for _ in range(5):
        x0, y0, _ = pose(ego, view)
        advance(ego, view, sim.dt)  # a = 0: constant speed
        x1, y1, yaw = pose(ego, view)
        motion = np.arctan2(y1 - y0, x1 - x0)
        errors.append(abs(np.angle(np.exp(1j * (yaw - motion)))))
    assert ego.in_lane_change
    assert np.rad2deg(max(errors)) < 3.0
