"""Motion-forecast metrics: minADE, minFDE and miss rate over matched agents.

For agent n with M predicted modes pred[n, m] (T, 2) and GT gt[n] (T, 2) valid at `valid[n]`
(planning frame [m]; matching predictions to GT agents is the caller's business, e.g. VAD's
EPA-style centre matching):

- ADE_m = mean over the valid steps of ||pred[n, m, t] - gt[n, t]||;
- FDE_m = the displacement at the last valid step;
- minADE = min_m ADE_m, minFDE = min_m FDE_m (each minimised over modes on its own, as VAD's
  `compute_motion_metric_vad`); miss = minFDE > `miss_threshold_m` (2 m, Argoverse/VAD).

Agents without any valid step get NaN and are left out of the accumulator (`counted` False).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MotionAccumulator", "MotionMetrics", "min_ade_fde_mr"]


@dataclass(frozen=True)
class MotionMetrics:
    """Per-agent metrics: min_ade_m, min_fde_m (N,) [m] (NaN where not counted), miss (N,)
    bool, counted (N,) bool (the agent has a valid GT step), best_mode_fde (N,) int (-1 where
    not counted)."""

    min_ade_m: np.ndarray
    min_fde_m: np.ndarray
    miss: np.ndarray
    counted: np.ndarray
    best_mode_fde: np.ndarray


def min_ade_fde_mr(
    pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, miss_threshold_m: float = 2.0
) -> MotionMetrics:
    """minADE / minFDE / miss of pred (N, M, T, 2) against gt (N, T, 2) valid (N, T) [m]."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if pred.ndim != 4 or pred.shape[-1] != 2:
        raise ValueError(f"min_ade_fde_mr: pred must be (N, M, T, 2), got {pred.shape}")
    n, _, t, _ = pred.shape
    if gt.shape != (n, t, 2) or valid.shape != (n, t):
        raise ValueError(
            f"min_ade_fde_mr: gt {gt.shape} / valid {valid.shape} do not match pred {pred.shape}"
        )
    dist = np.linalg.norm(pred - gt[:, None], axis=-1)  # (N, M, T)
    count = valid.sum(-1)  # (N,)
    counted = count > 0
    ade = np.where(valid[:, None], dist, 0.0).sum(-1) / np.maximum(count, 1)[:, None]
    last = np.where(counted, t - 1 - np.argmax(valid[:, ::-1], axis=-1), 0)  # (N,)
    fde = np.take_along_axis(dist, np.broadcast_to(last[:, None, None], (*dist.shape[:2], 1)), -1)
    fde = fde[..., 0]  # (N, M)
    if pred.shape[1] == 0:
        raise ValueError("min_ade_fde_mr: pred has no modes (M = 0)")
    min_ade = np.where(counted, ade.min(-1), np.nan)
    min_fde = np.where(counted, fde.min(-1), np.nan)
    best = np.where(counted, fde.argmin(-1), -1)
    miss = counted & (np.nan_to_num(min_fde, nan=0.0) > miss_threshold_m)
    return MotionMetrics(min_ade, min_fde, miss, counted, best)


class MotionAccumulator:
    """Sums over agents (mergeable): agents, sum of minADE, sum of minFDE, misses."""

    def __init__(self) -> None:
        self.state = np.zeros(4, dtype=np.float64)  # agents, ade, fde, misses

    def add(self, m: MotionMetrics) -> None:
        c = m.counted
        self.state += (c.sum(), m.min_ade_m[c].sum(), m.min_fde_m[c].sum(), m.miss[c].sum())

    def merge(self, other: MotionAccumulator) -> None:
        self.state += other.state

    def result(self) -> dict[str, float]:
        """{"agents", "min_ade_m", "min_fde_m", "miss_rate"} (NaN without agents)."""
        n = self.state[0]
        div = n if n > 0 else np.nan
        return {
            "agents": float(n),
            "min_ade_m": float(self.state[1] / div),
            "min_fde_m": float(self.state[2] / div),
            "miss_rate": float(self.state[3] / div),
        }
