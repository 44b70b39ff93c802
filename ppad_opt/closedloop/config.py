"""`ClosedLoopConfig`, mirrored 1:1 by `configs/closedloop.yaml`."""

from __future__ import annotations

from dataclasses import dataclass, field

from ppad_opt.closedloop.bicycle import BicycleConfig
from ppad_opt.closedloop.lqr import TrackerConfig
from ppad_opt.closedloop.metrics.config import MetricsConfig

__all__ = ["ClosedLoopConfig"]


@dataclass(frozen=True)
class ClosedLoopConfig:
    """How scenarios are driven.

    start_keyframe: the keyframe each val scene starts at (2 s in: the two previous keyframes
    are the temporal queue and the ego's past); duration_s: simulated time per scenario [s];
    replan_every_s: time between planner calls [s] (nuPlan and NAVSIM replan at 10 Hz and
    2 Hz; 0.5 s is the keyframe rate the networks were trained at); command_horizon_s: the
    route look-ahead of the live command [s] (the converter's 3 s future);
    bicycle / tracker: the ego's dynamics and the LQR tracker (nuPlan's, with q_longitudinal 30
    instead of 10: nuPlan replans at 10 Hz, here every 0.5 s, and the tighter speed regulator
    cuts the expert's along-track lag on the demo val scenes from 1.36 m to 0.93 m at most);
    metrics: the scoring thresholds.
    """

    start_keyframe: int = 4
    duration_s: float = 15.0
    replan_every_s: float = 0.5
    command_horizon_s: float = 3.0
    bicycle: BicycleConfig = field(default_factory=BicycleConfig)
    tracker: TrackerConfig = field(default_factory=lambda: TrackerConfig(q_longitudinal=30.0))
    metrics: MetricsConfig = field(default_factory=MetricsConfig)

    def __post_init__(self) -> None:
        if self.start_keyframe < 0:
            raise ValueError(f"start_keyframe: expected >= 0, got {self.start_keyframe}")
        for name in ("duration_s", "replan_every_s", "command_horizon_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {getattr(self, name)}")
