"""Tensor helpers shared by the planning losses (guarded geometry, masked reductions, shapes).

Distances and angles use guarded norms / atan2 so that coincident points give finite gradients
(VAD's `torch.nan_to_num` fixes values only). `masked_mean` of an empty set gives 0 that is
still a function of the values (a multiple of zero), so backward and DDP see the same graph.
"""

from __future__ import annotations

import torch

__all__ = [
    "EPS_SQ",
    "FAR_M",
    "expect_shape",
    "masked_mean",
    "safe_atan2",
    "safe_norm",
    "step_mask",
]

FAR_M = 1e6  # [m] distance given to filtered-out agents and map points (VAD pads with 1e6)
EPS_SQ = 1e-12  # [m^2] squared lengths below this count as zero (guarded norm / atan2)


def safe_norm(v: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last axis with a finite gradient at 0."""
    return (v * v).sum(dim=-1).clamp_min(EPS_SQ).sqrt()


def safe_atan2(v: torch.Tensor) -> torch.Tensor:
    """Heading [rad] of (..., 2) vectors; 0 with a zero gradient for a zero vector."""
    zero = (v.detach() * v.detach()).sum(dim=-1) < EPS_SQ
    x = torch.where(zero, 1.0, v[..., 0])
    return torch.atan2(torch.where(zero, 0.0, v[..., 1]), x)


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """() sum of values where mask / number of True (0, still a function of values, if none)."""
    return torch.where(mask, values, 0.0).sum() / mask.sum().clamp_min(1).to(values.dtype)


def step_mask(ego_plan_xy: torch.Tensor, step_valid: torch.Tensor | None) -> torch.Tensor:
    """(B, T) bool supervised ego steps of a (B, T, 2) plan (all when step_valid is None).

    Raises ValueError unless step_valid is None or (B, T).
    """
    if step_valid is None:
        return torch.ones(ego_plan_xy.shape[:2], dtype=torch.bool, device=ego_plan_xy.device)
    expect_shape("step_valid", step_valid, tuple(ego_plan_xy.shape[:2]))
    return step_valid.to(device=ego_plan_xy.device, dtype=torch.bool)


def expect_shape(name: str, x: torch.Tensor, shape: tuple[int | None, ...]) -> None:
    """Raise ValueError unless x has the shape (None: any size); `name` labels the message."""
    sizes = tuple(x.shape)
    if len(sizes) != len(shape) or any(
        s not in (None, d) for s, d in zip(shape, sizes, strict=True)
    ):
        want = tuple("*" if s is None else s for s in shape)
        raise ValueError(f"{name}: expected shape {want}, got {sizes}")
