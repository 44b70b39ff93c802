"""Sigmoid focal loss (Lin et al. 2017), as mmdet's `FocalLoss(use_sigmoid=True)` that VAD uses
for detection, map and motion-mode classification, and its matching cost (`FocalLossCost`).

Targets are class indices; the index K (one past the last class) means "no object" (all K
sigmoid outputs are negatives), as in mmdet where unmatched queries get the background label.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["focal_cost", "sigmoid_focal_loss"]


def sigmoid_focal_loss(
    logits: torch.Tensor, targets: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0
) -> torch.Tensor:
    """Per-element focal loss summed over classes.

    logits: (..., K) raw scores; targets: (...) int64 in 0..K (K = background). Returns (...)
    the sum over the K binary terms of -alpha_t (1 - p_t)^gamma log p_t.
    """
    k = logits.shape[-1]
    if targets.shape != logits.shape[:-1]:
        raise ValueError(
            f"targets: expected shape {tuple(logits.shape[:-1])}, got {tuple(targets.shape)}"
        )
    onehot = F.one_hot(targets.long().clamp(0, k), k + 1)[..., :k].to(logits.dtype)
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, onehot, reduction="none")
    p_t = p * onehot + (1 - p) * (1 - onehot)
    alpha_t = alpha * onehot + (1 - alpha) * (1 - onehot)
    return (alpha_t * (1 - p_t).pow(gamma) * ce).sum(-1)


def focal_cost(
    logits: torch.Tensor, labels: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0
) -> torch.Tensor:
    """mmdet's `FocalLossCost`: (N, G) cost of assigning prediction n to target g.

    logits: (N, K); labels: (G,) int64 in 0..K-1. cost = pos - neg with
    pos = alpha (1 - p)^gamma (-log p), neg = (1 - alpha) p^gamma (-log (1 - p)) at the
    target's class.
    """
    eps = 1e-12
    p = logits.sigmoid()
    neg = (1 - alpha) * p.pow(gamma) * (-(1 - p + eps).log())
    pos = alpha * (1 - p).pow(gamma) * (-(p + eps).log())
    return pos[:, labels] - neg[:, labels]
