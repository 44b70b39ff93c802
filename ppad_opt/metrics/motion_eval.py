"""Motion forecasting of *detected* agents, as VAD evaluates it (minADE, minFDE, MR, EPA).

VAD (`VAD.py`: `assign_pred_to_gt_vip3d`, `compute_motion_metric_vip3d`; the dataset's
`evaluate` sums the counters), per sample, planning frame [m]:

1. Predictions: detection score > `score_threshold` (0.6, VAD `simple_test_pts`; all of them
   when the producer writes no score). GT: the 10 classes with >= `min_lidar_pts` LiDAR points
   inside the perception range |x| <= 15 m, |y| <= 30 m at t0 (VAD's test pipeline). Ours:
   predictions outside the range are dropped as well, so GT-as-prediction has no false
   positives.
2. Matching at t0: Hungarian assignment (`scipy.optimize.linear_sum_assignment`) on the xy
   centre distance between predictions and GT of the *dynamic* classes (car, truck, bus,
   trailer, motorcycle, bicycle, pedestrian; the class of the pair need not agree), pairs
   farther than `match_distance_m` (2 m) forbidden.
3. Counted per group of the GT class: `vehicle` = car, truck, bus, trailer (VAD's "car");
   `pedestrian`. Construction vehicles, cycles, barriers and cones are not scored.
   - minADE: matched GT with >= 1 valid future step; per mode the mean displacement over the
     valid steps, minimised over modes (`motion.min_ade_fde_mr`);
   - minFDE and MR: matched GT whose whole future (T steps) is valid; FDE at the last step,
     minimised over modes; a miss is minFDE > `miss_threshold_m` (2 m);
   - EPA = (hits - 0.5 false positives) / GT with a full future; hit = matched, full future,
     not a miss; false positive = an unmatched prediction of the group (by predicted class).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ppad_opt.metrics.motion import MotionAccumulator, min_ade_fde_mr
from ppad_opt.plans.parts import AgentForecasts
from ppad_opt.types import AgentBoxes, AgentFutures, DetectionClass

__all__ = [
    "MOTION_GROUPS",
    "MotionEvalAccumulator",
    "MotionEvalConfig",
    "MotionGroupResult",
    "match_agents",
]

D = DetectionClass
MOTION_GROUPS: dict[str, tuple[DetectionClass, ...]] = {
    "vehicle": (D.CAR, D.TRUCK, D.BUS, D.TRAILER),
    "pedestrian": (D.PEDESTRIAN,),
}
DYNAMIC_CLASSES: tuple[DetectionClass, ...] = (
    D.CAR, D.TRUCK, D.BUS, D.TRAILER, D.MOTORCYCLE, D.BICYCLE, D.PEDESTRIAN,
)  # fmt: skip
_FORBIDDEN = 1e6  # [m] VAD's cost of a pair that may not match


@dataclass(frozen=True)
class MotionEvalConfig:
    """VAD's motion-metric constants (module docstring); distances in metres."""

    match_distance_m: float = 2.0
    score_threshold: float = 0.6
    range_m: tuple[float, float] = (15.0, 30.0)  # |x|, |y| at t0, inclusive
    min_lidar_pts: int = 1
    miss_threshold_m: float = 2.0
    epa_fp_weight: float = 0.5


def match_agents(
    pred_xy: np.ndarray,
    pred_label: np.ndarray,
    gt_xy: np.ndarray,
    gt_label: np.ndarray,
    max_distance_m: float = 2.0,
) -> np.ndarray:
    """(N,) index of the prediction matched to each GT agent, -1 for none.

    pred_xy (A, 2) / gt_xy (N, 2): t0 centres [m]; labels `DetectionClass`. Hungarian on the
    centre distance between dynamic-class agents, pairs beyond max_distance_m forbidden.
    """
    n, a = len(gt_xy), len(pred_xy)
    matched = np.full(n, -1, dtype=np.int64)
    if n == 0 or a == 0:
        return matched
    dist = np.linalg.norm(np.asarray(pred_xy)[:, None] - np.asarray(gt_xy)[None], axis=-1)
    dynamic = [int(c) for c in DYNAMIC_CLASSES]
    dist[~np.isin(pred_label, dynamic)] = _FORBIDDEN
    dist[:, ~np.isin(gt_label, dynamic)] = _FORBIDDEN
    dist[dist > max_distance_m] = _FORBIDDEN
    rows, cols = linear_sum_assignment(dist)
    ok = dist[rows, cols] <= max_distance_m
    matched[cols[ok]] = rows[ok]
    return matched


@dataclass(frozen=True)
class MotionGroupResult:
    """One group: min_ade_m / min_fde_m [m], miss_rate, epa (NaN without agents to count);
    ade_agents / fde_agents: matched GT counted; gt_full: GT with a full future; hits;
    false_positives."""

    min_ade_m: float
    min_fde_m: float
    miss_rate: float
    epa: float
    ade_agents: int
    fde_agents: int
    gt_full: int
    hits: int
    false_positives: int

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-ready (NaN -> None)."""
        out: dict[str, float | int | None] = {}
        for k, v in self.__dict__.items():
            out[k] = None if isinstance(v, float) and math.isnan(v) else v
        return out


class _Group:
    def __init__(self) -> None:
        self.ade, self.fde = MotionAccumulator(), MotionAccumulator()
        self.counts = np.zeros(3, dtype=np.int64)  # gt_full, hits, false positives


class MotionEvalAccumulator:
    """Sums VAD's motion counters over samples, per group (mergeable)."""

    def __init__(self, cfg: MotionEvalConfig | None = None) -> None:
        self.cfg = cfg or MotionEvalConfig()
        self.groups = {name: _Group() for name in MOTION_GROUPS}

    def _in_range(self, xy: np.ndarray) -> np.ndarray:
        rx, ry = self.cfg.range_m
        return (np.abs(xy[:, 0]) <= rx) & (np.abs(xy[:, 1]) <= ry)

    def add(self, pred: AgentForecasts, gt: AgentBoxes, futures: AgentFutures) -> None:
        """One sample: forecasts (A agents, modes (A, M, T, 2)) against the GT boxes and their
        futures (N, T, 2), planning frame. ValueError if the forecast T differs from the GT's."""
        cfg = self.cfg
        modes = np.asarray(pred.modes_xy, dtype=np.float64)
        p_xy = np.asarray(pred.center_m, dtype=np.float64).reshape(-1, 3)[:, :2]
        p_label = np.asarray(pred.label).reshape(-1)
        keep = self._in_range(p_xy)
        if pred.detection_score is not None:
            keep &= np.asarray(pred.detection_score, dtype=np.float64) > cfg.score_threshold
        p_idx = np.flatnonzero(keep)
        g_xy = gt.center_m[:, :2]
        g_keep = (gt.label >= 0) & (gt.num_lidar_pts >= cfg.min_lidar_pts) & self._in_range(g_xy)
        g_idx = np.flatnonzero(g_keep)
        t = futures.xy.shape[1]
        if p_idx.size and g_idx.size and modes.shape[2] != t:
            raise ValueError(f"forecasts have {modes.shape[2]} steps, the GT futures {t}")
        m = match_agents(p_xy[p_idx], p_label[p_idx], g_xy[g_idx], gt.label[g_idx],
                         cfg.match_distance_m)  # fmt: skip
        matched_preds = set(p_idx[m[m >= 0]].tolist())
        for name, classes in MOTION_GROUPS.items():
            group, ids = self.groups[name], [int(c) for c in classes]
            fp = [i for i in p_idx.tolist() if p_label[i] in ids and i not in matched_preds]
            mine = np.isin(gt.label[g_idx], ids)
            full = futures.valid[g_idx].all(axis=1) & mine
            group.counts[0] += int(full.sum())
            group.counts[2] += len(fp)
            sel = mine & (m >= 0)
            if not sel.any():
                continue
            rows, preds = g_idx[sel], p_idx[m[sel]]
            metrics = min_ade_fde_mr(modes[preds], futures.xy[rows], futures.valid[rows],
                                     cfg.miss_threshold_m)  # fmt: skip
            group.ade.add(metrics)
            whole = futures.valid[rows].all(axis=1)
            if whole.any():
                f = min_ade_fde_mr(modes[preds[whole]], futures.xy[rows[whole]],
                                   futures.valid[rows[whole]], cfg.miss_threshold_m)  # fmt: skip
                group.fde.add(f)
                group.counts[1] += int((~f.miss).sum())

    def merge(self, other: MotionEvalAccumulator) -> None:
        """Add another accumulator's counters (same config)."""
        for name, group in self.groups.items():
            group.ade.merge(other.groups[name].ade)
            group.fde.merge(other.groups[name].fde)
            group.counts += other.groups[name].counts

    def result(self) -> dict[str, MotionGroupResult]:
        """Group name -> MotionGroupResult."""
        out = {}
        for name, g in self.groups.items():
            ade, fde = g.ade.result(), g.fde.result()
            gt_full, hits, fps = (int(x) for x in g.counts)
            epa = (hits - self.cfg.epa_fp_weight * fps) / gt_full if gt_full else math.nan
            out[name] = MotionGroupResult(
                min_ade_m=ade["min_ade_m"], min_fde_m=fde["min_fde_m"],
                miss_rate=fde["miss_rate"], epa=epa, ade_agents=int(ade["agents"]),
                fde_agents=int(fde["agents"]), gt_full=gt_full, hits=hits, false_positives=fps,
            )  # fmt: skip
        return out
