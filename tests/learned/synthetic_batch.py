"""`synthetic_batch`: a small all-padding `Batch` with chosen fields overridden (no dataroot)."""

from __future__ import annotations

import dataclasses
from typing import Any

import torch

from ppad_opt.data.batch import Batch

__all__ = ["synthetic_batch"]


def synthetic_batch(
    b: int = 1, a: int = 2, m: int = 2, n: int = 3, t: int = 6, p: int = 2, **fields: Any
) -> Batch:
    """A Batch of b samples with a agent slots, m map elements of n points, t future and p
    past steps, one previous queue frame and 6 cameras: every slot is padding (masks False,
    labels -1, zeros elsewhere; ego futures valid, identity transforms, no images) unless
    `fields` (Batch field name -> tensor) overrides it."""
    z = torch.zeros
    base: dict[str, Any] = {
        "sample_token": tuple(f"s{i}" for i in range(b)),
        "command": z(b, dtype=torch.int64),
        "fut_valid": torch.ones(b, dtype=torch.bool),
        "ego_fut_xy": z(b, t, 2),
        "ego_fut_valid": torch.ones(b, t, dtype=torch.bool),
        "ego_past_xy": z(b, p, 2),
        "ego_past_valid": torch.ones(b, p, dtype=torch.bool),
        "ego_status": z(b, 9),
        "can_bus": z(b, 18),
        "agent_center": z(b, a, 3),
        "agent_size_wlh": z(b, a, 3),
        "agent_yaw": z(b, a),
        "agent_velocity": z(b, a, 2),
        "agent_velocity_valid": z(b, a, dtype=torch.bool),
        "agent_label": torch.full((b, a), -1, dtype=torch.int64),
        "agent_valid": z(b, a, dtype=torch.bool),
        "agent_fut_xy": z(b, a, t, 2),
        "agent_fut_yaw": z(b, a, t),
        "agent_fut_valid": z(b, a, t, dtype=torch.bool),
        "map_points": z(b, m, n, 2),
        "map_label": torch.full((b, m), -1, dtype=torch.int64),
        "map_valid": z(b, m, dtype=torch.bool),
        "queue_to_current": torch.eye(4).expand(b, 2, 4, 4).clone(),
        "queue_valid": torch.ones(b, 2, dtype=torch.bool),
        "lidar2img": torch.eye(4).expand(b, 2, 6, 4, 4).clone(),
        "images": None,
    }
    unknown = set(fields) - {f.name for f in dataclasses.fields(Batch)}
    if unknown:
        raise ValueError(f"synthetic_batch: not Batch fields: {sorted(unknown)}")
    return Batch(**{**base, **fields})
