"""Small synthetic `Batch`es for the detection / map head tests (no dataroot, no images)."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from ppad_opt.data.batch import Batch
from tests.learned.synthetic_batch import synthetic_batch

__all__ = ["make_batch"]


def make_batch(
    agents: Sequence[Sequence[dict]] = (),
    maps: Sequence[Sequence[tuple[torch.Tensor, int]]] = (),
    *,
    batch_size: int | None = None,
    max_agents: int = 4,
    max_map: int = 3,
    map_points: int = 5,
) -> Batch:
    """A Batch whose agent and map slots are filled from per-sample lists, the rest padding.

    agents[b]: dicts with keys center (3,), size (3,), yaw, label, optional velocity (2,)
    (absent: velocity unknown); maps[b]: (points (map_points, 2) [m], MapClass label).
    Every other field holds zeros of the documented shapes (T = 6, P = 2, one queue frame).
    """
    b = batch_size if batch_size is not None else max(len(agents), len(maps), 1)
    a, m, n, t = max_agents, max_map, map_points, 6
    z = torch.zeros
    center, size, yaw = z(b, a, 3), z(b, a, 3), z(b, a)
    velocity, vel_valid = z(b, a, 2), z(b, a, dtype=torch.bool)
    label, valid = torch.full((b, a), -1, dtype=torch.int64), z(b, a, dtype=torch.bool)
    for i, sample in enumerate(agents):
        for j, agent in enumerate(sample):
            center[i, j] = torch.as_tensor(agent["center"], dtype=torch.float32)
            size[i, j] = torch.as_tensor(agent["size"], dtype=torch.float32)
            yaw[i, j] = float(agent["yaw"])
            label[i, j] = int(agent["label"])
            valid[i, j] = True
            if "velocity" in agent:
                velocity[i, j] = torch.as_tensor(agent["velocity"], dtype=torch.float32)
                vel_valid[i, j] = True
    points, map_label = z(b, m, n, 2), torch.full((b, m), -1, dtype=torch.int64)
    map_valid = z(b, m, dtype=torch.bool)
    for i, elements in enumerate(maps):
        for j, (pts, cls) in enumerate(elements):
            points[i, j] = torch.as_tensor(pts, dtype=torch.float32)
            map_label[i, j] = int(cls)
            map_valid[i, j] = True
    return synthetic_batch(
        b=b, a=a, m=m, n=n, t=t,
        agent_center=center, agent_size_wlh=size, agent_yaw=yaw, agent_velocity=velocity,
        agent_velocity_valid=vel_valid, agent_label=label, agent_valid=valid,
        map_points=points, map_label=map_label, map_valid=map_valid,
    )  # fmt: skip
