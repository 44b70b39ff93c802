"""The simulator's closed-loop modes: an externally placed ego that the others react to by its
footprint, and per-agent random streams.

Named scenes on the tiny map (no warm-up, traffic removed, agents placed by hand), as in
test_simulator.py: the ego is placed every step with `ExternalEgo.place`, standing still.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from ppad_opt.world import presets
from ppad_opt.world.generate import build_map
from ppad_opt.world.population import make_vehicle
from ppad_opt.world.road_map import LaneKind
from ppad_opt.world.simulator import Simulator
from ppad_opt.world.vehicle_state import Vehicle
from ppad_opt.world.vehicles import plan_movement, pose

CFG = replace(presets.TINY, traffic=replace(presets.TINY.traffic, warmup_s=0.0))


def _bare(seed: int = 0) -> Simulator:
    road_map, tables = build_map(presets.TINY, seed)
    sim = Simulator(road_map, tables, CFG, np.random.default_rng(0))
    sim.vehicles, sim.peds = [sim.ego], []
    return sim


def _two_lane_road(sim: Simulator) -> tuple[int, int]:
    """(curb-side lane, its left neighbour) of the longest two-lane direction of the map."""
    lanes = sim.road_map.lanes
    pairs = [
        (ln.id, ln.left_id)
        for ln in lanes
        if ln.kind is LaneKind.ROAD and ln.index == 0 and ln.left_id is not None
    ]
    assert pairs, "the tiny map of seed 0 has no two-lane road: change the seed"
    return max(pairs, key=lambda p: lanes[p[0]].length)


def _follower(sim: Simulator, lane: int, s: float, v: float) -> Vehicle:
    veh = make_vehicle(
        1, "vehicle.car", lane, s, CFG.traffic.driver, (1.0, 0.0, 0.0), np.random.default_rng(1)
    )
    veh.v = v
    veh.lc_timer = -1e9  # no overtaking: the test is about following
    sim.vehicles.append(veh)
    plan_movement(veh, sim._view())
    return veh


def _gap_m(sim: Simulator, veh: Vehicle, ego_center: np.ndarray) -> float:
    """Distance along the follower's lane from its front bumper to the ego's centre minus half
    the ego's length (> 0: not touching)."""
    s_ego = float(sim.road_map.lanes[veh.lane].centerline.project(ego_center[None])[0][0])
    return s_ego - veh.s - (veh.length + sim.ego.length) / 2


def _park_ego(sim: Simulator, lane: int, s: float, offset_m: float) -> np.ndarray:
    """The external ego standing at arc length s of `lane`, `offset_m` left of its centre."""
    x, y, yaw = sim.tables.geom[lane].pose(s, offset_m)
    ext = sim.drive_ego_externally(route=[])
    center = np.array([x, y])
    ext.place(center, yaw, 0.0, 0.0)
    return center


@pytest.mark.parametrize("offset_sign", [1.0, -1.0])
def test_ego_straddling_into_the_lane_stops_the_follower(offset_sign: float) -> None:
    """ego_straddling_lanes: the ego stands 40 m ahead, its centre on the *neighbour* lane but
    0.9 m of its width over the line into the follower's lane. Lane membership alone would not
    see it; its footprint makes it the follower's IDM leader, which stops behind it."""
    sim = _bare()
    curb, left = _two_lane_road(sim)
    lane, other = (curb, left) if offset_sign > 0 else (left, curb)
    width = sim.road_map.lanes[lane].width_m
    # the ego's near edge 0.9 m past the line: its centre is width / 2 + half width - 0.9 over
    center = _park_ego(sim, lane, 45.0, offset_sign * (width / 2 + sim.ego.width / 2 - 0.9))
    assert sim.external is not None and sim.ego.lane == other  # its own lane is the neighbour
    veh = _follower(sim, lane, 5.0, 8.0)
    for _ in range(150):
        sim.external.place(center, sim.external.yaw, 0.0, 0.0)
        sim.step()
        assert _gap_m(sim, veh, center) > 0.5
    assert veh.v < 0.1


def test_ego_wholly_in_the_neighbour_lane_does_not_stop_the_follower() -> None:
    """The control: the same ego inside the neighbour lane (0.3 m clear of the line) is not a
    leader, and the follower drives past it."""
    sim = _bare()
    curb, _ = _two_lane_road(sim)
    width = sim.road_map.lanes[curb].width_m
    center = _park_ego(sim, curb, 45.0, width / 2 + sim.ego.width / 2 + 0.3)
    veh = _follower(sim, curb, 5.0, 8.0)
    assert sim.external is not None
    for _ in range(80):
        sim.external.place(center, sim.external.yaw, 0.0, 0.0)
        sim.step()
    assert veh.lane != curb or veh.s > 45.0  # it drove past the ego


def test_ego_standing_wrong_way_in_the_lane_is_a_leader() -> None:
    """ego_leaves_its_lane: the ego stands in the follower's lane pointing against its
    direction (it swerved over). It is on no lane of its own heading, yet the follower stops."""
    sim = _bare()
    lane, _ = _two_lane_road(sim)
    x, y, yaw = sim.tables.geom[lane].pose(45.0)
    ext = sim.drive_ego_externally(route=[])
    center = np.array([x, y])
    ext.place(center, yaw + np.pi, 0.0, 0.0)
    veh = _follower(sim, lane, 5.0, 8.0)
    for _ in range(150):
        ext.place(center, yaw + np.pi, 0.0, 0.0)
        sim.step()
        assert _gap_m(sim, veh, center) > 0.5
    assert veh.v < 0.1


def test_ego_standing_in_a_junction_holds_conflicting_traffic() -> None:
    """ego_cuts_through_junction: the ego stands in the middle of a junction on a connector; a
    car arriving on a conflicting connector gets no grant while the ego is there."""
    sim = _bare()
    lanes = sim.road_map.lanes
    junction = max(sim.road_map.intersections, key=lambda j: len(j.connectors))
    conn = next(c for c in junction.connectors if junction.conflicts.get(c))
    mid = lanes[conn].length / 2
    center = _park_ego(sim, conn, mid, 0.0)
    assert sim.ego.lane == conn
    rival = next(iter(junction.conflicts[conn]))
    entry = lanes[rival].predecessors[0]
    veh = _follower(sim, entry, max(lanes[entry].length - 40.0, 1.0), 6.0)
    veh.route, veh.required_lane, veh.junction = (
        [rival, lanes[rival].successors[0]],
        entry,
        junction.id,
    )
    assert sim.external is not None
    for _ in range(120):
        sim.external.place(center, sim.external.yaw, 0.0, 0.0)
        sim.step()
        assert not sim.junctions.is_granted(junction.id, veh.id)
        assert veh.lane == entry  # it waits before the junction
    assert veh.v < 0.1


def _scaled_ego_run(shared: bool, factor: float, steps: int = 200) -> np.ndarray:
    """(1 + A, steps, 2) the ego's and the other vehicles' positions after scaling the ego's
    desired speed, on demo scene 11 (the second val scene) after 10 s."""
    road_map, tables = build_map(presets.DEMO, 0)
    sim = Simulator(road_map, tables, presets.DEMO, np.random.default_rng([0, 1, 11, 0]))
    for _ in range(100):
        sim.step()
    sim = copy.deepcopy(sim)
    if not shared:
        sim.use_agent_streams((0, 2, 11))
    sim.ego.speed_factor *= factor
    out = np.zeros((len(sim.vehicles) - 1, steps, 2))
    ego = np.zeros((steps, 2))
    for k in range(steps):
        view = sim._view()
        ego[k] = pose(sim.ego, view)[:2]
        out[:, k] = [pose(v, view)[:2] for v in sim.vehicles[1:]]
        sim.step()
    return np.concatenate([ego[None], out])


@pytest.mark.parametrize("shared", [False, True])
def test_changing_only_the_ego_leaves_unrelated_agents_unchanged(shared: bool) -> None:
    """per-agent streams: slowing the ego (desired speed x 0.7) may change an agent only after
    the change has reached it: at its first difference (> 1 mm) it must be within 60 m of the
    ego or of an agent that changed before it. With per-agent streams this holds for all; with
    the world's one shared stream a change in the ego's draws reaches agents far away at once
    (the contrast: the same check fails)."""
    a = _scaled_ego_run(shared, 1.0)
    b = _scaled_ego_run(shared, 0.7)
    diff = np.linalg.norm(a - b, axis=-1) > 1e-3  # (1 + A, T), row 0 = the ego
    first = np.where(diff.any(axis=1), diff.argmax(axis=1), -1)
    acausal = []
    for i in np.flatnonzero(first > 0):
        if i == 0:
            continue
        k = first[i]
        sources = [j for j in range(len(a)) if 0 <= first[j] < k or j == 0]
        near = min(
            min(
                np.linalg.norm(a[j, k - 1] - a[i, k - 1]), np.linalg.norm(b[j, k - 1] - b[i, k - 1])
            )
            for j in sources
        )
        if near > 60.0:
            acausal.append(int(i))
    changed = int((first[1:] >= 0).sum())
    if shared:
        assert acausal, "the shared stream should spread the change far away at once"
    else:
        assert changed > 0  # the ego's own neighbourhood did react
        assert acausal == [], f"agents changed with no change near them: {acausal}"


def test_ego_standing_on_a_zebra_keeps_pedestrians_off_it() -> None:
    """ego_stops_on_crossing: the ego stands on a zebra; a pedestrian at its kerb may not step
    on (the gap check refuses); with the ego on another road the pedestrian may."""
    from ppad_opt.world.vehicles import path_ahead

    sim = _bare()
    lanes = sim.road_map.lanes
    found = [(lid, zc) for lid, zcs in sim.tables.crossings.items() for zc in zcs]
    assert found, "the tiny map of seed 0 has no zebra: change the seed"
    lane, zebra = found[0]
    road_id = lanes[lane].road_id
    elsewhere = next(
        ln.id
        for ln in lanes
        if ln.kind is LaneKind.ROAD and ln.road_id != road_id and ln.length > 20
    )
    edge = next(e for e in sim.road_map.ped_edges if e.crossing_id == zebra.crossing_id)
    kerb = edge.path.xy[0]
    on_zebra = (zebra.s_enter + zebra.s_exit) / 2
    for where, s, allowed in ((lane, on_zebra, False), (elsewhere, 10.0, True)):
        _park_ego(sim, where, s, 0.0)
        view = sim._view()
        paths = {id(v): path_ahead(v, view) for v in sim.vehicles}
        assert sim._gap_check(paths)(road_id, zebra.crossing_id, kerb) is allowed, where


def test_ego_beside_a_car_is_no_gap_for_its_lane_change() -> None:
    """ego_in_the_gap: the ego drives 1 m ahead of a car astride the line to the neighbour
    lane, its centre 2.5 cm on the car's own lane: by lane membership it is only in the car's
    lane, yet the car may not change into the neighbour lane (MOBIL safety finds the ego's
    proxy there); with the ego 60 m further on, it may."""
    from ppad_opt.world.vehicles import _safe_to_change

    sim = _bare()
    curb, left = _two_lane_road(sim)
    veh = _follower(sim, curb, 20.0, 8.0)
    width = sim.road_map.lanes[left].width_m
    for s, allowed in ((21.0, False), (80.0, True)):
        x, y, yaw = sim.tables.geom[left].pose(s, -(width / 2 + sim.ego.width / 2 - 0.9))
        ext = sim.drive_ego_externally(route=[])
        ext.place(np.array([x, y]), yaw, 8.0, 0.0)
        assert _safe_to_change(veh, left, sim._view()) is allowed, s
