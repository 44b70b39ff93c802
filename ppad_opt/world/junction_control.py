"""Right of way at junctions without traffic lights (a camera-only model could not see them).

Each junction has a priority road: the straight pair of arms with the most lanes. Through and
right-turning traffic on it has rank 0, its left turns rank 1 (they yield to oncoming
traffic), everything from the minor arms rank 2. Every step the simulator reports the
vehicles inside the junction and those approaching it; an approacher is cleared when

- no conflicting connector is in use (inside, cleared, or committed to),
- no conflicting approacher of a better rank will reach its line within the gap time, and
- no earlier conflicting approacher of the same rank is still waiting, and
- its exit lane has room ("don't block the box").

A vehicle that has waited longer than MAX_WAIT_S is promoted to rank 0 (drivers let it in).
The state is rebuilt from what vehicles do each step, so no event can be missed.
"""

from dataclasses import dataclass, field

from ppad_opt.world.road_map import Intersection, Lane, LaneKind, RoadMap, Turn

GRANT_TIMEOUT_S = 6.0  # a clearance not used while standing still goes back to the queue
GAP_TIME_S = 4.0  # yield to a better-ranked conflicting vehicle arriving within this
MAX_WAIT_S = 15.0


@dataclass(frozen=True)
class Approach:
    """A vehicle about to enter: its connector, distance to the stop line [m], time to get
    there [s], whether it stands still and whether it is committed (cannot stop any more)."""

    vehicle: int
    connector: int
    distance_m: float
    eta_s: float
    stopped: bool = False
    committed: bool = False


@dataclass
class JunctionState:
    """arrival: vehicle -> time it started approaching [s]; granted: vehicle -> (connector,
    time of clearance [s]); rank: connector -> priority rank (0 best)."""

    junction: Intersection
    rank: dict[int, int]
    arrival: dict[int, float] = field(default_factory=dict)
    granted: dict[int, tuple[int, float]] = field(default_factory=dict)


def connector_ranks(junction: Intersection, lanes: list[Lane]) -> dict[int, int]:
    """Rank of each connector of a junction (see the module docstring)."""
    conns = [lanes[c] for c in junction.connectors if lanes[c].kind is LaneKind.CONNECTOR]

    def arm(lane_id: int) -> int:
        return lanes[lane_id].road_id

    best: tuple[int, int] | None = None
    best_key = (-1, 0.0)
    lanes_of = {arm(c.predecessors[0]): 0 for c in conns}
    for c in conns:
        lanes_of[arm(c.predecessors[0])] += 1
    for c in conns:
        if c.turn is not Turn.STRAIGHT:
            continue
        a, b = arm(c.predecessors[0]), arm(c.successors[0])
        key = (lanes_of.get(a, 0) + lanes_of.get(b, 0), -abs(c.length))
        if key > best_key:
            best_key, best = key, (a, b)
    ranks = {}
    for c in conns:
        src = arm(c.predecessors[0])
        if best is None or len(junction.arms) <= 2:
            ranks[c.id] = 0
        elif src in best:
            ranks[c.id] = 1 if c.turn is Turn.LEFT else 0
        else:
            ranks[c.id] = 2
    return ranks


class JunctionControl:
    """All junctions of a map."""

    def __init__(self, road_map: RoadMap) -> None:
        self.states = {
            j.id: JunctionState(j, connector_ranks(j, road_map.lanes))
            for j in road_map.intersections
        }

    def is_granted(self, junction_id: int, vehicle: int) -> bool:
        return vehicle in self.states[junction_id].granted

    def update(
        self,
        approaching: dict[int, list[Approach]],
        inside: dict[int, list[int]],
        exit_has_room: dict[int, bool],
        t_s: float,
    ) -> None:
        """Recompute clearances from this step's approaching/inside vehicles.

        approaching / inside: junction -> approaches / connectors in use;
        exit_has_room: connector -> whether its exit lane can take one more vehicle.
        """
        for jid, state in self.states.items():
            now = {a.vehicle: a for a in approaching.get(jid, [])}
            state.arrival = {v: t for v, t in state.arrival.items() if v in now}
            state.granted = {v: g for v, g in state.granted.items() if v in now}
            for v in now:
                state.arrival.setdefault(v, t_s)
            for v, (_, t_grant) in list(state.granted.items()):
                if now[v].stopped and not now[v].committed and t_s - t_grant > GRANT_TIMEOUT_S:
                    del state.granted[v]  # cleared but did not go: back to the queue
                    state.arrival[v] = t_s
            for a in now.values():
                if a.committed and a.vehicle not in state.granted:
                    state.granted[a.vehicle] = (a.connector, t_s)  # it will enter anyway
            if now:
                self._grant(state, now, set(inside.get(jid, [])), exit_has_room, t_s)

    def _grant(
        self,
        state: JunctionState,
        now: dict[int, Approach],
        inside: set[int],
        exit_has_room: dict[int, bool],
        t_s: float,
    ) -> None:
        conflicts = state.junction.conflicts

        def rank(v: int) -> int:
            waited = t_s - state.arrival[v]
            return 0 if waited > MAX_WAIT_S else state.rank.get(now[v].connector, 2)

        in_use = inside | {c for c, _ in state.granted.values()}
        order = sorted(now, key=lambda v: (rank(v), state.arrival[v], v))
        waiting: list[int] = []
        for v in order:
            if v in state.granted:
                continue
            conn = now[v].connector
            clash = bool(conflicts[conn] & in_use)
            for w in waiting:  # better or earlier conflicting vehicles still waiting
                if now[w].connector in conflicts[conn]:
                    if rank(w) < rank(v) and now[w].eta_s > GAP_TIME_S:
                        continue  # it is still far away: there is a gap before it
                    clash = True
                    break
            if not clash and exit_has_room.get(conn, True):
                state.granted[v] = (conn, t_s)
                in_use.add(conn)
            else:
                waiting.append(v)
