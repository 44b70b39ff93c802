"""Parameter groups (backbone lr factor), freezing, and the model-interface checks."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from learned.models.model_api import LossOutput, param_groups_of
from learned.training.optimizer import freeze_parameters, make_optimizer
from learned.training.train_config import OptimizerConfig
from learned.training.train_data import check_model_inputs


class WithBackbone(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.backbone = nn.Linear(2, 2)
        self.head = nn.Linear(2, 1)


class WithGroups(WithBackbone):
    def param_groups(self):
        return {"backbone": self.backbone.parameters(), "heads": self.head.parameters()}


def test_a_backbone_attribute_gets_the_backbone_lr_factor():
    opt = make_optimizer(WithBackbone(), OptimizerConfig(lr=1e-3, backbone_lr_factor=0.1))
    lrs = {g["name"]: g["lr"] for g in opt.param_groups}
    assert lrs == {"backbone": pytest.approx(1e-4), "default": pytest.approx(1e-3)}
    assert all(g["weight_decay"] == 0.01 for g in opt.param_groups)


def test_named_param_groups_are_used_and_must_cover_every_parameter():
    groups = param_groups_of(WithGroups())
    assert [len(v) for v in groups.values()] == [2, 2] and list(groups) == ["backbone", "heads"]

    class Partial(WithBackbone):
        def param_groups(self):
            return {"heads": self.head.parameters()}

    with pytest.raises(ValueError, match="every trainable parameter once"):
        param_groups_of(Partial())


def test_frozen_prefixes_leave_their_parameters_out():
    model = WithBackbone()
    assert freeze_parameters(model, ["backbone."]) == 2
    assert list(param_groups_of(model)) == ["default"]
    with pytest.raises(ValueError, match="'neck'"):
        freeze_parameters(model, ["neck"])


def test_loss_output_must_be_scalars():
    with pytest.raises(ValueError, match="scalar"):
        LossOutput(total=torch.zeros(2), terms={})
    with pytest.raises(ValueError, match=r"terms\['a'\]"):
        LossOutput(total=torch.zeros(()), terms={"a": torch.zeros(3)})


def test_a_camera_model_without_images_is_refused(make_cfg):
    class CameraModel:
        uses_images = True

    cfg = make_cfg()
    with pytest.raises(ValueError, match=r"needs camera images.*perception 'oracle'"):
        check_model_inputs(CameraModel(), cfg, None)  # type: ignore[arg-type]
