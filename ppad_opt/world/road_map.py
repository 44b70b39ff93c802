"""The world's road map: roads, lanes, intersections, crossings, sidewalks (map frame, metres).

Map frame = nuScenes global frame of one map location: x east, y north, origin at the SW
corner of the canvas. Traffic drives on the right; lane index 0 is the curb-side lane.
This model is what the simulator drives on, what the camera renderer paints and what the
exporter writes as a nuScenes map-expansion JSON.
"""

from dataclasses import dataclass, field
from enum import Enum, IntEnum

import numpy as np

from ppad_opt.world.polyline import Polyline


class LaneKind(Enum):
    """A lane on a road segment, or a lane connector inside an intersection."""

    ROAD = "road"
    CONNECTOR = "connector"


class Turn(IntEnum):
    """Manoeuvre of a lane connector (road lanes are STRAIGHT)."""

    STRAIGHT = 0
    LEFT = 1
    RIGHT = 2


@dataclass
class Lane:
    """One drivable lane or connector.

    centerline: in the direction of travel; width_m: lane width;
    road_id / direction: the road and whether it runs along (+1) or against (-1) its
    reference (-1 / 0 for connectors); index: 0 = curb-side lane of its direction;
    left_id / right_id: same-direction neighbours (None at the road centre / curb).
    """

    id: int
    kind: LaneKind
    centerline: Polyline
    width_m: float
    speed_limit_mps: float
    road_id: int = -1
    direction: int = 0
    index: int = 0
    left_id: int | None = None
    right_id: int | None = None
    intersection_id: int = -1
    turn: Turn = Turn.STRAIGHT
    successors: list[int] = field(default_factory=list)
    predecessors: list[int] = field(default_factory=list)

    @property
    def length(self) -> float:
        return self.centerline.length


@dataclass
class Road:
    """A two-way road between two intersections.

    reference: polyline from node_start's centre to node_end's centre; the road segment
    covers arc lengths [s_start, s_end] of it (the rest lies inside the intersections).
    lanes_fwd / lanes_bwd: lane ids along / against the reference, curb-side first.
    half_width_m: reference line to curb (lanes + parking strip).
    """

    id: int
    reference: Polyline
    s_start: float
    s_end: float
    node_start: int
    node_end: int
    lane_width_m: float
    lanes_per_direction: int
    parking_width_m: float
    sidewalk_width_m: float
    lanes_fwd: list[int] = field(default_factory=list)
    lanes_bwd: list[int] = field(default_factory=list)

    @property
    def half_width_m(self) -> float:
        return self.lanes_per_direction * self.lane_width_m + self.parking_width_m

    def lane_offset_m(self, index: int, direction: int) -> float:
        """Signed lateral offset of a lane centre from the reference (left positive)."""
        d = (self.lanes_per_direction - index - 0.5) * self.lane_width_m
        return -d if direction > 0 else d


@dataclass
class Intersection:
    """A junction of 2..4 roads.

    polygon: (K, 2) outline (curb to curb, rounded corners); arms: (road_id, at_road_end),
    counter-clockwise; conflicts: connector id -> ids of connectors whose paths cross or merge
    with it; corner_kerbs[k]: kerb line from arm k's left kerb to arm k+1's right kerb;
    corner_walkways[k]: the sidewalk polygon behind it.
    """

    id: int
    center: np.ndarray
    polygon: np.ndarray
    arms: list[tuple[int, bool]]
    connectors: list[int] = field(default_factory=list)
    conflicts: dict[int, set[int]] = field(default_factory=dict)
    corner_kerbs: list[np.ndarray] = field(default_factory=list)
    corner_walkways: list[np.ndarray] = field(default_factory=list)


@dataclass
class Crossing:
    """A zebra crossing across a road.

    polygon: (4, 2) curb to curb; s_m: arc length of its centre on the road reference;
    width_m: extent along the road; intersection_id: -1 for a mid-block crossing.
    """

    id: int
    road_id: int
    s_m: float
    width_m: float
    polygon: np.ndarray
    intersection_id: int = -1


@dataclass
class StopLine:
    """Where vehicles of `lane_ids` wait before a crossing or an intersection: (4, 2) polygon.

    s_m: arc length along each lane's centerline of the line (same for all lanes of it).
    """

    id: int
    polygon: np.ndarray
    lane_ids: list[int]
    s_m: dict[int, float]
    crossing_id: int = -1
    intersection_id: int = -1


@dataclass
class PedEdge:
    """An edge of the pedestrian network: a sidewalk stretch, a corner or a zebra crossing.

    Sidewalk stretches know their road, side (+1 left of the reference, -1 right) and the
    reference arc-length range they span; corners have road_id -1.
    """

    id: int
    path: Polyline
    node_a: int
    node_b: int
    crossing_id: int = -1
    road_id: int = -1
    side: int = 0
    s_range: tuple[float, float] = (0.0, 0.0)


@dataclass
class Marking:
    """A painted line: `kind` is lane_divider (dashed white) or road_divider (double yellow)."""

    kind: str
    line: Polyline
    road_id: int


@dataclass
class ParkingSpot:
    """A kerb-side parking place: centre (2,) and heading [rad] on a road's parking strip."""

    center: np.ndarray
    yaw: float
    road_id: int


@dataclass
class RoadMap:
    """The whole generated map of one location."""

    location: str
    canvas_edge: tuple[float, float]
    roads: list[Road]
    lanes: list[Lane]
    intersections: list[Intersection]
    crossings: list[Crossing] = field(default_factory=list)
    stop_lines: list[StopLine] = field(default_factory=list)
    sidewalks: list[np.ndarray] = field(default_factory=list)
    markings: list[Marking] = field(default_factory=list)
    ped_nodes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ped_edges: list[PedEdge] = field(default_factory=list)
    parking_spots: list[ParkingSpot] = field(default_factory=list)

    def road_polygon(self, road: Road) -> np.ndarray:
        """(K, 2) curb-to-curb outline of a road segment (intersections excluded)."""
        ref = road.reference.slice(road.s_start, road.s_end)
        left = ref.offset(road.half_width_m).xy
        right = ref.offset(-road.half_width_m).xy
        return np.concatenate([right, left[::-1]], axis=0)

    def lane_edges(self, lane: Lane) -> tuple[np.ndarray, np.ndarray]:
        """(left (N, 2), right (N, 2)) edges of a lane, in its direction of travel."""
        c = lane.centerline
        return c.offset(lane.width_m / 2).xy, c.offset(-lane.width_m / 2).xy

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of everything drawn, metres."""
        pts = [p for s in self.sidewalks for p in s] + [
            p for i in self.intersections for p in i.polygon
        ]
        arr = np.asarray(pts)
        return (
            float(arr[:, 0].min()),
            float(arr[:, 1].min()),
            float(arr[:, 0].max()),
            float(arr[:, 1].max()),
        )
