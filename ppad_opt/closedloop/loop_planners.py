"""The planners the closed loop drives with, behind the interface `ppad plan` uses.

Each takes the live frames (`SampleRecord`s built from the running world, the current one last,
preceded by the temporal queue) and returns a `PlanRecord` (6 waypoints at 0.5 s in the
planning frame). The baselines are the very `RecordPlanner`s of `ppad plan`; networks run
through `ppad_opt.planners.checkpoint.CheckpointPlanner.plan_frames`, which turns the frames
into the model's input with the Dataset's own function.

| name | what it plans | sees |
|---|---|---|
| `expert` | the recorded expert's future positions (the reference run) | the future (privileged) |
| `constant-velocity` | the current velocity held for 3 s | ego status |
| `go-straight` | straight ahead at the current speed | ego speed |
| `pdm-closed` | PDM-Closed's best IDM proposal along the route | GT agents (privileged) |
| checkpoint (`ego-mlp`, PPAD) | the network's plan for the route's command | its inputs |
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ppad_opt.data.data_config import DataConfig
from ppad_opt.planners.constant_velocity import ConstantVelocityPlanner
from ppad_opt.planners.go_straight import GoStraightPlanner
from ppad_opt.planners.gt import GTPlanner
from ppad_opt.planners.pdm_closed import PdmClosedPlanner
from ppad_opt.plans.format import PlanRecord
from ppad_opt.types import SampleRecord

__all__ = ["LOOP_BASELINES", "LoopPlanner", "RouteLoopPlanner", "make_loop_planner"]


class LoopPlanner(Protocol):
    """name: in tables; privileged: it reads the expert's future (the runner fills
    `ego_future` from the reference run for it, and only for it); queue_length: previous
    keyframes it wants (Q); data_config: the batch layout of a network (None: it reads
    records only, no images); plan(frames, queue_valid, images): frames (Q + 1,) oldest first,
    queue_valid (Q + 1,) bool, images (Q + 1, 6, 3, H, W) when `data_config.uses_images`."""

    @property
    def name(self) -> str: ...

    @property
    def queue_length(self) -> int: ...

    @property
    def privileged(self) -> bool: ...

    @property
    def data_config(self) -> DataConfig | None: ...

    def plan(
        self, frames: Sequence[SampleRecord], queue_valid: np.ndarray, images: np.ndarray | None
    ) -> PlanRecord: ...


@dataclass(frozen=True)
class RecordLoopPlanner:
    """A `RecordPlanner` of `ppad plan`, planning on the current frame only."""

    inner: Any
    name: str
    privileged: bool = False
    queue_length: int = 0
    data_config: DataConfig | None = None

    def plan(
        self, frames: Sequence[SampleRecord], queue_valid: np.ndarray, images: np.ndarray | None
    ) -> PlanRecord:
        return self.inner.plan(frames[-1])


@dataclass(frozen=True)
class RouteLoopPlanner:
    """A `RecordPlanner` with `plan_route(record, route_xy)` (`pdm-closed`), planning on the
    current frame along the route the runner passes: route_xy (R, 2) [m], the scenario route
    ahead of the ego in that frame's planning frame. It never gets the expert's future
    (`privileged` False); `pdm-closed` is privileged only in reading the GT agents."""

    inner: Any
    name: str
    privileged: bool = False
    queue_length: int = 0
    data_config: DataConfig | None = None
    uses_route: bool = True

    def plan(
        self,
        frames: Sequence[SampleRecord],
        queue_valid: np.ndarray,
        images: np.ndarray | None,
        route_xy: np.ndarray | None = None,
    ) -> PlanRecord:
        if route_xy is None:
            raise ValueError(f"{self.name} plans along a route: route_xy is required")
        return self.inner.plan_route(frames[-1], route_xy)


@dataclass(frozen=True)
class CheckpointLoopPlanner:
    """A trained network (`ppad_opt.planners.checkpoint.CheckpointPlanner`)."""

    inner: Any
    privileged: bool = False

    @property
    def name(self) -> str:
        return str(self.inner.name)

    @property
    def queue_length(self) -> int:
        return int(self.inner.data_config.queue_length)

    @property
    def data_config(self) -> DataConfig:
        return self.inner.data_config

    def plan(
        self, frames: Sequence[SampleRecord], queue_valid: np.ndarray, images: np.ndarray | None
    ) -> PlanRecord:
        return self.inner.plan_frames(frames, queue_valid, images)


LOOP_BASELINES: dict[str, Any] = {
    "expert": lambda: RecordLoopPlanner(GTPlanner(), "expert", privileged=True),
    "constant-velocity": lambda: RecordLoopPlanner(ConstantVelocityPlanner(), "constant-velocity"),
    "go-straight": lambda: RecordLoopPlanner(GoStraightPlanner(), "go-straight"),
    "pdm-closed": lambda: RouteLoopPlanner(PdmClosedPlanner(), "pdm-closed"),
}


def make_loop_planner(name: str | None = None, checkpoint: str | Path | None = None) -> LoopPlanner:
    """`--planner NAME` or `--checkpoint RUN` (exactly one): ValueError naming the flag."""
    if (name is None) == (checkpoint is None):
        raise ValueError("give exactly one of --planner NAME and --checkpoint RUN")
    if checkpoint is not None:
        if not Path(checkpoint).exists():
            raise FileNotFoundError(f"--checkpoint: {checkpoint} does not exist")
        from ppad_opt.planners.checkpoint import CheckpointPlanner

        return CheckpointLoopPlanner(CheckpointPlanner(checkpoint, batch_size=1))
    assert name is not None
    if name not in LOOP_BASELINES:
        known = ", ".join(sorted(LOOP_BASELINES))
        raise ValueError(
            f"--planner: unknown planner {name!r}; known: {known} (networks: --checkpoint RUN)"
        )
    return LOOP_BASELINES[name]()
