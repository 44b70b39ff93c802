"""The expert route of a scenario and the high-level command read from it.

The route is the path the expert's rear axle drove in the reference run (points >= 0.1 m
apart), from the scenario start to the expert's final position. The live command follows the
converter's definition (`ppad_opt.data.ego.command_from_future`: the x of the last waypoint of
a 3 s horizon in the planning frame, >= +threshold RIGHT, <= -threshold LEFT), applied to the
route instead of the true future: the waypoint is the route point `max(speed * horizon,
min_lookahead_m)` ahead of the ego's projection on the route. It needs the route (a navigation
system's output), never the ego's future.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.data.ego import command_from_future
from ppad_opt.geometry import invert_rigid, transform_points
from ppad_opt.types import Command, Trajectory
from ppad_opt.world.polyline import Polyline

__all__ = ["Route"]

POINT_SPACING_M = 0.1
MIN_LOOKAHEAD_M = 1.0


class Route:
    """route_xy: (R, 2) [m] the expert's path (map frame), R >= 1."""

    def __init__(self, path_xy: np.ndarray) -> None:
        pts = [np.asarray(path_xy[0], dtype=np.float64)]
        for p in np.asarray(path_xy, dtype=np.float64)[1:]:
            if np.hypot(*(p - pts[-1])) >= POINT_SPACING_M:
                pts.append(p)
        if len(pts) == 1:  # an expert that never moved: a 0.1 m stub along nothing
            pts.append(pts[0] + np.array([POINT_SPACING_M, 0.0]))
        self.xy = np.stack(pts)
        self.line = Polyline.from_points(self.xy)

    @property
    def length_m(self) -> float:
        return float(self.line.length)

    def progress_m(self, xy: np.ndarray) -> np.ndarray:
        """(K,) arc length [m] of the projections of (K, 2) points on the route."""
        return self.line.project(np.atleast_2d(xy))[0]

    def command(
        self,
        global_from_lidar: np.ndarray,
        speed_mps: float,
        horizon_s: float,
        threshold_m: float,
    ) -> Command:
        """The command at a LiDAR pose (4, 4), from the route ahead (module docstring)."""
        origin = global_from_lidar[:2, 3]
        s = float(self.progress_m(origin[None])[0])
        ahead = min(s + max(speed_mps * horizon_s, MIN_LOOKAHEAD_M), self.length_m)
        point = np.asarray(self.line.interpolate(ahead), dtype=np.float64).reshape(2)
        local = transform_points(
            np.asarray(invert_rigid(global_from_lidar)), np.array([[*point, 0.0]])
        )[:, :2]
        return command_from_future(Trajectory(local, np.ones(1, dtype=bool)), threshold_m)
