"""End-to-end conversion of the world exporter's named scenes (tests/fixtures/named_scenes.py).

The world's rig is n015's real calibration: its LIDAR_TOP is yawed ~0.12 deg and pitched
~1.4 deg from the ego frame, so "straight ahead" in the planning frame is R^T (1, 0, 0) of the
LiDAR's rotation R (ego_from_lidar), not exactly +y; expectations below use that direction.
"""

from __future__ import annotations

import numpy as np
import pytest

from ppad_opt.data.cache import Cache
from ppad_opt.types import Command, DetectionClass, SampleRecord

named = pytest.importorskip("tests.fixtures.named_scenes")


def scene(cache: Cache, name: str) -> list[SampleRecord]:
    j = next(i for i, s in enumerate(cache.scenes) if s["name"] == name)
    return cache.scene_records(j)


def ahead(record: SampleRecord) -> np.ndarray:
    """(3,) unit ego +x (straight ahead) in the planning frame."""
    return record.lidar_to_ego[:3, :3].T @ np.array([1.0, 0.0, 0.0])


def test_ego_constant_speed_with_lead_car(named_cache: Cache) -> None:
    records = scene(named_cache, named.TRAIN_SCENE)
    assert len(records) == named.NUM_KEYFRAMES
    step_m = named.EGO_SPEED_MPS * 0.5
    for r in records:
        n_valid = min(6, len(records) - 1 - r.frame_index)
        k = np.minimum(np.arange(1, 7), n_valid)
        want = (k[:, None] * step_m * ahead(r)[None, :])[:, :2]
        np.testing.assert_allclose(r.ego_future.xy, want, atol=1e-6)
        np.testing.assert_allclose(r.ego_future.xy, np.stack([0 * k, step_m * k], -1), atol=0.05)
        np.testing.assert_array_equal(r.ego_future.valid, np.arange(1, 7) <= n_valid)
        assert r.command is Command.STRAIGHT
        assert r.ego_state.source == "can_bus"
        np.testing.assert_allclose(r.ego_state.velocity_mps, [0.0, 5.0], atol=0.02)
        np.testing.assert_allclose(r.ego_state.accel_mps2, [0.0, 0.0], atol=1e-6)
    assert [r.fut_valid for r in records] == [True] * 4 + [False] * 6

    r = records[0]
    cars = np.flatnonzero(r.agents.label == DetectionClass.CAR)
    assert len(cars) == 1
    lead = int(cars[0])
    np.testing.assert_allclose(r.agents.velocity_mps[lead], [0.0, 4.0], atol=0.02)
    steps = np.diff(
        np.concatenate([r.agents.center_m[lead, None, :2], r.agent_futures.xy[lead]]), axis=0
    )
    np.testing.assert_allclose(steps, np.tile(2.0 * ahead(r)[:2], (6, 1)), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(steps, axis=-1), 2.0, atol=2e-3)
    assert r.agent_futures.valid[lead].all()
    assert r.agents.attribute[lead] == "vehicle.moving"
    gap = r.agents.center_m[lead] - r.lidar_to_ego[:3, :3].T @ (-r.lidar_to_ego[:3, 3])
    assert float(gap @ ahead(r)) == pytest.approx(named.LEAD_GAP_M, abs=1e-3)


def test_all_detection_classes_are_mapped_by_name(named_cache: Cache) -> None:
    r = scene(named_cache, named.VAL_SCENE)[0]
    assert sorted(r.agents.label.tolist()) == list(range(10))
    for label, category in zip(r.agents.label, r.agents.category, strict=True):
        assert named.DETECTION_CATEGORIES[label] == category
    assert (r.agents.num_lidar_pts > 0).any()
    assert len(r.map_vectors) > 0 and {0, 2} <= set(r.map_vectors.label.tolist())


def test_dataset_reads_the_rendered_images(named_cache: Cache) -> None:
    from ppad_opt.data.batch import collate
    from ppad_opt.data.data_config import DataConfig
    from ppad_opt.data.dataset import PlanningDataset

    cfg = DataConfig(image_size=(45, 80), queue_length=1, max_agents=16, max_map_vectors=40)
    ds = PlanningDataset(named_cache, cfg)
    b = collate([ds[0], ds[len(ds) - 1]])
    assert b.images is not None and tuple(b.images.shape) == (2, 2, 6, 3, 45, 80)
    assert float(b.images.std()) > 0.1  # real rendered content, not a constant
    assert b.agent_valid[0].sum() == 3
