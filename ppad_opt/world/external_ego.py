"""An ego driven from outside the simulator (closed loop), placed on the lane graph by its
footprint so the other agents react to where it really is.

The closed loop moves the ego with its own dynamics; each step `ExternalEgo.place` matches the
box to the lanes: the *primary* lane (the ego's own lane for junction requests and for
pedestrians' gap checks) is the lane under the box centre that is closest in heading, the
expert route's lanes and the previous lane's successors first; every lane the footprint
overlaps gets a *proxy* occupant at the ego's arc length on it, moving at the ego's speed along
that lane. So an ego that straddles lanes, leaves its lane or cuts through a junction is a
leader for IDM and a gap for lane changes on every lane it touches, and a claimant at the
junction whose connector it is on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ppad_opt.geometry import box_corners_2d
from ppad_opt.world.lane_geometry import LaneTables
from ppad_opt.world.road_map import LaneKind, RoadMap
from ppad_opt.world.vehicle_state import Vehicle

__all__ = ["ExternalEgo", "LaneHit", "LaneLocator"]

MATCH_MARGIN_M = 0.5  # the centre may be this far outside a lane and still be matched to it
MAX_HEADING_ERROR_RAD = math.pi / 2  # primary lane: the ego must point along it


@dataclass(frozen=True)
class LaneHit:
    """The ego's box centre projected on a lane: arc length s [m], lateral offset d [m, left
    positive], heading error (ego yaw - lane yaw, wrapped) [rad]."""

    lane: int
    s: float
    d: float
    heading_error: float


class LaneLocator:
    """Which lanes a box covers, with a bounding-box prefilter (a few candidates per query)."""

    def __init__(self, road_map: RoadMap, tables: LaneTables) -> None:
        self.road_map, self.tables = road_map, tables
        boxes = []
        for lane in road_map.lanes:
            xy = lane.centerline.xy
            pad = lane.width_m / 2
            boxes.append((*(xy.min(axis=0) - pad), *(xy.max(axis=0) + pad)))
        self.bounds = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)

    def candidates(self, xy: np.ndarray, radius_m: float) -> np.ndarray:
        """Ids of the lanes whose padded bounding box comes within radius_m of xy."""
        b = self.bounds
        x, y = float(xy[0]), float(xy[1])
        near = (
            (b[:, 0] - radius_m <= x)
            & (x <= b[:, 2] + radius_m)
            & (b[:, 1] - radius_m <= y)
            & (y <= b[:, 3] + radius_m)
        )
        return np.flatnonzero(near)

    def footprint(
        self, center: np.ndarray, yaw: float, length_m: float, width_m: float
    ) -> tuple[list[LaneHit], list[LaneHit]]:
        """(lanes under the box centre, lanes the footprint overlaps), each as LaneHits of the
        centre. Overlap = the centre, a corner or an edge midpoint lies inside the lane
        (|d| <= width / 2, 0 <= s <= length)."""
        corners = np.asarray(box_corners_2d(center, length_m, width_m, yaw))
        mids = 0.5 * (corners + np.roll(corners, -1, axis=0))
        pts = np.concatenate([center[None], corners, mids], axis=0)
        under, overlap = [], []
        for lid in self.candidates(center, 0.5 * math.hypot(length_m, width_m)):
            lane = self.road_map.lanes[int(lid)]
            s, d = lane.centerline.project(pts)
            half = lane.width_m / 2
            inside = (np.abs(d) <= half) & (s > 0.0) & (s < lane.length)
            if not inside.any() and not abs(d[0]) <= half + MATCH_MARGIN_M:
                continue
            lane_yaw = self.tables.geom[lane.id].pose(float(s[0]))[2]
            err = math.remainder(yaw - lane_yaw, 2 * math.pi)
            hit = LaneHit(lane.id, float(s[0]), float(d[0]), err)
            if inside.any():
                overlap.append(hit)
            if abs(d[0]) <= half + MATCH_MARGIN_M and 0.0 <= s[0] <= lane.length:
                under.append(hit)
        return under, overlap


class ExternalEgo:
    """The closed loop's hold on the simulator's ego vehicle.

    route: the expert route's lanes in driving order (a preference when matching lanes, and
    the ego's route ahead while it stays on it).
    """

    def __init__(self, locator: LaneLocator, ego: Vehicle, route: Sequence[int]) -> None:
        self.locator = locator
        self.ego = ego
        self.route = [int(lane) for lane in route]
        self.center = np.zeros(2)
        self.yaw = 0.0
        self.proxies: list[Vehicle] = []
        ego.external = True

    def place(self, center_xy: np.ndarray, yaw: float, speed_mps: float, accel_mps2: float) -> None:
        """Put the ego's box centre at `center_xy` (2,) [m] with `yaw` [rad] and speed / accel
        along it; update its lane, arc length, offset, route and the proxies."""
        ego = self.ego
        self.center = np.asarray(center_xy, dtype=np.float64).copy()
        self.yaw = float(yaw)
        ego.v, ego.a = max(float(speed_mps), 0.0), float(accel_mps2)
        under, overlap = self.locator.footprint(self.center, self.yaw, ego.length, ego.width)
        aligned = [h for h in under if abs(h.heading_error) < MAX_HEADING_ERROR_RAD]
        if aligned:
            primary = min(aligned, key=lambda h: self._preference(h))
            if primary.lane != ego.lane:
                ego.prev_lane = ego.lane
            ego.lane, ego.s, ego.d = primary.lane, primary.s, primary.d
            self._route_from(primary.lane)
        self.proxies = [
            replace(
                ego,
                lane=h.lane,
                s=h.s,
                d=h.d,
                v=max(0.0, ego.v * math.cos(h.heading_error)),
                route=[],
                rng=None,
            )
            for h in overlap
        ]
        ego.stopped_s = ego.stopped_s + 0.1 if ego.v < 0.3 else 0.0

    def _preference(self, hit: LaneHit) -> tuple[int, float]:
        """Sort key of a primary-lane candidate: route and continuity first, then offset."""
        ego, lanes = self.ego, self.locator.road_map.lanes
        follows = hit.lane == ego.lane or hit.lane in lanes[ego.lane].successors
        rank = 0 if hit.lane in self.route else (1 if follows else 2)
        return rank, abs(hit.d) + abs(hit.heading_error)

    def _route_from(self, lane_id: int) -> None:
        """The ego's next lanes: the expert route after `lane_id`, else the first successors."""
        ego, lanes = self.ego, self.locator.road_map.lanes
        if lane_id in self.route:
            i = self.route.index(lane_id)
            ahead = self.route[i + 1 : i + 3]
        else:
            ahead = []
        last = ahead[-1] if ahead else lane_id
        while len(ahead) < 2 and lanes[last].successors:
            last = lanes[last].successors[0]
            ahead.append(last)
        ego.route = ahead
        if lanes[lane_id].kind is not LaneKind.ROAD:
            return  # inside a junction: it keeps the junction it entered
        if ahead and lanes[ahead[0]].kind is LaneKind.CONNECTOR:
            ego.junction, ego.required_lane = lanes[ahead[0]].intersection_id, lane_id
        else:
            ego.junction, ego.required_lane = -1, -1

    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) of the box centre, as `vehicles.pose` gives for simulated vehicles."""
        return float(self.center[0]), float(self.center[1]), self.yaw
