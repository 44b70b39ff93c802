"""The closed-loop run's log as it grows: the scene's history up to the start, then each step
the loop has simulated, readable as a `SceneLog` that ends at the current step (the live
record builder reads only the past and present from it).
"""

from __future__ import annotations

import numpy as np

from ppad_opt.world.scene_log import AgentLog, EgoLog, SceneLog

__all__ = ["LiveLog"]


class LiveLog:
    """history: the scene's log, steps 0..start; extra_steps: steps the loop will add."""

    def __init__(self, history: SceneLog, extra_steps: int) -> None:
        self.history = history
        self.start = history.num_steps - 1
        n = history.num_steps + extra_steps
        e, a = history.ego, history.agents
        self.ego = {
            f: np.concatenate([getattr(e, f), np.zeros((extra_steps, *getattr(e, f).shape[1:]))])
            for f in ("xy", "yaw", "speed_mps", "accel_mps2", "yaw_rate_rps", "steer_rad")
        }

        def grow(x: np.ndarray, fill: float | int | bool = 0) -> np.ndarray:
            out = np.full((x.shape[0], n, *x.shape[2:]), fill, dtype=x.dtype)
            out[:, : x.shape[1]] = x
            return out

        self.agent_xy = grow(a.xy)
        self.agent_yaw = grow(a.yaw)
        self.agent_speed = grow(a.speed_mps)
        self.agent_present = grow(a.present, True)
        self.agent_attr = grow(a.attribute, -1)
        self.num_steps = n

    def set_ego(
        self,
        step: int,
        rear_xy: np.ndarray,
        yaw: float,
        speed: float,
        accel: float,
        yaw_rate: float,
        steer_wheel_rad: float,
    ) -> None:
        """The ego at scene step `step` (rear axle, map frame; steering-wheel angle)."""
        e = self.ego
        e["xy"][step] = rear_xy
        e["yaw"][step], e["speed_mps"][step], e["accel_mps2"][step] = yaw, speed, accel
        e["yaw_rate_rps"][step], e["steer_rad"][step] = yaw_rate, steer_wheel_rad

    def set_agents(
        self, step: int, xy: np.ndarray, yaw: np.ndarray, speed: np.ndarray, attribute: np.ndarray
    ) -> None:
        """The agents at scene step `step`: (A, 2), (A,), (A,), (A,) int8."""
        self.agent_xy[:, step], self.agent_yaw[:, step] = xy, yaw
        self.agent_speed[:, step], self.agent_attr[:, step] = speed, attribute

    def upto(self, step: int) -> SceneLog:
        """The log of steps 0..step (views, no copies)."""
        n = step + 1
        h = self.history
        ego = EgoLog(
            *(
                self.ego[f][:n]
                for f in ("xy", "yaw", "speed_mps", "accel_mps2", "yaw_rate_rps", "steer_rad")
            )
        )
        agents = AgentLog(
            category=h.agents.category,
            size_wlh_m=h.agents.size_wlh_m,
            xy=self.agent_xy[:, :n],
            z_m=h.agents.z_m,
            yaw=self.agent_yaw[:, :n],
            speed_mps=self.agent_speed[:, :n],
            present=self.agent_present[:, :n],
            attribute=self.agent_attr[:, :n],
        )
        return SceneLog(
            h.name, h.description, h.location, h.t0_us, h.dt_s, h.keyframe_every, ego, agents
        )
