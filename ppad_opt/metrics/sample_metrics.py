"""Per-sample planning metrics: `evaluate_sample(record, plan_xy, cfg) -> SampleMetrics`.

For one sample and one plan of T = `cfg.num_steps` waypoints (planning frame, absolute, at
0.5 s, 1.0 s, ...), per step k = 1..T:

- `l2_m[k]` = ||plan_k - gt_k|| [m] (`l2.py`), 0 where the GT step does not exist;
- `collision[det][k]` = the plan's ego footprint hits an agent, for each detector in
  `DETECTORS` (`collision.py`), and `gt_collision[det][k]` = the GT trajectory's footprint
  hits (evaluated only where the GT step exists; False elsewhere);
- `curb[k]` / `gt_curb[k]` = the footprint crosses a road-boundary polyline (`curb.py`).

Nothing is masked here: `collision` is the raw per-step test. GT masking (a plan collision
counts only where the GT does not collide) and validity masking happen in `aggregate.py`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ppad_opt.metrics.collision import detect_collisions, detector_boxes, ego_footprints
from ppad_opt.metrics.curb import boundary_segments, curb_crossings
from ppad_opt.metrics.l2 import per_step_l2
from ppad_opt.metrics.metrics_config import DETECTORS, MetricsConfig
from ppad_opt.types import SampleRecord

__all__ = [
    "PlanError",
    "SampleMetrics",
    "check_plan",
    "evaluate_plans",
    "evaluate_sample",
    "sample_row",
]


class PlanError(ValueError):
    """A plan that cannot be evaluated (wrong shape, NaN/inf); the message names the sample."""


@dataclass(frozen=True)
class SampleMetrics:
    """Per-step metrics of one plan on one sample (T steps at `cfg.step_dt_s`).

    valid: (T,) bool, the GT future step exists; l2_m: (T,) [m], 0 where not valid;
    collision / gt_collision: detector -> (T,) bool (plan / GT footprint hits, unmasked);
    curb / gt_curb: (T,) bool. speed_mps: |ego velocity| at t0 [m/s]; command: `Command` int.
    """

    sample_token: str
    command: int
    speed_mps: float
    fut_valid: bool
    valid: np.ndarray
    l2_m: np.ndarray
    collision: dict[str, np.ndarray]
    gt_collision: dict[str, np.ndarray]
    curb: np.ndarray
    gt_curb: np.ndarray

    def __post_init__(self) -> None:
        t = self.valid.shape[0]
        arrays = {"valid": self.valid, "l2_m": self.l2_m, "curb": self.curb}
        arrays["gt_curb"] = self.gt_curb
        for det in DETECTORS:
            if det not in self.collision or det not in self.gt_collision:
                raise ValueError(f"SampleMetrics {self.sample_token}: detector {det} missing")
            arrays[f"collision[{det}]"] = self.collision[det]
            arrays[f"gt_collision[{det}]"] = self.gt_collision[det]
        if self.fut_valid and not self.valid.all():
            raise ValueError(f"SampleMetrics {self.sample_token}: fut_valid with missing steps")
        for name, arr in arrays.items():
            if arr.shape != (t,):
                raise ValueError(
                    f"SampleMetrics {self.sample_token}: {name} has shape {arr.shape}, "
                    f"expected ({t},)"
                )

    @property
    def num_steps(self) -> int:
        return int(self.valid.shape[0])


def check_plan(record: SampleRecord, plan_xy: np.ndarray, cfg: MetricsConfig) -> np.ndarray:
    """`plan_xy` as a (T, 2) float64 array, or PlanError naming the sample and the problem."""
    token = record.sample_token
    try:
        plan = np.asarray(plan_xy, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PlanError(f"sample {token}: plan_xy is not numeric: {exc}") from None
    want = (cfg.num_steps, 2)
    if plan.shape != want:
        raise PlanError(f"sample {token}: plan_xy has shape {plan.shape}, expected {want}")
    if not np.isfinite(plan).all():
        bad = sorted({int(i) + 1 for i in np.argwhere(~np.isfinite(plan))[:, 0]})
        raise PlanError(f"sample {token}: plan_xy is not finite at step(s) {bad}")
    if record.ego_future.num_steps < cfg.num_steps:
        raise PlanError(
            f"sample {token}: ego_future has {record.ego_future.num_steps} steps, "
            f"the metrics need {cfg.num_steps}"
        )
    return plan


def evaluate_sample(record: SampleRecord, plan_xy: np.ndarray, cfg: MetricsConfig) -> SampleMetrics:
    """All per-step planning metrics of `plan_xy` (T, 2) [m, planning frame] on `record`.

    Raises PlanError (a ValueError) if the plan has the wrong shape or non-finite values.
    """
    return evaluate_plans(record, [plan_xy], cfg)[0]


def evaluate_plans(
    record: SampleRecord, plans_xy: Sequence[np.ndarray], cfg: MetricsConfig
) -> list[SampleMetrics]:
    """`evaluate_sample` for several plans of one record (e.g. raw and refined) at once: the
    record's boxes, boundaries and GT results are computed once. plans_xy: P arrays (T, 2)."""
    plans = [check_plan(record, p, cfg) for p in plans_xy]
    t = cfg.num_steps
    gt = np.asarray(record.ego_future.xy[:t], dtype=np.float64)
    valid = np.asarray(record.ego_future.valid[:t], dtype=bool)
    gt_filled = np.where(valid[:, None], gt, 0.0)  # invalid GT steps are masked below
    trajs = np.stack([gt_filled, *plans])  # (1 + P, T, 2): GT first
    footprints = ego_footprints(trajs, cfg)
    hits = detect_collisions(detector_boxes(record, cfg), trajs, footprints, cfg)
    curb = curb_crossings(boundary_segments(record), footprints)
    common = {
        "sample_token": record.sample_token,
        "command": int(record.command),
        "speed_mps": float(np.hypot(*record.ego_state.velocity_mps)),
        "fut_valid": bool(record.fut_valid),
        "valid": valid,
        "gt_collision": {d: hits[d][0] & valid for d in DETECTORS},
        "gt_curb": curb[0] & valid,
    }
    return [
        SampleMetrics(
            l2_m=per_step_l2(plan, gt, valid),
            collision={d: hits[d][i] for d in DETECTORS},
            curb=curb[i],
            **common,
        )
        for i, plan in enumerate(plans, start=1)
    ]


def sample_row(m: SampleMetrics) -> dict[str, Any]:
    """A flat per-sample CSV row: token, command, speed, fut_valid, then per step k (1-based)
    `valid_k`, `l2_k`, `col_<det>_k`, `gt_col_<det>_k`, `curb_k`, `gt_curb_k` (0/1 ints)."""
    row: dict[str, Any] = {
        "sample_token": m.sample_token,
        "command": m.command,
        "speed_mps": m.speed_mps,
        "fut_valid": int(m.fut_valid),
    }
    for k in range(m.num_steps):
        s = k + 1
        row[f"valid_{s}"] = int(m.valid[k])
        row[f"l2_{s}"] = float(m.l2_m[k])
        for det in DETECTORS:
            row[f"col_{det}_{s}"] = int(m.collision[det][k])
            row[f"gt_col_{det}_{s}"] = int(m.gt_collision[det][k])
        row[f"curb_{s}"] = int(m.curb[k])
        row[f"gt_curb_{s}"] = int(m.gt_curb[k])
    return row
