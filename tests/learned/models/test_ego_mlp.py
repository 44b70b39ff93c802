"""EgoMLP: shapes and gradients at batch 1 and 3, the masked GT-command L1, normalisation."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from learned.models.ego_mlp import EgoMLP, EgoMLPConfig, EgoMLPOutput
from learned.training.train_config import TrainConfig
from learned.training.train_data import planning_dataset
from ppad_opt.data.batch import Batch, collate
from ppad_opt.types import Command, EgoStatusIndex


def _batch(cfg: TrainConfig, n: int, start: int = 0) -> Batch:
    ds = planning_dataset(cfg, cfg.data.train_cache)
    return collate([ds[i] for i in range(start, start + n)])


@pytest.mark.parametrize("b", [1, 3])
def test_plans_have_three_commands_and_every_parameter_gets_a_gradient(make_cfg, b: int):
    cfg = make_cfg()
    batch = _batch(cfg, b)
    model = EgoMLP(cfg.model.ego_mlp)
    out = model(batch)
    assert out.plans.shape == (b, len(Command), 6, 2)
    loss = model.loss(batch, out)
    assert loss.total.ndim == 0 and set(loss.terms) == {"plan_l1"}
    loss.total.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_plans_are_cumulated_offsets_from_the_ego_origin(make_cfg):
    cfg = make_cfg()
    batch = _batch(cfg, 2)
    model = EgoMLP(cfg.model.ego_mlp).eval()  # no dropout
    x = model.features(batch)
    inputs = torch.cat([x[:, None].expand(2, 3, x.shape[1]), torch.eye(3).expand(2, 3, 3)], -1)
    offsets = model.head(model.mlp(inputs)).view(2, 3, 6, 2)
    torch.testing.assert_close(model(batch).plans[:, :, 0], offsets[:, :, 0])
    torch.testing.assert_close(model(batch).plans[:, :, -1], offsets.sum(dim=2))


def _gt_batch(batch: Batch, valid: torch.Tensor) -> Batch:
    return dataclasses.replace(batch, ego_fut_valid=valid)


def test_loss_is_the_mean_abs_error_of_the_gt_command_over_valid_steps(make_cfg):
    cfg = make_cfg()
    batch = _batch(cfg, 2)
    model = EgoMLP(cfg.model.ego_mlp)
    valid = torch.tensor([[True] * 6, [True, True, False, False, False, False]])
    batch = _gt_batch(batch, valid)
    plans = torch.full((2, 3, 6, 2), 1e6)  # other commands and invalid steps: huge errors
    rows = torch.arange(2)
    plans[rows, batch.command] = batch.ego_fut_xy + 0.5  # 0.5 m off on both coordinates
    plans[1, batch.command[1], 2:] = -1e6
    loss = model.loss(batch, EgoMLPOutput(plans))
    assert loss.total.item() == pytest.approx(0.5)
    assert loss.terms["plan_l1"].item() == pytest.approx(0.5)


def test_a_batch_without_valid_future_gives_zero_loss_with_a_graph(make_cfg):
    cfg = make_cfg()
    batch = _gt_batch(_batch(cfg, 2), torch.zeros(2, 6, dtype=torch.bool))
    model = EgoMLP(cfg.model.ego_mlp)
    loss = model.loss(batch, model(batch))
    assert loss.total.item() == 0.0
    loss.total.backward()  # no error: still attached to the parameters


def test_fit_normalisation_standardises_the_train_status(make_cfg):
    cfg = make_cfg()
    ds = planning_dataset(cfg, cfg.data.train_cache)
    model = EgoMLP(cfg.model.ego_mlp)
    model.fit_normalisation(ds)
    batch = collate([ds[i] for i in range(len(ds))])
    status = model.features(batch)[:, : len(EgoStatusIndex)]
    varying = batch.ego_status.std(dim=0) > 1e-5  # the ego length/width are constant
    torch.testing.assert_close(
        status.mean(0)[varying], torch.zeros(int(varying.sum())), atol=1e-4, rtol=0
    )
    torch.testing.assert_close(
        status.std(0, unbiased=False)[varying], torch.ones(int(varying.sum())), atol=1e-3, rtol=0
    )
    assert torch.isfinite(status).all()
    norm = model.normalisation()
    assert norm["status_slots"] == [s.name for s in EgoStatusIndex]


def test_status_slots_and_past_switch_change_the_input_width():
    small = EgoMLP(
        EgoMLPConfig(status_slots=(EgoStatusIndex.VX, EgoStatusIndex.VY), use_past=False)
    )
    assert small.mlp[0].in_features == 2 + len(Command)
    full = EgoMLP(EgoMLPConfig())
    assert full.mlp[0].in_features == len(EgoStatusIndex) + 2 * 2 + 2 + len(Command)


def test_config_rejects_a_repeated_slot():
    with pytest.raises(ValueError, match="repeats"):
        EgoMLPConfig(status_slots=(EgoStatusIndex.VX, EgoStatusIndex.VX))
