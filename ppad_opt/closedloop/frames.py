"""The live frames of a run: one `SampleRecord` per scene step the planner (or its temporal
queue) asks for, built once from the live log with the command read from the route, and the
camera images of those steps, rendered once."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ppad_opt.closedloop.context import LoopContext
from ppad_opt.closedloop.live_log import LiveLog
from ppad_opt.closedloop.route import Route
from ppad_opt.closedloop.scenario import Scenario
from ppad_opt.data.data_config import DataConfig
from ppad_opt.data.item import queue_frames
from ppad_opt.types import Command, SampleRecord

__all__ = ["LiveFrames"]


class LiveFrames:
    """Live records by scene step, built once each (the temporal queue reuses them)."""

    def __init__(self, ctx: LoopContext, log: LiveLog, scenario: Scenario, route: Route) -> None:
        self.ctx, self.log, self.scenario, self.route = ctx, log, scenario, route
        self.cache: dict[int, SampleRecord] = {}
        self.image_cache: dict[int, np.ndarray] = {}

    def token(self, step: int) -> str:
        return f"{self.scenario.name}#{step}" if step >= 0 else ""

    def record(self, step: int) -> SampleRecord:
        if step not in self.cache:
            ctx, stride = self.ctx, self.scenario.history.keyframe_every
            rec = ctx.builder.record(
                self.log.upto(step),
                step,
                Command.STRAIGHT,
                self.token(step),
                self.token(step - stride),
            )
            speed = float(self.log.ego["speed_mps"][step])
            command = self.route.command(
                rec.ego_to_global @ rec.lidar_to_ego,
                speed,
                ctx.command_horizon_s,
                ctx.command_threshold_m,
            )
            self.cache[step] = replace(rec, command=command)
        return self.cache[step]

    def step_of(self, token: str) -> int:
        return int(token.rsplit("#", 1)[1])

    def by_token(self, token: str) -> SampleRecord | None:
        step = self.step_of(token)
        return self.record(step) if step >= 0 else None

    def queue(self, step: int, length: int) -> tuple[list[SampleRecord], np.ndarray]:
        """The `length` previous keyframes (0.5 s apart) + the current frame, oldest first,
        with their validity: the Dataset's `queue_frames` over the live records."""
        return queue_frames(self.record(step), self.by_token, length)

    def images(self, frames: list[SampleRecord], data_cfg: DataConfig) -> np.ndarray:
        """(Q + 1, 6, 3, H, W) the frames' camera images, rendered live."""
        if self.ctx.cameras is None:
            raise ValueError("this planner reads camera images: the loop has no LiveCameras")
        out = []
        for frame in frames:
            step = self.step_of(frame.sample_token)
            if step not in self.image_cache:
                self.image_cache[step] = self.ctx.cameras.images(
                    self.log.upto(step), step, data_cfg
                )
            out.append(self.image_cache[step])
        return np.stack(out)
