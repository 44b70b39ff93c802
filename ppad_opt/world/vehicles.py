"""Lane-following vehicles: route choice, IDM longitudinal control, lane changes, yielding.

The ego expert is a Vehicle too (with its own driver parameters and turn preferences), so the
ground-truth plan obeys exactly the rules the other traffic does.
"""

import numpy as np

from ppad_opt.world.idm import (
    idm_follow,
    idm_free,
    lane_change_offset,
    lane_change_rate,
)
from ppad_opt.world.junction_control import Approach
from ppad_opt.world.road_map import LaneKind, Turn
from ppad_opt.world.vehicle_state import TrafficView, Vehicle

LOOKAHEAD_M = 80.0
REQUEST_DISTANCE_M = 12.0  # approach a junction this close to the stop line, or
APPROACH_TIME_S = 4.5  # this many seconds before it at the current speed
CROSSING_STOP_GAP_M = 1.5
COMMIT_DECEL_MPS2 = 4.0  # closer to the stop line than its braking distance at this: go
LC_MIN_SPEED_MPS = 2.0
LC_FULL_RATE_SPEED_MPS = 5.0  # slower vehicles change lanes proportionally more slowly
LC_CLEAR_M = 25.0  # no lane change while another vehicle this close merges into that gap
LC_CHECK_PERIOD_S = 1.0
LONG_VEHICLE_M = 7.0  # longer vehicles are posed along the chord under their axles
CHORD_FRACTION = 0.4  # axle points at +-0.4 L around the centre
REPLAN_AFTER_S = 6.0  # give up a mandatory lane change after waiting this long


def plan_movement(veh: Vehicle, view: TrafficView, from_current_only: bool = False) -> None:
    """Choose the manoeuvre at the end of the current road and the lane it must leave from."""
    lanes = view.road_map.lanes
    lane = lanes[veh.lane]
    road = view.road_map.roads[lane.road_id]
    same_dir = road.lanes_fwd if lane.direction > 0 else road.lanes_bwd
    sources = [veh.lane] if from_current_only else same_dir
    options = [c for lid in sources for c in lanes[lid].successors]
    if not options:
        options = list(lane.successors)
    by_turn: dict[Turn, list[int]] = {}
    for c in options:
        by_turn.setdefault(lanes[c].turn, []).append(c)
    turns = sorted(by_turn)
    p = np.array([veh.turn_probs[t] for t in turns], dtype=float)
    p = p / p.sum() if p.sum() > 0 else np.full(len(turns), 1.0 / len(turns))
    rng = veh.rng if veh.rng is not None else view.rng
    turn = turns[int(rng.choice(len(turns), p=p))]
    cands = by_turn[turn]
    own = [c for c in cands if lanes[c].predecessors[0] == veh.lane]
    if own and rng.random() < veh.driver.keep_lane_prob:
        cands = own  # else any lane offering the manoeuvre: a lane change on the way
    conn = cands[int(rng.integers(len(cands)))]
    veh.route = [conn, lanes[conn].successors[0]]
    veh.required_lane = lanes[conn].predecessors[0]
    veh.junction = lanes[conn].intersection_id
    veh.wait_s = 0.0


def path_ahead(veh: Vehicle, view: TrafficView) -> list[tuple[int, float]]:
    """[(lane, path distance from the vehicle to that lane's s = 0)] up to the lookahead."""
    geom = view.tables.geom
    out = [(veh.lane, -veh.s)]
    dist = geom[veh.lane].length - veh.s
    for lid in veh.route:
        if dist > LOOKAHEAD_M:
            break
        out.append((lid, dist))
        dist += geom[lid].length
    return out


def _leader(
    veh: Vehicle, view: TrafficView, path: list[tuple[int, float]]
) -> tuple[float, float] | None:
    """(bumper gap [m], leader speed [m/s]) of the nearest vehicle ahead on the path,
    including vehicles on sibling connectors (same entry lane) while the two still overlap."""
    for k, (lid, off) in enumerate(path):
        best: tuple[float, Vehicle] | None = None
        lanes = [(lid, float("inf")), *view.tables.siblings.get(lid, [])]
        for lane, s_max in lanes:
            for s_o, other in view.occupants.get(lane, []):
                if other is veh or (k == 0 and s_o <= veh.s) or s_o > s_max:
                    continue
                if best is None or off + s_o < best[0]:
                    best = (off + s_o, other)
                break
        if best is not None:
            gap = best[0] - (veh.length + best[1].length) / 2
            if gap < LOOKAHEAD_M:
                return gap, best[1].v
    return None


def _desired_speed(veh: Vehicle, view: TrafficView, path: list[tuple[int, float]]) -> float:
    """Desired speed: the lane speed limit, the class's own speed, and every curve ahead
    (each reachable by braking at the tables' comfortable deceleration)."""
    lanes, geom = view.road_map.lanes, view.tables.geom
    v0 = veh.speed_factor * lanes[veh.lane].speed_limit_mps
    if veh.idm.desired_speed_mps > 0:  # classes with their own speed (buses, bicycles, ...)
        v0 = min(v0, veh.idm.desired_speed_mps)
    v2 = v0 * v0
    for lid, off in path:
        v2 = min(v2, geom[lid].reachable_speed2(max(0.0, -off), off, view.tables.decel))
    return float(np.sqrt(max(v2, 0.0)))


def decide_accel(veh: Vehicle, view: TrafficView) -> float:
    """IDM acceleration [m/s^2] against the leader, stop lines, busy zebras and pedestrians."""
    path = path_ahead(veh, view)
    v0 = _desired_speed(veh, view, path)
    acc = idm_free(veh.v, v0, veh.idm)
    leader = _leader(veh, view, path)
    if leader is not None:
        acc = min(acc, idm_follow(veh.v, v0, leader[0], veh.v - leader[1], veh.idm))
    other = lane_change_other_lane(veh)
    if other >= 0:  # straddling two lanes: keep distance to the leader in both
        gap, _, lead, _ = _neighbour_gaps(veh, other, view)
        if lead is not None:
            acc = min(acc, idm_follow(veh.v, v0, gap, veh.v - lead.v, veh.idm))
    half = veh.length / 2
    lanes = view.road_map.lanes
    for lid, off in path:
        kind = lanes[lid].kind
        if kind is LaneKind.ROAD and lid == veh.lane and veh.junction >= 0:
            stop_s = view.tables.junction_stop_s.get(lid)
            granted = view.junctions.is_granted(veh.junction, veh.id)
            if stop_s is not None and not granted:
                gap = off + stop_s - half
                if gap > -0.5:
                    acc = min(acc, idm_follow(veh.v, v0, gap, veh.v, veh.idm, s0=0.3))
        for lc in view.tables.crossings.get(lid, []):
            if view.crossing_blocks(lc.crossing_id, lid):
                gap = off + lc.s_enter - CROSSING_STOP_GAP_M - half
                if gap > 0.0 and veh.v * veh.v / (2 * gap) < veh.driver.max_decel_mps2:
                    acc = min(acc, idm_follow(veh.v, v0, gap, veh.v, veh.idm, s0=0.3))
        for s_ped in view.obstacles.get(lid, []):
            gap = off + s_ped - half - 0.6
            if 0.0 < gap < LOOKAHEAD_M:
                acc = min(acc, idm_follow(veh.v, v0, gap, veh.v, veh.idm, s0=1.0))
    return max(-veh.driver.max_decel_mps2, min(acc, veh.idm.max_accel_mps2))


def _neighbour_gaps(
    veh: Vehicle, target: int, view: TrafficView
) -> tuple[float, float, Vehicle | None, Vehicle | None]:
    """(gap ahead, gap behind, leader, follower) on an adjacent lane at the vehicle's position."""
    geom = view.tables.geom
    s_t = veh.s * geom[target].length / geom[veh.lane].length
    ahead: tuple[float, Vehicle | None] = (1e9, None)
    behind: tuple[float, Vehicle | None] = (1e9, None)
    for s_o, other in view.occupants.get(target, []):
        if other is veh:
            continue
        gap = abs(s_o - s_t) - (veh.length + other.length) / 2
        if s_o >= s_t and gap < ahead[0]:
            ahead = (gap, other)
        elif s_o < s_t and gap < behind[0]:
            behind = (gap, other)
    return ahead[0], behind[0], ahead[1], behind[1]


def _merging_nearby(veh: Vehicle, target: int, view: TrafficView) -> bool:
    """Someone within LC_CLEAR_M is already changing into `target`, or out of it into ours."""
    for lane in (target, veh.lane):
        for s_o, other in view.occupants.get(lane, []):
            if other is veh or abs(s_o - veh.s) > LC_CLEAR_M or not other.in_lane_change:
                continue
            if other.lc_target == target or (
                other.lc_source == target and other.lc_target == veh.lane
            ):
                return True
    return False


def _safe_to_change(veh: Vehicle, target: int, view: TrafficView) -> bool:
    """MOBIL-style safety: room ahead and behind on `target`, nobody braking harder than
    lane_change_safe_decel_mps2 for us, and nobody else merging into the same gap."""
    if _merging_nearby(veh, target, view):
        return False
    g_front, g_back, lead, foll = _neighbour_gaps(veh, target, view)
    b_safe = veh.driver.lane_change_safe_decel_mps2
    if g_front < 2.0 + 0.3 * veh.v or g_back < 1.5:
        return False
    if (
        lead is not None
        and idm_follow(veh.v, veh.v + 1, g_front, veh.v - lead.v, veh.idm) < -b_safe
    ):
        return False
    if (
        foll is not None
        and idm_follow(foll.v, foll.v + 1, g_back, foll.v - veh.v, foll.idm) < -b_safe
    ):
        return False
    return True


def consider_lane_change(veh: Vehicle, view: TrafficView, dt: float) -> None:
    """Start a mandatory (route) or discretionary (overtaking) lane change when safe."""
    lanes, geom = view.road_map.lanes, view.tables.geom
    lane = lanes[veh.lane]
    if veh.in_lane_change or lane.kind is not LaneKind.ROAD or veh.v < LC_MIN_SPEED_MPS:
        return
    remaining = geom[veh.lane].length - veh.s
    need = veh.v * veh.driver.lane_change_duration_s + 8.0
    if veh.required_lane >= 0 and veh.required_lane != veh.lane:
        target = lane.left_id if lanes[veh.required_lane].index > lane.index else lane.right_id
        if target is not None and remaining > need and _safe_to_change(veh, target, view):
            _start_lane_change(veh, target, 1 if target == lane.left_id else -1)
        return
    veh.lc_timer += dt
    if veh.lc_timer < LC_CHECK_PERIOD_S or remaining < need + 40.0:
        return
    veh.lc_timer = 0.0
    leader = _leader(veh, view, path_ahead(veh, view)[:1])
    desired = veh.speed_factor * lane.speed_limit_mps
    if (
        leader is None
        or leader[0] > 35.0
        or leader[1] > desired - veh.driver.discretionary_gain_mps
    ):
        return
    exit_road = lanes[veh.route[1]].road_id if len(veh.route) > 1 else -1
    for target, sign in ((lane.left_id, 1), (lane.right_id, -1)):
        if target is None:
            continue
        conns = [
            c
            for c in lanes[target].successors
            if lanes[lanes[c].successors[0]].road_id == exit_road
        ]
        g_front, _, lead, _ = _neighbour_gaps(veh, target, view)
        better = lead is None or g_front > leader[0] + 10.0 or lead.v > leader[1] + 2.0
        if conns and better and _safe_to_change(veh, target, view):
            _start_lane_change(veh, target, sign)
            veh.route = [conns[0], lanes[conns[0]].successors[0]]
            veh.required_lane = target
            return


def _start_lane_change(veh: Vehicle, target: int, sign: int) -> None:
    veh.lc_target, veh.lc_source, veh.lc_sign = target, veh.lane, sign
    veh.lc_progress, veh.lc_switched = 0.0, False


def lane_change_other_lane(veh: Vehicle) -> int:
    """The second lane a lane-changing vehicle occupies (-1 when not changing lanes)."""
    if not veh.in_lane_change:
        return -1
    return veh.lc_source if veh.lc_switched else veh.lc_target


def advance(veh: Vehicle, view: TrafficView, dt: float) -> None:
    """Integrate speed and position, progress lane changes, move along the route."""
    v_new = max(0.0, veh.v + veh.a * dt)
    ds = 0.5 * (veh.v + v_new) * dt
    veh.v = v_new
    veh.stopped_s = veh.stopped_s + dt if v_new < 0.3 else 0.0
    geom, lanes = view.tables.geom, view.road_map.lanes
    if veh.in_lane_change:
        width = lanes[veh.lane].width_m
        rate = min(1.0, veh.v / LC_FULL_RATE_SPEED_MPS) / veh.driver.lane_change_duration_s
        veh.lc_progress += dt * rate
        if not veh.lc_switched and veh.lc_progress >= 0.5:
            veh.s *= geom[veh.lc_target].length / geom[veh.lane].length
            veh.lane, veh.lc_switched = veh.lc_target, True
        shift = lane_change_offset(veh.lc_progress) - (1.0 if veh.lc_switched else 0.0)
        veh.d = veh.lc_sign * width * shift
        veh.d_rate = veh.lc_sign * width * lane_change_rate(veh.lc_progress) * rate  # d(d)/dt
        if veh.lc_progress >= 1.0:
            veh.lc_target, veh.d, veh.d_rate = -1, 0.0, 0.0
    veh.s += ds
    while veh.s > geom[veh.lane].length:
        veh.s -= geom[veh.lane].length
        if veh.in_lane_change:
            veh.lc_target, veh.d, veh.d_rate = -1, 0.0, 0.0
        if not veh.route:
            plan_movement(veh, view)
        prev_kind = lanes[veh.lane].kind
        veh.prev_lane = veh.lane
        veh.lane = veh.route.pop(0)
        if lanes[veh.lane].kind is LaneKind.ROAD and prev_kind is LaneKind.CONNECTOR:
            plan_movement(veh, view)


def approach(veh: Vehicle, view: TrafficView, dt: float) -> Approach | None:
    """The vehicle's approach to its next junction, if it is close to the stop line, in the
    lane its connector leaves from, and not held up by a busy zebra before the line.

    Also gives up a mandatory lane change that has not happened after REPLAN_AFTER_S of
    waiting, re-planning a manoeuvre from the current lane.
    """
    lanes = view.road_map.lanes
    if lanes[veh.lane].kind is not LaneKind.ROAD or veh.junction < 0:
        return None
    if veh.lane != veh.required_lane:
        if veh.v < 0.5 and not veh.external:
            veh.wait_s += dt
            if veh.wait_s > REPLAN_AFTER_S:
                plan_movement(veh, view, from_current_only=True)
        return None
    stop_s = view.tables.junction_stop_s.get(veh.lane, view.tables.geom[veh.lane].length)
    to_line = stop_s - veh.s - veh.length / 2
    if to_line > max(REQUEST_DISTANCE_M, veh.v * APPROACH_TIME_S + 5.0):
        return None
    for lc in view.tables.crossings.get(veh.lane, []):
        ahead = lc.s_enter - veh.s
        if 0.0 < ahead < stop_s - veh.s and view.crossing_blocks(lc.crossing_id, veh.lane):
            return None  # a zebra before the junction is busy: not ready yet
    committed = to_line < veh.v * veh.v / (2.0 * COMMIT_DECEL_MPS2)
    eta = max(to_line, 0.0) / max(veh.v, 0.5)
    return Approach(veh.id, veh.route[0], to_line, eta, veh.v < 0.5, committed)


def _path_point(veh: Vehicle, view: TrafficView, s: float) -> tuple[float, float]:
    """Point of the vehicle's path at arc length s of its current lane, reaching back into
    the lane it came from (s < 0) or ahead into its route (s > length)."""
    geom = view.tables.geom
    lane, length = veh.lane, geom[veh.lane].length
    if s < 0.0 and veh.prev_lane >= 0:
        lane, s = veh.prev_lane, geom[veh.prev_lane].length + s
    elif s > length and veh.route:
        lane, s = veh.route[0], s - length
    x, y, _ = geom[lane].pose(s, veh.d)
    return x, y


def pose(veh: Vehicle, view: TrafficView) -> tuple[float, float, float]:
    """(x, y, yaw) of the box centre in the map frame.

    Long vehicles (buses, trucks, trailers) are aligned with the chord between the path
    points under their front and rear instead of the tangent at their centre, so their body
    tracks the path in turns rather than swinging its rear across the next lane.
    """
    geom = view.tables.geom[veh.lane]
    x, y, yaw = geom.pose(veh.s, veh.d)
    if veh.length > LONG_VEHICLE_M:
        half = CHORD_FRACTION * veh.length
        xa, ya = _path_point(veh, view, veh.s - half)
        xb, yb = _path_point(veh, view, veh.s + half)
        yaw = float(np.arctan2(yb - ya, xb - xa))
    if veh.d_rate != 0.0:
        yaw += float(np.arctan2(veh.d_rate, max(veh.v, 1.0)))
    return x, y, yaw
