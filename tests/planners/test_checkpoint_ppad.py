"""`ppad plan --checkpoint` of a PPAD network: ego plans per command, the GT command's plan,
agent forecasts (boxes, velocity, detection score, modes, mode probabilities) and map vectors
in every record, for both perception modes, through a real (untrained) checkpoint file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from learned.models.planner import CheckpointPlanner as LearnedPlanner
from learned.models.ppad_model import PPAD
from learned.training.train_config import TrainConfig
from learned.training.untrained import untrained_checkpoint as untrained_checkpoint_of
from ppad_opt.config import load_config
from ppad_opt.data.batch import collate
from ppad_opt.data.cache import Cache
from ppad_opt.data.dataset import PlanningDataset
from ppad_opt.jobs.plan import plan
from ppad_opt.planners.checkpoint import CheckpointPlanner
from ppad_opt.plans.format import PlanRecord, read_plans
from ppad_opt.plans.validation import validate_plans
from ppad_opt.types import Command, DetectionClass, MapClass
from tests.learned.models.test_ppad_model import ORACLE, SMALL, TINY, scene_batch, small_cfg
from tests.planners.tiny_cache import convert_tiny_world

CAMERA_DATA = ["data.data.image_size=[32,64]", "data.data.queue_length=1",
               "data.data.max_agents=8", "data.data.max_map_vectors=8"]  # fmt: skip


@pytest.fixture(scope="module")
def val_cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    """The `tiny` world's val split (one scene of 10 samples)."""
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("ppad") / "val", "mini_val")


def untrained_checkpoint(config: Path, out: Path, *overrides: str) -> Path:
    """A checkpoint file of a freshly initialised (seed 0) SMALL PPAD from `config`."""
    cfg = load_config(config, TrainConfig, [*SMALL, f"output_dir={out}", *overrides])
    return untrained_checkpoint_of(cfg, out)


def plan_and_check(
    cache: Cache, ckpt: Path, out: Path
) -> tuple[LearnedPlanner, list[PlanRecord], PlanningDataset]:
    """Plans of `ckpt` for every sample; the checks common to both perception modes."""
    learned = LearnedPlanner(ckpt)
    planner = CheckpointPlanner(ckpt, batch_size=4, model=learned)
    assert planner.name == "ppad"
    header, records = read_plans(plan(cache, planner, out, progress=False))
    assert validate_plans(header, records, cache).skipped == 0
    pp = learned.config.model.ppad
    assert pp is not None
    k, t = pp.prediction_planning.num_agent_modes, cache.convert_config.future_steps
    for i, r in enumerate(records):
        assert r.command == Command(int(cache.command[i]))
        assert r.ego_plans_per_command is not None
        np.testing.assert_array_equal(r.ego_plan, r.ego_plans_per_command[r.command])
        f, m = r.agent_forecasts, r.map_vectors
        assert f is not None and m is not None, r.sample_token
        a = len(f.center_m)
        assert f.modes_xy.shape == (a, k, t, 2) and f.scores.shape == (a, k)
        assert f.velocity_mps is not None and f.velocity_mps.shape == (a, 2)
        assert f.detection_score is not None and f.detection_score.shape == (a,)
        np.testing.assert_allclose(f.scores.sum(axis=1), 1.0, atol=1e-5)
        assert ((f.label >= 0) & (f.label < len(DetectionClass))).all()
        assert m.points_m.shape[1:] == (pp.map.num_points, 2) and m.label.shape == m.score.shape
        assert ((m.label >= 0) & (m.label < len(MapClass))).all()
    dataset = PlanningDataset(cache, learned.data_config)
    batch = collate([dataset[i] for i in range(len(cache))])
    np.testing.assert_allclose(  # the plans are the network's own, sample by sample
        np.stack([r.ego_plans_per_command for r in records]), learned.plan(batch).numpy(),
        atol=1e-5,
    )  # fmt: skip
    return learned, records, dataset


def test_oracle_ppad_writes_the_gt_agents_with_predicted_modes(
    val_cache: Cache, tmp_path: Path
) -> None:
    ckpt = untrained_checkpoint(ORACLE, tmp_path / "run")
    _, records, dataset = plan_and_check(val_cache, ckpt, tmp_path / "oracle.jsonl")
    assert sum(len(r.agent_forecasts.center_m) for r in records if r.agent_forecasts) > 0
    for i, r in enumerate(records):
        sample = collate([dataset[i]])
        valid, map_valid = sample.agent_valid[0].numpy(), sample.map_valid[0].numpy()
        f, m = r.agent_forecasts, r.map_vectors
        assert f is not None and m is not None and f.detection_score is not None
        assert len(f.center_m) == valid.sum() and len(m.points_m) == map_valid.sum()
        np.testing.assert_allclose(f.center_m, sample.agent_center[0].numpy()[valid], atol=1e-6)
        np.testing.assert_array_equal(f.label, sample.agent_label[0].numpy()[valid])
        assert (f.detection_score == 1.0).all() and (m.score == 1.0).all()
        np.testing.assert_allclose(m.points_m, sample.map_points[0].numpy()[map_valid], atol=1e-6)


def test_camera_ppad_writes_every_detection_and_map_query(val_cache: Cache, tmp_path: Path) -> None:
    ckpt = untrained_checkpoint(TINY, tmp_path / "run", *CAMERA_DATA)
    learned, records, _ = plan_and_check(val_cache, ckpt, tmp_path / "camera.jsonl")
    pp = learned.config.model.ppad
    assert pp is not None and learned.data_config.uses_images
    for r in records:
        f, m = r.agent_forecasts, r.map_vectors
        assert f is not None and m is not None and f.detection_score is not None
        assert len(f.center_m) == pp.detection.num_queries and len(m.points_m) == pp.map.num_vectors
        assert ((f.detection_score > 0) & (f.detection_score < 1)).all()
        assert ((m.score > 0) & (m.score < 1)).all() and (f.size_wlh_m > 0).all()


@pytest.mark.parametrize("perception", ["camera", "oracle"])
def test_predictions_are_the_forward_pass_in_export_units(perception: str) -> None:
    torch.manual_seed(0)
    model = PPAD(small_cfg(TINY, f"model.ppad.perception={perception}")).train()
    batch = scene_batch(2, images=perception == "camera")
    p = model.predictions(batch)
    assert model.training  # restored
    out = model.eval()(batch)
    torch.testing.assert_close(p.ego_plans, out.plan.ego_plans)
    torch.testing.assert_close(p.agents.modes_xy, out.plan.agent_trajectories)
    torch.testing.assert_close(p.agents.mode_probs.sum(-1), torch.ones_like(p.agents.score))
    assert p.agents.label.dtype == torch.int64 and p.agents.valid.dtype == torch.bool
    if out.detection is None or out.map is None:
        torch.testing.assert_close(p.agents.center, batch.agent_center)
        assert torch.equal(p.agents.valid, batch.agent_valid)
        assert torch.equal(p.agents.score, batch.agent_valid.float())
        torch.testing.assert_close(p.map.points, batch.map_points)
    else:
        boxes = out.detection.decoded_boxes()
        torch.testing.assert_close(p.agents.center, boxes.center)
        torch.testing.assert_close(p.agents.velocity, boxes.velocity)
        torch.testing.assert_close(p.agents.score, out.detection.scores)
        assert p.agents.valid.all() and p.map.valid.all()
        torch.testing.assert_close(p.map.points, out.map.points_xy)
        assert torch.equal(p.map.label, out.map.labels)
