"""ResNet + FPN image backbone: shapes/strides on odd sizes, torchvision's names and parameter
counts, gradients at batch 1 and 3, frozen stages / norm_eval, weight files, the top-down sum."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from torch import nn

from learned.perception.fpn import FPN, FPNConfig
from learned.perception.resnet import ResNet, ResNetConfig

TINY = 16  # base_width of the CPU test networks


def _images(n: int, h: int, w: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(n, 3, h, w, generator=torch.Generator().manual_seed(seed))


def _batchnorms(module: nn.Module) -> list[nn.BatchNorm2d]:
    return [m for m in module.modules() if isinstance(m, nn.BatchNorm2d)]


# ---------------------------------------------------------------------- shapes and names


@pytest.mark.parametrize("depth", [18, 34, 50])
@pytest.mark.parametrize(("n", "h", "w"), [(1, 90, 160), (3, 64, 64)])
def test_resnet_maps_have_the_stage_channels_and_strides(depth: int, n: int, h: int, w: int):
    torch.manual_seed(0)
    model = ResNet(ResNetConfig(depth=depth, base_width=TINY, out_stages=(1, 2, 3, 4)))
    expansion = 4 if depth == 50 else 1
    assert model.out_channels == tuple(TINY * 2**i * expansion for i in range(4))
    assert model.out_strides == (4, 8, 16, 32)
    with torch.no_grad():
        outs = model(_images(n, h, w))
    assert len(outs) == 4
    for out, c, s in zip(outs, model.out_channels, model.out_strides, strict=True):
        assert out.shape == (n, c, math.ceil(h / s), math.ceil(w / s))
        assert torch.isfinite(out).all()


def test_out_stages_select_maps_and_only_the_needed_stages_are_built():
    model = ResNet(ResNetConfig(base_width=TINY, out_stages=(1, 3)))
    assert not hasattr(model, "layer4")
    assert model.out_channels == (TINY, 4 * TINY) and model.out_strides == (4, 16)
    a, b = model(_images(1, 64, 96))
    assert a.shape == (1, TINY, 16, 24) and b.shape == (1, 4 * TINY, 4, 6)


def _params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def test_full_width_resnets_have_torchvisions_names_shapes_and_parameter_counts():
    # torchvision's resnet18 / resnet50 counts (11,689,512 / 25,557,032) minus fc (512 or
    # 2048 x 1000 + 1000).
    r18 = ResNet(ResNetConfig(depth=18))
    assert _params(r18) == 11_689_512 - 513_000 == 11_176_512
    r50 = ResNet(ResNetConfig(depth=50, out_stages=(1, 2, 3, 4)))
    assert _params(r50) == 25_557_032 - 2_049_000 == 23_508_032
    assert r50.out_channels == (256, 512, 1024, 2048)
    assert ResNet(ResNetConfig(depth=34)).out_channels == (128, 256, 512)
    shapes18 = {k: tuple(v.shape) for k, v in r18.state_dict().items()}
    assert shapes18["conv1.weight"] == (64, 3, 7, 7)
    assert shapes18["layer1.1.conv2.weight"] == (64, 64, 3, 3)
    assert shapes18["layer2.0.downsample.0.weight"] == (128, 64, 1, 1)
    assert shapes18["layer4.1.bn2.running_var"] == (512,)
    assert "layer1.0.downsample.0.weight" not in shapes18
    shapes50 = {k: tuple(v.shape) for k, v in r50.state_dict().items()}
    assert shapes50["layer1.0.conv1.weight"] == (64, 64, 1, 1)
    assert shapes50["layer1.0.conv3.weight"] == (256, 64, 1, 1)
    assert shapes50["layer1.0.downsample.1.num_batches_tracked"] == ()
    assert shapes50["layer3.5.bn3.weight"] == (1024,)
    assert shapes50["layer4.2.conv3.weight"] == (2048, 512, 1, 1)
    assert r50.layer2[0].conv2.stride == (2, 2) and r50.layer2[0].conv1.stride == (1, 1)
    assert r50.layer2[0].downsample[0].stride == (2, 2)


# ---------------------------------------------------------------------- gradients


@pytest.mark.parametrize("depth", [18, 50])
@pytest.mark.parametrize("n", [1, 3])
def test_gradients_reach_every_parameter_of_resnet_and_fpn(depth: int, n: int):
    torch.manual_seed(0)
    backbone = ResNet(ResNetConfig(depth=depth, base_width=TINY))
    neck = FPN(backbone.out_channels, FPNConfig(out_channels=32, num_outs=5))
    outs = neck(backbone(_images(n, 90, 160)))
    assert [o.shape[-2:] for o in outs] == [(12, 20), (6, 10), (3, 5), (2, 3), (1, 2)]
    sum(o.sum() for o in outs).backward()
    for module in (backbone, neck):
        for name, p in module.named_parameters():
            assert p.requires_grad, name
            assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_vads_neck_stage_4_only_with_one_output():
    backbone = ResNet(ResNetConfig(depth=50, base_width=TINY, out_stages=(4,)))
    neck = FPN(backbone.out_channels, FPNConfig(out_channels=256, num_outs=1))
    assert backbone.out_channels == (32 * TINY,) and backbone.out_strides == (32,)
    (out,) = neck(backbone(_images(2, 90, 160)))
    assert out.shape == (2, 256, 3, 5)


def test_device_and_dtype_follow_the_inputs():
    backbone = ResNet(ResNetConfig(base_width=TINY)).double()
    neck = FPN(backbone.out_channels, FPNConfig(out_channels=8, num_outs=4)).double()
    outs = neck(backbone(_images(1, 64, 64).double()))
    assert all(o.dtype == torch.float64 for o in outs)


# ---------------------------------------------------------------------- frozen stages


def test_frozen_stages_have_no_gradients_and_frozen_batchnorm_statistics():
    model = ResNet(ResNetConfig(base_width=TINY, frozen_stages=2)).train()
    frozen = [model.conv1, model.bn1, model.layer1, model.layer2]
    for module in frozen:
        assert all(not p.requires_grad for p in module.parameters())
        assert all(not bn.training for bn in _batchnorms(module))
    for module in (model.layer3, model.layer4):
        assert all(p.requires_grad for p in module.parameters())
        assert all(bn.training for bn in _batchnorms(module))
    model.eval().train()  # a second train() keeps them frozen
    assert not model.bn1.training and not model.layer2[1].bn2.training
    assert model.training and model.layer3[0].bn1.training
    before = model.layer2[0].bn1.running_mean.clone()
    sum(o.sum() for o in model(_images(2, 64, 64))).backward()
    torch.testing.assert_close(model.layer2[0].bn1.running_mean, before, rtol=0, atol=0)
    assert model.layer2[0].conv1.weight.grad is None
    assert model.layer3[0].conv1.weight.grad is not None


def test_frozen_stage_0_is_the_stem_only():
    model = ResNet(ResNetConfig(base_width=TINY, frozen_stages=0)).train()
    assert not model.conv1.weight.requires_grad and not model.bn1.training
    assert model.layer1[0].conv1.weight.requires_grad and model.layer1[0].bn1.training


def test_norm_eval_keeps_every_batchnorm_in_eval_mode():
    model = ResNet(ResNetConfig(base_width=TINY, norm_eval=True)).train()
    assert model.training
    assert all(not bn.training for bn in _batchnorms(model))
    assert all(p.requires_grad for p in model.parameters())
    assert all(m.training for m in model.modules() if isinstance(m, nn.Conv2d))


# ---------------------------------------------------------------------- weight files


def _trained_state(cfg: ResNetConfig) -> dict[str, torch.Tensor]:
    """A state dict with non-trivial BN statistics (a few train-mode forwards)."""
    torch.manual_seed(1)
    model = ResNet(cfg).train()
    with torch.no_grad():
        for seed in range(3):
            model(_images(2, 64, 64, seed) * 2 + 0.5)
    return model.state_dict()


def test_weights_round_trip_through_weights_path_ignoring_fc(tmp_path: Path):
    cfg = ResNetConfig(depth=50, base_width=TINY)
    state = _trained_state(cfg)
    source = ResNet(cfg)
    source.load_state_dict(state)
    path = tmp_path / "r50.pth"
    torch.save({**state, "fc.weight": torch.zeros(1000, 512), "fc.bias": torch.zeros(1000)}, path)
    torch.manual_seed(2)  # another initialisation
    loaded = ResNet(ResNetConfig(depth=50, base_width=TINY, weights_path=str(path)))
    x = _images(2, 90, 160)
    for a, b in zip(source.eval()(x), loaded.eval()(x), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_a_file_of_the_full_network_loads_into_fewer_stages(tmp_path: Path):
    state = _trained_state(ResNetConfig(base_width=TINY, out_stages=(1, 2, 3, 4)))
    path = tmp_path / "r18.pth"
    torch.save(state, path)
    model = ResNet(ResNetConfig(base_width=TINY, out_stages=(2,), weights_path=str(path)))
    torch.testing.assert_close(model.layer2[1].bn2.running_var, state["layer2.1.bn2.running_var"])


def test_a_file_without_batchnorm_counters_loads(tmp_path: Path):
    state = _trained_state(ResNetConfig(base_width=TINY))
    path = tmp_path / "old.pth"
    torch.save({k: v for k, v in state.items() if "num_batches_tracked" not in k}, path)
    model = ResNet(ResNetConfig(base_width=TINY, weights_path=str(path)))
    torch.testing.assert_close(model.layer1[0].bn1.running_mean, state["layer1.0.bn1.running_mean"])


@pytest.mark.parametrize(
    ("corrupt", "words"),
    [
        (lambda s: s.update({"layer2.0.conv1.weight": torch.zeros(2, 2, 3, 3)}), "shape mismatch"),
        (lambda s: s.pop("layer3.1.bn1.bias"), "missing"),
        (lambda s: s.update({"head.weight": torch.zeros(3)}), "unexpected"),
    ],
)
def test_a_file_that_does_not_fit_names_the_file_and_the_key(tmp_path: Path, corrupt, words):
    cfg = ResNetConfig(base_width=TINY)
    state = ResNet(cfg).state_dict()
    corrupt(state)
    path = tmp_path / "bad_weights.pth"
    torch.save(state, path)
    key = {"shape mismatch": "layer2.0.conv1.weight", "missing": "layer3.1.bn1.bias"}.get(
        words, "head.weight"
    )
    with pytest.raises(ValueError, match=r"bad_weights\.pth") as info:
        ResNet(ResNetConfig(base_width=TINY, weights_path=str(path)))
    assert key in str(info.value) and words in str(info.value)


def test_a_file_that_is_not_a_state_dict_raises(tmp_path: Path):
    path = tmp_path / "list.pth"
    torch.save([torch.zeros(1)], path)
    with pytest.raises(ValueError, match=r"list\.pth"):
        ResNet(ResNetConfig(base_width=TINY)).load_weights(path)


# ---------------------------------------------------------------------- FPN


def _identity_fpn(channels: int, levels: int, num_outs: int) -> FPN:
    """An FPN whose lateral and output convs are the identity (zero biases)."""
    fpn = FPN([channels] * levels, FPNConfig(out_channels=channels, num_outs=num_outs))
    with torch.no_grad():
        for conv in (*fpn.lateral_convs, *fpn.fpn_convs):
            conv.weight.zero_()
            conv.bias.zero_()
            k = conv.kernel_size[0] // 2
            conv.weight[:, :, k, k] = torch.eye(channels)
    return fpn


def test_fpn_top_down_sums_nearest_upsampled_coarser_levels_by_hand():
    fpn = _identity_fpn(channels=1, levels=3, num_outs=3)
    fine = torch.zeros(1, 1, 3, 3)
    mid = torch.tensor([[[[1.0, 2.0], [3.0, 4.0]]]])  # 2x2 -> 3x3 nearest: rows/cols 0, 0, 1
    coarse = torch.tensor([[[[10.0]]]])
    out_fine, out_mid, out_coarse = fpn([fine, mid, coarse])
    torch.testing.assert_close(out_coarse, coarse)
    torch.testing.assert_close(out_mid, mid + 10.0)
    expected = torch.tensor([[11.0, 11.0, 12.0], [11.0, 11.0, 12.0], [13.0, 13.0, 14.0]])
    torch.testing.assert_close(out_fine, expected.view(1, 1, 3, 3))


def test_fpn_finest_output_conv_sees_the_upsampled_coarse_lateral_when_its_lateral_is_zero():
    torch.manual_seed(0)
    fpn = FPN([8, 16], FPNConfig(out_channels=12, num_outs=2))
    with torch.no_grad():
        fpn.lateral_convs[0].weight.zero_()
        fpn.lateral_convs[0].bias.zero_()
    seen: list[torch.Tensor] = []
    fpn.fpn_convs[0].register_forward_hook(lambda m, args, out: seen.append(args[0]))
    fine, coarse = torch.randn(3, 8, 23, 40), torch.randn(3, 16, 12, 20)
    out_fine, out_coarse = fpn([fine, coarse])
    lateral = fpn.lateral_convs[1](coarse)
    torch.testing.assert_close(seen[0], nn.functional.interpolate(lateral, size=(23, 40)))
    torch.testing.assert_close(out_coarse, fpn.fpn_convs[1](lateral))
    assert out_fine.shape == (3, 12, 23, 40)


def test_fpn_extra_levels_are_stride_2_convs_on_the_last_output():
    torch.manual_seed(0)
    fpn = FPN([4, 8], FPNConfig(out_channels=6, num_outs=5, relu_before_extra_convs=True))
    outs = fpn([torch.randn(2, 4, 23, 40), torch.randn(2, 8, 12, 20)])
    assert [tuple(o.shape) for o in outs] == [
        (2, 6, 23, 40),
        (2, 6, 12, 20),
        (2, 6, 6, 10),
        (2, 6, 3, 5),
        (2, 6, 2, 3),
    ]
    torch.testing.assert_close(outs[2], fpn.extra_convs[0](outs[1]))
    torch.testing.assert_close(outs[3], fpn.extra_convs[1](torch.relu(outs[2])))


def test_fpn_with_fewer_outputs_than_inputs_returns_the_finest_levels():
    fpn = _identity_fpn(channels=2, levels=3, num_outs=1)
    assert len(fpn.fpn_convs) == 1 and len(fpn.extra_convs) == 0
    (out,) = fpn([torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 2, 2), torch.ones(1, 2, 1, 1)])
    torch.testing.assert_close(out, torch.ones(1, 2, 4, 4))


def test_fpn_rejects_inputs_that_do_not_match_in_channels():
    fpn = FPN([4, 8], FPNConfig(out_channels=6, num_outs=2))
    with pytest.raises(ValueError, match="2 input levels"):
        fpn([torch.zeros(1, 4, 8, 8)])
    with pytest.raises(ValueError, match="level 1"):
        fpn([torch.zeros(1, 4, 8, 8), torch.zeros(1, 4, 4, 4)])


# ---------------------------------------------------------------------- configs


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: ResNetConfig(depth=20), "depth"),
        (lambda: ResNetConfig(out_stages=(0,)), "out_stages"),
        (lambda: ResNetConfig(out_stages=(5,)), "out_stages"),
        (lambda: ResNetConfig(out_stages=()), "out_stages"),
        (lambda: ResNetConfig(out_stages=(3, 2)), "out_stages"),
        (lambda: ResNetConfig(frozen_stages=5), "frozen_stages"),
        (lambda: ResNetConfig(base_width=0), "base_width"),
        (lambda: FPNConfig(num_outs=0), "num_outs"),
        (lambda: FPNConfig(out_channels=0), "out_channels"),
        (lambda: FPN([], FPNConfig()), "in_channels"),
    ],
)
def test_invalid_configs_raise_naming_the_field(make, field: str):
    with pytest.raises(ValueError, match=field):
        make()
