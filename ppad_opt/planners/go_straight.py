"""`go-straight`: drive straight ahead (+y of the planning frame) at the current speed."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ppad_opt.planners.base import RecordPlanner
from ppad_opt.plans.format import PlanFlags, PlanRecord
from ppad_opt.types import SampleRecord

__all__ = ["GoStraightPlanner"]


@dataclass(frozen=True)
class GoStraightPlanner(RecordPlanner):
    """Waypoint k (k = 1..T) = (0, s * k * dt_s), with s = |`record.ego_state.velocity_mps`|
    [m/s] the current speed; ignores heading changes, commands and everything else."""

    name: ClassVar[str] = "go-straight"
    flags: ClassVar[PlanFlags] = PlanFlags(
        ego_status_in_bev=False, ego_status_in_planner=True, command_source="none"
    )

    def plan(self, record: SampleRecord) -> PlanRecord:
        speed = float(np.hypot(*record.ego_state.velocity_mps))
        xy = np.zeros((self.steps, 2), dtype=np.float64)
        xy[:, 1] = speed * self.dt_s * np.arange(1, self.steps + 1)
        return PlanRecord(record.sample_token, record.command, xy)
