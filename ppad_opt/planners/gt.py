"""`gt`: the oracle planner, whose plan is the ground-truth future of the ego (LiDAR origin)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ppad_opt.planners.base import RecordPlanner
from ppad_opt.plans.format import PlanFlags, PlanRecord
from ppad_opt.types import SampleRecord

__all__ = ["GTPlanner", "gt_plan"]


def gt_plan(record: SampleRecord, steps: int) -> np.ndarray:
    """(steps, 2) [m] the GT future positions (planning frame); a step without GT (the scene
    ends) repeats the last valid point, (0, 0) (the current position) if there is none; steps
    beyond the stored future repeat the last one too."""
    future = record.ego_future
    xy = np.zeros((steps, 2), dtype=np.float64)
    last = np.zeros(2, dtype=np.float64)
    for k in range(steps):
        if k < future.num_steps and future.valid[k]:
            last = np.asarray(future.xy[k], dtype=np.float64)
        xy[k] = last
    return xy


@dataclass(frozen=True)
class GTPlanner(RecordPlanner):
    """Plans the recorded future: L2 = 0, and a collision only where the GT itself collides
    (the GT floor). It uses future information by construction; it is a yardstick only."""

    name: ClassVar[str] = "gt"
    flags: ClassVar[PlanFlags] = PlanFlags(
        ego_status_in_bev=False, ego_status_in_planner=False, command_source="none"
    )

    def plan(self, record: SampleRecord) -> PlanRecord:
        return PlanRecord(record.sample_token, record.command, gt_plan(record, self.steps))
