"""Right of way at an unsignalised junction, on a hand-made crossroads.

`crossroads()`: junction 0 at the origin with one-lane arms E, N, W, S (right-hand traffic);
W-E is the priority road because it has the most connectors. Connectors (id: movement):

    8 W->E   9 E->W   14 W->S (right)   16 E->N (right)       rank 0 (priority road)
    12 E->S (left, across oncoming W->E)                       rank 1
    10 S->N  11 N->S  13 S->E (right)   15 N->E (left)         rank 2 (minor road)

Conflicts are the crossings and merges of those paths (see CONFLICT_PAIRS).
"""

import numpy as np
import pytest
from shapely.geometry import LineString

from ppad_opt.world.junction_control import (
    GAP_TIME_S,
    GRANT_TIMEOUT_S,
    MAX_WAIT_S,
    Approach,
    JunctionControl,
    connector_ranks,
)
from ppad_opt.world.polyline import Polyline, bezier
from ppad_opt.world.road_gen import generate_road_map
from ppad_opt.world.road_map import Intersection, Lane, LaneKind, RoadMap, Turn
from ppad_opt.world.world_config import RoadMapConfig

J = 0  # the junction id
HALF_LANE = 1.75
ROADS = {"E": 0, "N": 1, "W": 2, "S": 3}
OUTWARD = {"E": (1.0, 0.0), "N": (0.0, 1.0), "W": (-1.0, 0.0), "S": (0.0, -1.0)}
IN_LANE = {"E": 0, "N": 1, "W": 2, "S": 3}  # towards the junction
OUT_LANE = {"E": 4, "N": 5, "W": 6, "S": 7}  # away from it
CONNECTORS = {  # id: (from arm, to arm, turn)
    8: ("W", "E", Turn.STRAIGHT),
    9: ("E", "W", Turn.STRAIGHT),
    10: ("S", "N", Turn.STRAIGHT),
    11: ("N", "S", Turn.STRAIGHT),
    12: ("E", "S", Turn.LEFT),
    13: ("S", "E", Turn.RIGHT),
    14: ("W", "S", Turn.RIGHT),
    15: ("N", "E", Turn.LEFT),
    16: ("E", "N", Turn.RIGHT),
}
CONFLICT_PAIRS = [
    (8, 10), (8, 11), (8, 12), (8, 13), (8, 15),
    (9, 10), (9, 11), (9, 15),
    (10, 12), (10, 15), (10, 16),
    (11, 12), (11, 14),
    (12, 14), (12, 15),
    (13, 15),
]  # fmt: skip
EXPECTED_RANKS = {8: 0, 9: 0, 14: 0, 16: 0, 12: 1, 10: 2, 11: 2, 13: 2, 15: 2}


def _lane_end(arm: str, incoming: bool, dist_m: float) -> np.ndarray:
    """A point dist_m out along an arm, on its incoming or outgoing lane (drive on the right)."""
    u = np.array(OUTWARD[arm])
    right_of_outward = np.array([u[1], -u[0]])
    return dist_m * u + (-1.0 if incoming else 1.0) * HALF_LANE * right_of_outward


def crossroads() -> RoadMap:
    lanes: list[Lane] = []
    for arm, road in ROADS.items():
        line = Polyline.from_points(np.stack([_lane_end(arm, True, 60), _lane_end(arm, True, 8)]))
        lanes.append(Lane(IN_LANE[arm], LaneKind.ROAD, line, 3.5, 13.0, road, 1))
    for arm, road in ROADS.items():
        line = Polyline.from_points(np.stack([_lane_end(arm, False, 8), _lane_end(arm, False, 60)]))
        lanes.append(Lane(OUT_LANE[arm], LaneKind.ROAD, line, 3.5, 13.0, road, -1))
    for cid, (src, dst, turn) in CONNECTORS.items():
        p0, p1 = _lane_end(src, True, 8), _lane_end(dst, False, 8)
        ctrl = bezier(p0, p0 - 4 * np.array(OUTWARD[src]), p1 - 4 * np.array(OUTWARD[dst]), p1, 30)
        lanes.append(
            Lane(
                id=cid,
                kind=LaneKind.CONNECTOR,
                centerline=Polyline.from_points(ctrl),
                width_m=3.5,
                speed_limit_mps=13.0,
                intersection_id=J,
                turn=turn,
                predecessors=[IN_LANE[src]],
                successors=[OUT_LANE[dst]],
            )
        )
        lanes[IN_LANE[src]].successors.append(cid)
        lanes[OUT_LANE[dst]].predecessors.append(cid)
    conflicts: dict[int, set[int]] = {c: set() for c in CONNECTORS}
    for a, b in CONFLICT_PAIRS:
        conflicts[a].add(b)
        conflicts[b].add(a)
    junction = Intersection(
        id=J,
        center=np.zeros(2),
        polygon=np.array([[-8.0, -8.0], [8.0, -8.0], [8.0, 8.0], [-8.0, 8.0]]),
        arms=[(road, False) for road in ROADS.values()],
        connectors=list(CONNECTORS),
        conflicts=conflicts,
    )
    return RoadMap(
        location="boston-seaport",
        canvas_edge=(3000.0, 3000.0),
        roads=[],
        lanes=lanes,
        intersections=[junction],
    )


def app(
    vehicle: int,
    connector: int,
    eta_s: float = 1.0,
    stopped: bool = False,
    committed: bool = False,
) -> Approach:
    """An approach eta_s from the stop line (at 5 m/s)."""
    return Approach(vehicle, connector, 5.0 * eta_s, eta_s, stopped, committed)


class Junction:
    """JunctionControl over `crossroads()`, one `tick` per simulator step."""

    def __init__(self) -> None:
        self.control = JunctionControl(crossroads())

    def tick(
        self,
        t_s: float,
        approaches: list[Approach],
        inside: tuple[int, ...] | list[int] = (),
        no_room: tuple[int, ...] = (),
    ) -> set[int]:
        """Update at t_s and return the vehicles that are cleared."""
        room = {c: c not in no_room for c in CONNECTORS}
        self.control.update({J: approaches}, {J: list(inside)}, room, t_s)
        return {a.vehicle for a in approaches if self.control.is_granted(J, a.vehicle)}


# ---------------------------------------------------------------- the fixture itself
def test_crossroads_conflicts_are_exactly_the_crossing_and_merging_paths() -> None:
    m = crossroads()
    lanes, junction = m.lanes, m.intersections[0]
    found = set()
    for a in junction.connectors:
        for b in junction.connectors:
            if a < b and lanes[a].predecessors != lanes[b].predecessors:
                merge = lanes[a].successors == lanes[b].successors
                lines = [LineString(lanes[c].centerline.xy) for c in (a, b)]
                if merge or lines[0].intersects(lines[1]):
                    found.add((a, b))
    assert found == set(CONFLICT_PAIRS)


# ---------------------------------------------------------------- ranks
def test_ranks_priority_road_straight_and_right_zero_its_left_one_minor_two() -> None:
    m = crossroads()
    assert connector_ranks(m.intersections[0], m.lanes) == EXPECTED_RANKS


def test_generated_map_ranks_are_all_zero_at_bends_and_two_armed_at_crossroads() -> None:
    m = generate_road_map(RoadMapConfig(grid=(3, 3)), "boston-seaport", np.random.default_rng(0))
    for junction in m.intersections:
        ranks = connector_ranks(junction, m.lanes)
        assert set(ranks) == set(junction.connectors)
        if len(junction.arms) == 2:
            assert set(ranks.values()) == {0}
        else:
            assert set(ranks.values()) <= {0, 1, 2} and 2 in ranks.values()
            priority_arms = {
                m.lanes[m.lanes[c].predecessors[0]].road_id for c, r in ranks.items() if r == 0
            }
            assert len(priority_arms) == 2


# ---------------------------------------------------------------- arrival order
def test_lone_approach_is_granted() -> None:
    assert Junction().tick(0.0, [app(1, 10)]) == {1}


def test_equal_rank_conflicting_approaches_go_in_arrival_order() -> None:
    """Minor S->N (vehicle 7) arrives before minor N->E (vehicle 3) while a car is crossing on
    W->E, which blocks both; when it has gone, 7 is cleared (not the lower id 3)."""
    j = Junction()
    assert j.tick(0.0, [app(7, 10)], inside=[8]) == set()
    assert j.tick(0.5, [app(7, 10), app(3, 15)], inside=[8]) == set()
    assert j.tick(1.0, [app(7, 10), app(3, 15)]) == {7}


def test_the_later_one_waits_while_the_first_is_inside_and_goes_when_it_leaves() -> None:
    j = Junction()
    assert j.tick(0.0, [app(7, 10)]) == {7}
    assert j.tick(0.5, [app(7, 10), app(3, 15)]) == {7}  # 3 arrives while 7 is cleared
    assert j.tick(1.0, [app(3, 15)], inside=[10]) == set()  # 7 is on its connector now
    assert j.tick(1.5, [app(3, 15)], inside=[10]) == set()
    assert j.tick(2.0, [app(3, 15)]) == {3}  # 7 has left the junction


def test_simultaneous_equal_rank_arrivals_are_ordered_by_vehicle_id() -> None:
    assert Junction().tick(0.0, [app(7, 10), app(3, 15)]) == {3}


def test_non_conflicting_approaches_are_granted_together() -> None:
    j = Junction()
    # W->E, E->W, E->N never cross each other; minor S->E merges with W->E and must wait
    cleared = j.tick(0.0, [app(1, 8), app(2, 9), app(3, 16), app(4, 13)])
    assert cleared == {1, 2, 3}


# ---------------------------------------------------------------- exits and commitment
def test_no_room_on_the_exit_lane_means_no_grant() -> None:
    j = Junction()
    assert j.tick(0.0, [app(1, 8)], no_room=(8,)) == set()
    assert j.tick(0.1, [app(1, 8)]) == {1}


def test_committed_approach_is_granted_even_into_a_busy_junction() -> None:
    j = Junction()
    assert j.tick(0.0, [app(1, 10, committed=True)], inside=[8], no_room=(10,)) == {1}


# ---------------------------------------------------------------- clearance timeout
def test_a_granted_vehicle_standing_still_loses_its_clearance_after_the_timeout() -> None:
    j = Junction()
    assert j.tick(0.0, [app(1, 10, stopped=True)]) == {1}
    assert j.tick(0.1, [app(1, 10, stopped=True), app(2, 15)]) == {1}
    t = GRANT_TIMEOUT_S  # not yet: the timeout is strict
    assert j.tick(t, [app(1, 10, stopped=True), app(2, 15)]) == {1}
    # back to the queue with a fresh arrival time: vehicle 2 (waiting since 0.1 s) goes first
    assert j.tick(t + 0.1, [app(1, 10, stopped=True), app(2, 15)]) == {2}


def test_a_granted_vehicle_that_is_moving_keeps_its_clearance() -> None:
    j = Junction()
    assert j.tick(0.0, [app(1, 10)]) == {1}
    assert j.tick(GRANT_TIMEOUT_S + 1.0, [app(1, 10), app(2, 15)]) == {1}


# ---------------------------------------------------------------- rank and gap time
@pytest.mark.parametrize(
    ("low_rank_connector", "label"), [(10, "minor S->N"), (12, "left turn E->S")]
)
def test_priority_straight_goes_before_an_earlier_lower_ranked_vehicle(
    low_rank_connector: int, label: str
) -> None:
    """Both wait behind a car crossing on N->E (conflicts with both); the priority W->E
    vehicle arrived later but is cleared first."""
    j = Junction()
    blocker = 15 if low_rank_connector == 10 else 11
    assert j.tick(0.0, [app(1, low_rank_connector)], inside=[blocker]) == set(), label
    assert j.tick(2.0, [app(1, low_rank_connector), app(2, 8)], inside=[blocker]) == set()
    assert j.tick(3.0, [app(1, low_rank_connector), app(2, 8)]) == {2}


def test_minor_vehicle_may_go_ahead_of_a_waiting_priority_vehicle_far_away() -> None:
    """The priority W->E vehicle cannot go (its exit is full); it is GAP_TIME_S + 2 s from its
    line, so the minor S->N vehicle takes the gap."""
    j = Junction()
    far = app(2, 8, eta_s=GAP_TIME_S + 2.0)
    assert j.tick(0.0, [app(1, 10), far], no_room=(8,)) == {1}


def test_minor_vehicle_yields_to_a_waiting_priority_vehicle_close_by() -> None:
    j = Junction()
    near = app(2, 8, eta_s=GAP_TIME_S - 2.0)
    assert j.tick(0.0, [app(1, 10), near], no_room=(8,)) == set()


# ---------------------------------------------------------------- long waits
@pytest.mark.parametrize(
    ("blocker_leaves_s", "first"), [(MAX_WAIT_S - 1.0, 2), (MAX_WAIT_S + 1.0, 1)]
)
def test_a_minor_vehicle_waiting_longer_than_max_wait_is_promoted(
    blocker_leaves_s: float, first: int
) -> None:
    """Minor S->N (1) waits from t = 0, priority W->E (2) from t = 10 s, both behind a car on
    N->E. Before MAX_WAIT_S the priority vehicle wins; after it the long waiter is promoted
    to rank 0 and, having arrived earlier, goes first."""
    j = Junction()
    assert j.tick(0.0, [app(1, 10)], inside=[15]) == set()
    assert j.tick(10.0, [app(1, 10), app(2, 8)], inside=[15]) == set()
    assert j.tick(blocker_leaves_s, [app(1, 10), app(2, 8)]) == {first}
