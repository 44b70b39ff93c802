"""The checkpoint adapter: picks the plan of the GT command and stores all three."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ppad_opt.data.batch import Batch
from ppad_opt.data.cache import Cache
from ppad_opt.data.data_config import DataConfig
from ppad_opt.jobs.plan import plan
from ppad_opt.planners.checkpoint import CheckpointPlanner, file_sha256
from ppad_opt.plans.format import read_plans
from ppad_opt.plans.validation import validate_plans
from tests.planners.tiny_cache import convert_tiny_world

REPO = Path(__file__).resolve().parents[2]


class CommandOffsetModel:
    """A stand-in network: plan for command c = ego_fut_xy + (c, 0) (the GT, shifted)."""

    name = "fake-mlp"
    config_hash = "abc123"
    ego_status_in_planner = True
    data_config = DataConfig(perception="oracle", queue_length=0, load_images=False)

    def plan(self, batch: Batch) -> torch.Tensor:
        offsets = torch.zeros(3, 1, 2, dtype=batch.ego_fut_xy.dtype)
        offsets[:, 0, 0] = torch.arange(3)
        return batch.ego_fut_xy[:, None] + offsets[None]


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("ckpt") / "cache")


def test_checkpoint_planner_picks_the_gt_command(cache: Cache, tmp_path: Path) -> None:
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"weights")
    planner = CheckpointPlanner(ckpt, batch_size=7, model=CommandOffsetModel())
    assert planner.name == "fake-mlp" and planner.flags.command_source == "gt"
    producer = planner.producer()
    assert producer.checkpoint_sha256 == file_sha256(ckpt) and producer.config_hash == "abc123"
    path = plan(cache, planner, tmp_path / "plans.jsonl", progress=False)
    header, records = read_plans(path)
    assert validate_plans(header, records, cache).skipped == 0
    assert len(records) == len(cache)
    for i, r in enumerate(records):
        gt = cache.record(i).ego_future.xy.astype(np.float32).astype(np.float64)
        np.testing.assert_allclose(r.ego_plan, gt + np.array([int(r.command), 0]), atol=1e-5)
        assert r.ego_plans_per_command is not None
        assert r.agent_forecasts is None and r.map_vectors is None  # no predictions(): plans
        for c in range(3):
            np.testing.assert_allclose(r.ego_plans_per_command[c], gt + np.array([c, 0]), atol=1e-5)


def test_checkpoint_planner_refuses_a_wrong_output_shape(cache: Cache, tmp_path: Path) -> None:
    class Flat(CommandOffsetModel):
        def plan(self, batch: Batch) -> torch.Tensor:
            return batch.ego_fut_xy

    planner = CheckpointPlanner(tmp_path / "none.pt", model=Flat())
    with pytest.raises(ValueError, match=r"expected \(\d+, 3, T, 2\)"):
        list(planner.plan_cache(cache, [0, 1]))


def test_trained_ego_mlp_checkpoint_plans_and_evaluates(cache: Cache, tmp_path: Path) -> None:
    """The real path: `ppad train` (20 steps of configs/train/ego_mlp_tiny.yaml) -> run
    directory -> `make_planner(checkpoint=...)` -> plans -> eval."""
    from learned.training.train_config import TrainConfig
    from learned.training.trainer import train
    from ppad_opt.config import load_config
    from ppad_opt.evaluation.evaluate import evaluate
    from ppad_opt.metrics.metrics_config import MetricsConfig
    from ppad_opt.planners import make_planner

    overrides = [f"data.train_cache={cache.path}", "data.val_cache=null",
                 f"output_dir={tmp_path / 'run'}"]  # fmt: skip
    cfg = load_config(REPO / "configs/train/ego_mlp_tiny.yaml", TrainConfig, overrides)
    result = train(cfg)
    planner = make_planner(checkpoint=tmp_path / "run")
    assert planner.name == "ego-mlp" and planner.flags.ego_status_in_planner
    assert planner.producer().checkpoint_sha256 == file_sha256(result.checkpoint)
    path = plan(cache, planner, tmp_path / "mlp.jsonl", progress=False)
    _, records = read_plans(path)  # the learned planner's predictions() is None: plans only
    assert all(r.agent_forecasts is None and r.map_vectors is None for r in records)
    res = evaluate(cache, path, tmp_path / "eval", MetricsConfig(), progress=False)
    assert res.metrics["samples"]["evaluated"] == len(cache)
    assert res.metrics["flags"]["command_source"] == "gt"
    assert res.metrics["convention"]["stp3"]["raw"]["l2"]["3s"] > 0
