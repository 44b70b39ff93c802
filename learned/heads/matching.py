"""One-to-one Hungarian matching of set predictions to targets (DETR / mmdet
`HungarianAssigner`), and the per-sample `Match` of a batch.

VAD's detection and map heads (like DETR, Deformable DETR, BEVFormer and MapTR) assign every
ground-truth element to exactly one query per decoder layer by minimising a summed pairwise
cost; unassigned queries are "no object". The assignment is solved with
`scipy.optimize.linear_sum_assignment` (as mmdet does) on a detached float64 host copy of the
cost, so the matching never carries gradients; the indices come back on the cost's device.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

__all__ = ["NON_FINITE_COST", "Match", "hungarian_match", "match_batch"]

NON_FINITE_COST = 1e12
"""Stand-in for NaN / +-inf cost entries: such a pair is taken only when nothing else can be."""


def hungarian_match(cost: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Minimum-cost one-to-one assignment of predictions (rows) to targets (columns).

    cost: (N, G), any float dtype and device; N >= G is the expected case (every target gets
    a prediction), N < G also works and leaves G - N targets unassigned. Non-finite entries
    (NaN, +-inf) are replaced by `NON_FINITE_COST`, so a diverged prediction cannot crash the
    step. Returns (pred_idx (K,), gt_idx (K,)) int64 on cost.device, K = min(N, G), sorted by
    pred_idx; G = 0 (or N = 0) gives two empty tensors.
    """
    if cost.ndim != 2:
        raise ValueError(f"cost must have shape (N, G), got {tuple(cost.shape)}")
    n, g = cost.shape
    if n == 0 or g == 0:
        empty = torch.zeros(0, dtype=torch.int64, device=cost.device)
        return empty, empty.clone()
    c = cost.detach().to(device="cpu", dtype=torch.float64).numpy()
    c = np.where(np.isfinite(c), c, NON_FINITE_COST)
    rows, cols = linear_sum_assignment(c)
    return (
        torch.as_tensor(rows, dtype=torch.int64, device=cost.device),
        torch.as_tensor(cols, dtype=torch.int64, device=cost.device),
    )


@dataclass(frozen=True)
class Match:
    """The matching of one decoder layer over a batch: for sample b, prediction
    pred_idx[b][k] (a query index) is assigned to target gt_idx[b][k] (an index into that
    sample's target list, e.g. `DetectionTargets.boxes[b]`, not a padded Batch slot).

    pred_idx / gt_idx: B int64 tensors of shape (K_b,), on the predictions' device.
    """

    pred_idx: tuple[torch.Tensor, ...]
    gt_idx: tuple[torch.Tensor, ...]

    def __post_init__(self) -> None:
        if len(self.pred_idx) != len(self.gt_idx):
            raise ValueError(
                f"Match: {len(self.pred_idx)} pred_idx tensors but {len(self.gt_idx)} gt_idx"
            )
        for b, (p, g) in enumerate(zip(self.pred_idx, self.gt_idx, strict=True)):
            if p.ndim != 1 or p.shape != g.shape:
                raise ValueError(
                    f"Match: sample {b} has pred_idx {tuple(p.shape)} and gt_idx "
                    f"{tuple(g.shape)}, expected two (K,) tensors"
                )

    @property
    def batch_size(self) -> int:
        return len(self.pred_idx)

    @property
    def num_matched(self) -> int:
        """K = sum of K_b over the batch."""
        return sum(int(p.numel()) for p in self.pred_idx)

    def batch_index(self) -> torch.Tensor:
        """(K,) int64: the sample of every matched pair, in the order of `gather_pred`."""
        parts = [torch.full_like(p, b) for b, p in enumerate(self.pred_idx)]
        return torch.cat(parts) if parts else torch.zeros(0, dtype=torch.int64)

    def gather_pred(self, x: torch.Tensor) -> torch.Tensor:
        """(K, ...) the matched predictions of x (B, N, ...), sample by sample."""
        if x.shape[0] != self.batch_size:
            raise ValueError(f"gather_pred: x has batch {x.shape[0]}, Match has {self.batch_size}")
        if self.batch_size == 0:
            return x.new_zeros((0, *x.shape[2:]))
        rows = self.batch_index().to(x.device)
        idx = torch.cat([p.to(x.device) for p in self.pred_idx])
        return x[rows, idx]

    def gather_gt(self, targets: Sequence[torch.Tensor]) -> torch.Tensor:
        """(K, ...) the matched targets from B per-sample tensors (G_b, ...), in the order of
        `gather_pred` (same trailing shape, dtype and device required)."""
        if len(targets) != self.batch_size:
            raise ValueError(f"gather_gt: {len(targets)} targets, Match has {self.batch_size}")
        if self.batch_size == 0:
            raise ValueError("gather_gt: an empty batch has no target shape")
        parts = [t[g.to(t.device)] for t, g in zip(targets, self.gt_idx, strict=True)]
        return torch.cat(parts)


def match_batch(costs: Sequence[torch.Tensor]) -> Match:
    """`Match` of B per-sample cost matrices (N, G_b), each solved by `hungarian_match`."""
    pairs = [hungarian_match(c) for c in costs]
    return Match(tuple(p for p, _ in pairs), tuple(g for _, g in pairs))
