"""CheckpointPlanner: finite (B, 3, 6, 2) plans from a checkpoint, with its own DataConfig."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from learned.models.planner import CheckpointPlanner
from learned.training.trainer import train
from ppad_opt.data.batch import collate


@pytest.mark.parametrize("b", [1, 3])
def test_plans_have_shape_b_3_6_2_and_are_finite(make_cfg, tiny_caches, b: int):
    result = train(make_cfg("schedule.max_steps=5"))
    planner = CheckpointPlanner(result.checkpoint, device="cpu")
    assert planner.model_name == "ego_mlp" and planner.step == 5
    assert planner.ego_status_in_planner and not planner.ego_status_in_bev
    ds = planner.dataset(tiny_caches[1])
    assert ds.cfg == planner.data_config == planner.config.data.data
    batch = collate([ds[i] for i in range(b)])
    plans = planner.plan(batch)
    assert plans.shape == (b, 3, 6, 2) and plans.dtype == torch.float32
    assert torch.isfinite(plans).all()
    own = planner.plan_for_command(batch)
    torch.testing.assert_close(own, plans[torch.arange(b), batch.command])
    torch.testing.assert_close(planner.plan(batch), plans)  # eval mode: deterministic


def test_non_finite_plans_name_the_samples(make_cfg, tiny_caches):
    planner = CheckpointPlanner(train(make_cfg("schedule.max_steps=2")).checkpoint)
    ds = planner.dataset(tiny_caches[1])
    batch = collate([ds[0], ds[1]])
    status = batch.ego_status.clone()
    status[1, 0] = float("nan")
    with pytest.raises(ValueError, match=batch.sample_token[1]):
        planner.plan(dataclasses.replace(batch, ego_status=status))
