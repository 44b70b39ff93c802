"""The torch batch of the planning pipeline and `collate` (the DataLoader's collate_fn).

All geometry is in each sample's planning frame (LiDAR_TOP of its keyframe: x right,
y forward, metres). B = batch size, Q = queue_length previous frames, C = cameras (6),
A = max_agents, M = max_map_vectors, T = future steps (6), P = past steps (2), N = map points
(20). Padded slots have mask False, label -1 and zeros elsewhere.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

__all__ = ["Batch", "collate"]


@dataclass(frozen=True)
class Batch:
    """One batch; every tensor has the batch as its first dimension.

    sample_token: B sample tokens.
    command: (B,) int64 `Command`; fut_valid: (B,) bool, all T future keyframes exist.
    ego_fut_xy: (B, T, 2) [m] absolute future LiDAR-origin positions; ego_fut_valid: (B, T).
    ego_past_xy: (B, P, 2) [m] oldest first; ego_past_valid: (B, P).
    ego_status: (B, 9) `EgoStatusIndex` order (velocity, accel, yaw rate, size, CAN speed,
    curvature); can_bus: (B, 18) see `ppad_opt.data.ego.can_bus_vector`.
    agent_center: (B, A, 3) [m]; agent_size_wlh: (B, A, 3) [m]; agent_yaw: (B, A) [rad];
    agent_velocity: (B, A, 2) [m/s], 0 where the devkit has none (agent_velocity_valid
    (B, A) False); agent_label: (B, A) int64 `DetectionClass`, -1 padding; agent_valid: (B, A).
    agent_fut_xy: (B, A, T, 2) [m] absolute, current frame; agent_fut_yaw: (B, A, T) [rad];
    agent_fut_valid: (B, A, T).
    map_points: (B, M, N, 2) [m]; map_label: (B, M) int64 `MapClass`, -1 padding;
    map_valid: (B, M).
    queue_to_current: (B, Q+1, 4, 4) maps each queue frame's LiDAR points into the current
    planning frame (oldest first, the current frame last = identity); queue_valid: (B, Q+1)
    False where the scene had no such previous frame (the oldest existing one is repeated).
    lidar2img: (B, Q+1, C, 4, 4) planning-frame point -> pixel (u*d, v*d, d, 1) of the resized
    image, per queue frame; images: (B, Q+1, C, 3, H, W) normalised RGB, or None when images
    are not loaded (oracle perception, load_images False).
    """

    sample_token: tuple[str, ...]
    command: torch.Tensor
    fut_valid: torch.Tensor
    ego_fut_xy: torch.Tensor
    ego_fut_valid: torch.Tensor
    ego_past_xy: torch.Tensor
    ego_past_valid: torch.Tensor
    ego_status: torch.Tensor
    can_bus: torch.Tensor
    agent_center: torch.Tensor
    agent_size_wlh: torch.Tensor
    agent_yaw: torch.Tensor
    agent_velocity: torch.Tensor
    agent_velocity_valid: torch.Tensor
    agent_label: torch.Tensor
    agent_valid: torch.Tensor
    agent_fut_xy: torch.Tensor
    agent_fut_yaw: torch.Tensor
    agent_fut_valid: torch.Tensor
    map_points: torch.Tensor
    map_label: torch.Tensor
    map_valid: torch.Tensor
    queue_to_current: torch.Tensor
    queue_valid: torch.Tensor
    lidar2img: torch.Tensor
    images: torch.Tensor | None

    def __post_init__(self) -> None:
        b = len(self.sample_token)
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor) and (value.ndim == 0 or value.shape[0] != b):
                raise ValueError(
                    f"Batch.{f.name}: expected batch size {b}, got {tuple(value.shape)}"
                )

    @property
    def batch_size(self) -> int:
        return len(self.sample_token)

    def _map(self, fn: Any) -> Batch:
        changes = {
            f.name: fn(getattr(self, f.name))
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), torch.Tensor)
        }
        return dataclasses.replace(self, **changes)

    def to(
        self,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
        non_blocking: bool = False,
    ) -> Batch:
        """Copy on `device`; `dtype` applies to floating tensors (masks and labels keep theirs)."""

        def move(t: torch.Tensor) -> torch.Tensor:
            want = dtype if dtype is not None and t.is_floating_point() else None
            return t.to(device=device, dtype=want, non_blocking=non_blocking)

        return self._map(move)

    def pin_memory(self) -> Batch:
        """Pinned-memory copy (called by DataLoader(pin_memory=True))."""
        return self._map(lambda t: t.pin_memory())


def collate(samples: Sequence[dict[str, Any]]) -> Batch:
    """Stack `PlanningDataset` items (already padded to fixed sizes) into a Batch."""
    if not samples:
        raise ValueError("collate needs at least one sample")
    names = [f.name for f in dataclasses.fields(Batch)]
    missing = set(names) - set(samples[0])
    if missing:
        raise ValueError(f"collate: samples lack {sorted(missing)}")
    out: dict[str, Any] = {"sample_token": tuple(s["sample_token"] for s in samples)}
    for name in names:
        if name == "sample_token":
            continue
        values = [s[name] for s in samples]
        if name == "images" and any(v is None for v in values):
            if not all(v is None for v in values):
                raise ValueError("collate: some samples have images and some do not")
            out[name] = None
            continue
        out[name] = torch.stack([torch.as_tensor(v) for v in values])
    return Batch(**out)
