"""What a driver is and sees: `Vehicle` (its state on the lane graph and its driver) and
`TrafficView` (the traffic around it this step). The behaviour, from route choice to lane
changes, is in `ppad_opt.world.vehicles`.
"""

from dataclasses import dataclass, field

import numpy as np

from ppad_opt.world.idm import IdmParams
from ppad_opt.world.junction_control import JunctionControl
from ppad_opt.world.lane_geometry import LaneTables
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.world_config import DriverConfig

__all__ = ["TrafficView", "Vehicle"]


@dataclass
class Vehicle:
    """A vehicle on the lane graph; (lane, s, d) is the box centre, d left of the lane centre."""

    id: int
    category: str
    size_wlh: np.ndarray
    lane: int
    s: float
    v: float
    idm: IdmParams
    speed_factor: float
    turn_probs: tuple[float, float, float]
    driver: DriverConfig
    is_ego: bool = False
    a: float = 0.0
    d: float = 0.0
    d_rate: float = 0.0
    route: list[int] = field(default_factory=list)
    required_lane: int = -1
    junction: int = -1
    lc_target: int = -1
    lc_source: int = -1
    lc_sign: int = 0
    lc_progress: float = 0.0
    lc_switched: bool = False
    lc_timer: float = 0.0
    wait_s: float = 0.0
    stopped_s: float = 0.0  # time continuously at standstill [s]
    prev_lane: int = -1  # the lane before the current one
    external: bool = False  # moved by the closed loop, not by its driver (`external_ego`)
    rng: np.random.Generator | None = None  # its own stream (closed loop), else the shared one

    @property
    def length(self) -> float:
        return float(self.size_wlh[1])

    @property
    def width(self) -> float:
        return float(self.size_wlh[0])

    @property
    def in_lane_change(self) -> bool:
        return self.lc_target >= 0


@dataclass
class TrafficView:
    """What a driver perceives this step (built once per step by the simulator).

    occupants: lane -> [(s, vehicle)] sorted by s (vehicles changing lanes are on both);
    obstacles: lane -> arc lengths of pedestrians on that lane's roadway;
    walkers: zebra -> [(lateral offset on the road [m], walking direction +-1)] of the
    pedestrians on it.
    """

    road_map: RoadMap
    tables: LaneTables
    junctions: JunctionControl
    occupants: dict[int, list[tuple[float, Vehicle]]]
    obstacles: dict[int, list[float]]
    walkers: dict[int, list[tuple[float, int]]]
    t_s: float
    rng: np.random.Generator

    def crossing_blocks(self, crossing_id: int, lane_id: int) -> bool:
        """A pedestrian on the zebra has not yet passed this lane (by more than 1.8 m)."""
        d_lane = self.tables.lane_offset[lane_id]
        return any(sign * (d_lane - d) > -1.8 for d, sign in self.walkers.get(crossing_id, []))
