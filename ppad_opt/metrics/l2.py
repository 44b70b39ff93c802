"""Per-step L2 displacement between a plan and the GT ego future.

l2[k] = ||plan_k - gt_k||_2 [m], both absolute positions in the planning frame (LiDAR_TOP at
t0, x right, y forward); 0 where the GT step does not exist (UniAD's masked `compute_L2`).
How the steps become the 1 s / 2 s / 3 s numbers is the convention's business (aggregate.py).
"""

from __future__ import annotations

import numpy as np

__all__ = ["per_step_l2"]


def per_step_l2(plan_xy: np.ndarray, gt_xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(..., T) per-step L2 [m] of plan_xy vs gt_xy (..., T, 2), 0 where valid (..., T) is False."""
    d = np.asarray(plan_xy, dtype=np.float64) - np.asarray(gt_xy, dtype=np.float64)
    dist = np.sqrt((d * d).sum(-1))
    return np.where(valid, dist, 0.0)
