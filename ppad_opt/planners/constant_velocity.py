"""`constant-velocity`: keep the ego's current velocity vector for the whole horizon."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ppad_opt.planners.base import RecordPlanner
from ppad_opt.plans.format import PlanFlags, PlanRecord
from ppad_opt.types import SampleRecord

__all__ = ["ConstantVelocityPlanner"]


@dataclass(frozen=True)
class ConstantVelocityPlanner(RecordPlanner):
    """Waypoint k (k = 1..T) = v0 * k * dt_s, with v0 = `record.ego_state.velocity_mps` (2,)
    [m/s], the planning-frame velocity measured at t0 (CAN bus or past poses, never the
    future). It reads nothing else of the record."""

    name: ClassVar[str] = "constant-velocity"
    flags: ClassVar[PlanFlags] = PlanFlags(
        ego_status_in_bev=False, ego_status_in_planner=True, command_source="none"
    )

    def plan(self, record: SampleRecord) -> PlanRecord:
        v0 = np.asarray(record.ego_state.velocity_mps, dtype=np.float64)
        t = self.dt_s * np.arange(1, self.steps + 1, dtype=np.float64)
        return PlanRecord(record.sample_token, record.command, t[:, None] * v0[None, :])
