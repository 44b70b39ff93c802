"""PlanningDataset + collate: shapes at batch 1 and 3, oracle mode, temporal queue, `.to`."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ppad_opt.data.batch import Batch, collate
from ppad_opt.data.cache import Cache
from ppad_opt.data.data_config import DataConfig
from ppad_opt.data.dataset import PlanningDataset, lidar_to_image
from tests.data.tiny_dataroot import IMAGE_H, IMAGE_W, KEYFRAMES

CFG = DataConfig(image_size=(9, 16), queue_length=2, max_agents=8, max_map_vectors=12)


def batch_of(cache: Cache, cfg: DataConfig, items: list[int]) -> Batch:
    ds = PlanningDataset(cache, cfg)
    return collate([ds[i] for i in items])


@pytest.mark.parametrize("items", [[3], [0, 5, 12]])
def test_shapes(tiny_cache: Cache, items: list[int]) -> None:
    b = batch_of(tiny_cache, CFG, items)
    B, Q1, C, (H, W) = len(items), 3, 6, CFG.image_size
    shapes = {
        "command": (B,), "fut_valid": (B,), "ego_fut_xy": (B, 6, 2), "ego_fut_valid": (B, 6),
        "ego_past_xy": (B, 2, 2), "ego_past_valid": (B, 2), "ego_status": (B, 9),
        "can_bus": (B, 18), "agent_center": (B, 8, 3), "agent_size_wlh": (B, 8, 3),
        "agent_yaw": (B, 8), "agent_velocity": (B, 8, 2), "agent_velocity_valid": (B, 8),
        "agent_label": (B, 8), "agent_valid": (B, 8), "agent_fut_xy": (B, 8, 6, 2),
        "agent_fut_yaw": (B, 8, 6), "agent_fut_valid": (B, 8, 6), "map_points": (B, 12, 20, 2),
        "map_label": (B, 12), "map_valid": (B, 12), "queue_to_current": (B, Q1, 4, 4),
        "queue_valid": (B, Q1), "lidar2img": (B, Q1, C, 4, 4), "images": (B, Q1, C, 3, H, W),
    }  # fmt: skip
    for name, shape in shapes.items():
        assert tuple(getattr(b, name).shape) == shape, name
    assert b.batch_size == B and len(b.sample_token) == B
    assert b.images is not None and b.images.dtype == torch.float32
    assert b.command.dtype == torch.int64 and b.agent_valid.dtype == torch.bool
    assert b.ego_fut_xy.dtype == torch.float32
    # padding: label -1 and mask False beyond the real agents / map vectors
    assert ((b.agent_label == -1) == ~b.agent_valid).all()
    assert ((b.map_label == -1) == ~b.map_valid).all()
    assert torch.isfinite(b.agent_velocity).all()


def test_images_are_normalised_rgb(tiny_cache: Cache) -> None:
    b = batch_of(tiny_cache, CFG, [0])
    assert b.images is not None
    mean, std = torch.tensor(CFG.mean_rgb), torch.tensor(CFG.std_rgb)
    rgb = b.images[0, -1, 0].mean(dim=(1, 2)) * std + mean  # the fixture is BGR (0, 64, 255)
    np.testing.assert_allclose(rgb.numpy(), [1.0, 64 / 255, 0.0], atol=0.03)


def test_temporal_queue(tiny_cache: Cache) -> None:
    b = batch_of(tiny_cache, CFG, [0, 1, 5])
    np.testing.assert_array_equal(b.queue_valid.numpy(), [[0, 0, 1], [0, 1, 1], [1, 1, 1]])
    eye = torch.eye(4).expand(3, 4, 4)
    torch.testing.assert_close(b.queue_to_current[:, -1], eye, atol=1e-5, rtol=0)
    # sample 5: the previous LiDARs are 2.5 m and 5 m behind (planning y) the current one
    np.testing.assert_allclose(b.queue_to_current[2, :2, 1, 3].numpy(), [-5.0, -2.5], atol=1e-4)
    # sample 0 has no previous frame: the current one is repeated
    torch.testing.assert_close(b.queue_to_current[0], eye, atol=1e-5, rtol=0)


def test_lidar2img_projects_a_point_ahead_to_the_front_camera_centre(tiny_cache: Cache) -> None:
    rec = tiny_cache.record(0)
    front = rec.cameras[0]
    P = lidar_to_image(front, (IMAGE_H * 2, IMAGE_W * 2))  # twice the size: K doubles
    x_cam = np.linalg.inv(front.sensor_to_lidar) @ np.array([0.0, 20.0, 1.5 - 1.84, 1.0])
    assert x_cam[2] > 0 and abs(x_cam[0]) < 1e-9
    uvd = P @ np.array([0.0, 20.0, 1.5 - 1.84, 1.0])
    u, v = uvd[0] / uvd[2], uvd[1] / uvd[2]
    np.testing.assert_allclose([u, v], [2 * 16.0, 2 * 9.0], atol=1e-6)  # the scaled (cx, cy)


def test_oracle_mode_loads_no_images(tiny_cache: Cache) -> None:
    cfg = dataclasses.replace(CFG, perception="oracle")
    b = batch_of(tiny_cache, cfg, [2, 3])
    assert b.images is None
    assert b.agent_valid.any() and b.map_valid.any()
    assert b.lidar2img.shape == (2, 3, 6, 4, 4)


def test_agents_in_range_nearest_first(tiny_cache: Cache) -> None:
    cfg = dataclasses.replace(CFG, max_agents=2, perception="oracle")
    b = batch_of(tiny_cache, cfg, [0])
    d = torch.linalg.norm(b.agent_center[0, :, :2], dim=-1)
    assert b.agent_valid[0].all() and d[0] <= d[1]
    assert (b.agent_center[0, :, 0].abs() <= 15).all() and (
        b.agent_center[0, :, 1].abs() <= 30
    ).all()


def test_to_moves_and_casts_floats_only(tiny_cache: Cache) -> None:
    b = batch_of(tiny_cache, CFG, [0, 1]).to("cpu", torch.float64)
    assert b.ego_fut_xy.dtype == torch.float64 and b.images is not None
    assert b.images.dtype == torch.float64
    assert b.agent_label.dtype == torch.int64 and b.agent_valid.dtype == torch.bool
    assert b.ego_fut_xy.device.type == "cpu"
    oracle = batch_of(tiny_cache, dataclasses.replace(CFG, perception="oracle"), [0])
    assert oracle.to("cpu", torch.float16).images is None


def test_dataloader_with_workers(tiny_cache: Cache) -> None:
    ds = PlanningDataset(tiny_cache, dataclasses.replace(CFG, perception="oracle"))
    loader = torch.utils.data.DataLoader(ds, batch_size=4, collate_fn=collate, num_workers=1)
    batches = list(loader)
    assert sum(b.batch_size for b in batches) == len(ds) == 4 * KEYFRAMES


def test_subset_indices(tiny_cache: Cache) -> None:
    keep = np.flatnonzero(tiny_cache.fut_valid)
    ds = PlanningDataset(tiny_cache, CFG, indices=keep)
    assert len(ds) == len(keep) and all(ds[i]["fut_valid"] for i in range(len(ds)))


def test_batch_rejects_a_wrong_batch_size(tiny_cache: Cache) -> None:
    b = batch_of(tiny_cache, CFG, [0, 1])
    with pytest.raises(ValueError, match=r"Batch.command: expected batch size 2"):
        dataclasses.replace(b, command=torch.zeros(3))
