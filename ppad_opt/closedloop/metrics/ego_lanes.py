"""Which lanes the ego occupies per step: the lanes of its corners and of its centre.

Source: nuplan-devkit `planning/metrics/utils/route_extractor.py` (re-implemented).

- Lanes of a point: the road lanes that contain it, or if none, every connector that
  contains it (`get_current_route_objects`: the LANE layer first, then LANE_CONNECTOR).
  nuPlan searches a corner's previous lanes first; here every corner is looked up afresh.
- In a single lane (`extract_common_or_connecting_route_objs`): every corner is in a lane,
  and either one lane holds all four, or the rear corners share a lane or one's lane leads
  into the other's, and each front corner's lane (or a predecessor of it) is the diagonal
  rear corner's lane (or a successor of it). Otherwise the ego is in several lanes or
  (partly) outside the lanes: nuPlan's "multiple lanes or non-drivable area".
- The centre's route (`get_route` + `remove_extra_lane_connectors`): the previous step's lanes
  that still hold the centre, else the successors of a single previous lane that do, else the
  lanes of the point; a centre found in a different connector (or in a junction but in no
  lane) right after a connector keeps the previous connectors within 5 m. A backward pass
  then narrows a set of several connectors to the next step's subset of it, or to those
  leading into the next step's road lane. The first lane of the set is the one the direction
  and speed limit metrics use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ppad_opt.closedloop.metrics.road_index import RoadIndex

__all__ = ["EgoLanes", "ego_lanes", "point_lanes"]

CONNECTOR_KEEP_DISTANCE_M = 5.0  # nuPlan get_route: previous connectors kept within this

# corner order of geometry.box_corners_2d: front-right, front-left, rear-left, rear-right
_FR, _FL, _RL, _RR = 0, 1, 2, 3


@dataclass(frozen=True)
class EgoLanes:
    """The ego's lanes over N steps.

    corner_in_lane: (N, 4) bool, corner in some lane (box_corners_2d order);
    in_single_lane: (N,) bool (module docstring); center_route: N tuples of lane indices,
    the centre's lanes (empty: in none).
    """

    corner_in_lane: np.ndarray
    in_single_lane: np.ndarray
    center_route: tuple[tuple[int, ...], ...]


def point_lanes(membership_row: np.ndarray, is_connector: np.ndarray) -> frozenset[int]:
    """The lanes of one point from its (L,) membership: road lanes first, else connectors."""
    inside = np.flatnonzero(membership_row)
    roads = inside[~is_connector[inside]]
    return frozenset(int(i) for i in (roads if roads.size else inside))


def _with_successors(road: RoadIndex, lanes: frozenset[int]) -> frozenset[int]:
    out = set(lanes)
    for lane in lanes:
        out |= road.successors(lane)
    return frozenset(out)


def _with_predecessors(road: RoadIndex, lanes: frozenset[int]) -> frozenset[int]:
    out = set(lanes)
    for lane in lanes:
        out |= road.predecessors(lane)
    return frozenset(out)


def _single_lane(road: RoadIndex, corners: tuple[frozenset[int], ...]) -> bool:
    """nuPlan's common-or-connected test of one step's four corner lane sets."""
    if not all(corners):
        return False
    fr, fl, rl, rr = corners
    if fr & fl & rl & rr:
        return True
    rr_out, rl_out = _with_successors(road, rr), _with_successors(road, rl)
    if not ((rl & rr_out) | (rr & rl_out)):
        return False
    fl_in, fr_in = _with_predecessors(road, fl), _with_predecessors(road, fr)
    return bool((fl_in & rr_out) & (fr_in & rl_out))


def _center_route(
    road: RoadIndex, center_xy: np.ndarray, membership: np.ndarray, in_junction: np.ndarray
) -> list[list[int]]:
    is_conn = road.is_connector
    route: list[list[int]] = []
    current: list[int] = []
    for k in range(center_xy.shape[0]):
        row = membership[k]
        if current:
            kept = [lane for lane in current if row[lane]]
            if not kept and len(current) == 1:
                kept = sorted(lane for lane in road.successors(current[0]) if row[lane])
            current = kept
        if not current:
            current = sorted(point_lanes(row, is_conn))
            prev = route[-1] if route else []
            in_other_connector = bool(current) and bool(is_conn[current[0]])
            if (
                k > 1
                and prev
                and is_conn[prev[0]]
                and (in_other_connector or (not current and in_junction[k]))
            ):
                near = [
                    lane
                    for lane in prev
                    if road.lane_distance(lane, center_xy[k])[0] < CONNECTOR_KEEP_DISTANCE_M
                ]
                current = near or current
        route.append(current)
    for k in range(len(route) - 2, -1, -1):
        cur, nxt = route[k], route[k + 1]
        if len(cur) <= 1:
            continue
        if nxt and len(cur) > len(nxt) and set(nxt) <= set(cur):
            route[k] = cur = nxt
        if len(cur) > 1 and nxt and not is_conn[nxt[0]]:
            into = [lane for lane in cur if nxt[0] in road.successors(lane)]
            if into:
                route[k] = into
    return route


def ego_lanes(road: RoadIndex, corners: np.ndarray, center_xy: np.ndarray) -> EgoLanes:
    """The ego's lanes from its box corners (N, 4, 2) and centre (N, 2) [m] (module docstring)."""
    n = corners.shape[0]
    membership = road.lane_membership(np.concatenate([corners.reshape(-1, 2), center_xy]))
    corner_m = membership[: 4 * n].reshape(n, 4, -1)
    center_m = membership[4 * n :]
    is_conn = road.is_connector
    single = np.zeros(n, dtype=bool)
    cache: dict[tuple[frozenset[int], ...], bool] = {}
    for k in range(n):
        sets = tuple(point_lanes(corner_m[k, c], is_conn) for c in range(4))
        if sets not in cache:
            cache[sets] = _single_lane(road, sets)
        single[k] = cache[sets]
    route = _center_route(road, center_xy, center_m, road.in_junction(center_xy))
    return EgoLanes(
        corner_in_lane=corner_m.any(axis=-1),
        in_single_lane=single,
        center_route=tuple(tuple(r) for r in route),
    )
