"""`ResNet`: the image backbone of the camera network (He et al. 2016), written from scratch.

VAD/PPAD take image features from a ResNet-50 (stage 4 only, stride 32) through an FPN
(`learned.perception.fpn`); torchvision is not a dependency of this project, so the network is
rebuilt here with torchvision's module and parameter names (`conv1`, `bn1`, `layer1..layer4`, blocks
with `conv1/bn1/conv2/bn2[/conv3/bn3]`, `downsample.0/1`): a torchvision `resnet18/34/50` ImageNet
state dict file loads directly with `base_width` 64 (its `fc.*` keys are ignored). Depth 18/34 use
the BasicBlock, depth 50 the Bottleneck with the stride on the 3x3 conv (torchvision's "v1.5").
Smaller `base_width` (e.g. 16) gives cheap networks for CPU tests.

Only the stages up to the last of `out_stages` are built (a file's keys of the others are
ignored on loading). `frozen_stages` and `norm_eval` follow mmdet: frozen stages get
`requires_grad` False and stay in eval mode (frozen BN statistics) through `train()`;
`norm_eval` keeps every BatchNorm in eval mode. Nothing is ever downloaded: weights come
from a local file (`ResNetConfig.weights_path`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

__all__ = ["ResNet", "ResNetConfig"]

_BLOCKS_PER_STAGE: dict[int, tuple[int, int, int, int]] = {
    18: (2, 2, 2, 2),
    34: (3, 4, 6, 3),
    50: (3, 4, 6, 3),
}
_STAGE_STRIDES = (4, 8, 16, 32)  # of layer1..layer4 w.r.t. the input image
_SHOWN_PROBLEMS = 8  # keys named per kind in a load error


@dataclass(frozen=True)
class ResNetConfig:
    """depth: 18, 34 (BasicBlock) or 50 (Bottleneck); base_width: channels of the stem and of
    layer1's 3x3 convs (64 for the torchvision/ImageNet networks, 16 for tiny CPU configs);
    out_stages: the stages returned by `forward`, 1-based (1..4 = layer1..layer4, strides
    4/8/16/32), strictly increasing; frozen_stages: -1 none, 0 the stem, k the stem and
    layer1..k (no gradients, BN in eval mode); norm_eval: every BatchNorm stays in eval mode
    during training; weights_path: a local state dict file (torchvision format) loaded at
    construction, or None for the Kaiming initialisation."""

    depth: int = 18
    base_width: int = 64
    out_stages: tuple[int, ...] = (2, 3, 4)
    frozen_stages: int = -1
    norm_eval: bool = False
    weights_path: str | None = None

    def __post_init__(self) -> None:
        if self.depth not in _BLOCKS_PER_STAGE:
            raise ValueError(f"depth must be one of {sorted(_BLOCKS_PER_STAGE)}, got {self.depth}")
        if self.base_width < 1:
            raise ValueError(f"base_width must be >= 1, got {self.base_width}")
        stages = tuple(self.out_stages)
        if (
            not stages
            or any(s not in (1, 2, 3, 4) for s in stages)
            or list(stages) != sorted(set(stages))
        ):
            raise ValueError(
                f"out_stages must be strictly increasing stages in 1..4, got {self.out_stages}"
            )
        if not -1 <= self.frozen_stages <= 4:
            raise ValueError(f"frozen_stages must be in -1..4, got {self.frozen_stages}")


def _conv3x3(in_ch: int, out_ch: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_ch, out_ch, kernel_size=3, stride=stride, padding=1, bias=False)


def _conv1x1(in_ch: int, out_ch: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_ch, out_ch, kernel_size=1, stride=stride, bias=False)


class BasicBlock(nn.Module):
    """Two 3x3 convs with a residual (ResNet-18/34); the first conv carries the stride."""

    expansion = 1

    def __init__(
        self, in_ch: int, planes: int, stride: int = 1, downsample: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.conv1 = _conv3x3(in_ch, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = _conv3x3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (N, C_in, H, W) -> (N, planes, ceil(H / stride), ceil(W / stride))."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3 (with the stride, torchvision v1.5), 1x1 expand x4, residual (ResNet-50)."""

    expansion = 4

    def __init__(
        self, in_ch: int, planes: int, stride: int = 1, downsample: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.conv1 = _conv1x1(in_ch, planes)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = _conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = _conv1x1(planes, planes * self.expansion)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (N, C_in, H, W) -> (N, 4 planes, ceil(H / stride), ceil(W / stride))."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


class ResNet(nn.Module):
    """ResNet-18/34/50 feature extractor with torchvision's parameter names (module docstring).

    `out_channels` / `out_strides`: channels and strides (w.r.t. the input) of the returned
    maps, in `cfg.out_stages` order."""

    out_channels: tuple[int, ...]
    out_strides: tuple[int, ...]
    layer1: nn.Sequential  # layer1..layer{max(out_stages)} exist (added in __init__)
    layer2: nn.Sequential
    layer3: nn.Sequential
    layer4: nn.Sequential

    def __init__(self, cfg: ResNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        block: type[BasicBlock | Bottleneck] = BasicBlock if cfg.depth < 50 else Bottleneck
        width = cfg.base_width
        self.conv1 = nn.Conv2d(3, width, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.num_stages = max(cfg.out_stages)
        in_ch = width
        stage_channels = []
        for i, blocks in enumerate(_BLOCKS_PER_STAGE[cfg.depth][: self.num_stages]):
            planes = width * 2**i
            layer, in_ch = _make_layer(block, in_ch, planes, blocks, stride=1 if i == 0 else 2)
            self.add_module(f"layer{i + 1}", layer)
            stage_channels.append(in_ch)
        self.out_channels = tuple(stage_channels[s - 1] for s in cfg.out_stages)
        self.out_strides = tuple(_STAGE_STRIDES[s - 1] for s in cfg.out_stages)
        self._init_weights()
        if cfg.weights_path is not None:
            self.load_weights(cfg.weights_path)
        self._freeze_stages()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    # ------------------------------------------------------------------ weights

    def load_weights(self, path: str | Path) -> None:
        """Load a local state dict file (torchvision format; `fc.*` keys and those of stages
        this network does not build are ignored). Raises ValueError naming the file and the
        missing, unexpected and shape-mismatched keys when it does not fit. A file without
        the BatchNorm `num_batches_tracked` counters (old torchvision files) is accepted."""
        state = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(state, Mapping) or not all(
            isinstance(v, torch.Tensor) for v in state.values()
        ):
            raise ValueError(f"{path}: not a state dict (a mapping of names to tensors)")
        unbuilt = tuple(f"layer{i}." for i in range(self.num_stages + 1, 5))
        state = {k: v for k, v in state.items() if not k.startswith(("fc.", *unbuilt))}
        own = self.state_dict()
        missing = sorted(k for k in set(own) - set(state) if not k.endswith(".num_batches_tracked"))
        unexpected = sorted(set(state) - set(own))
        mismatched = sorted(
            f"{k}: file {tuple(v.shape)}, model {tuple(own[k].shape)}"
            for k, v in state.items()
            if k in own and v.shape != own[k].shape
        )
        problems = [
            _listing(kind, keys)
            for kind, keys in (
                ("missing", missing),
                ("unexpected", unexpected),
                ("shape mismatch", mismatched),
            )
            if keys
        ]
        if problems:
            raise ValueError(
                f"{path} does not fit ResNet-{self.cfg.depth} (base_width "
                f"{self.cfg.base_width}, stages 1..{self.num_stages}): " + "; ".join(problems)
            )
        self.load_state_dict(state, strict=False)

    # ------------------------------------------------------------------ train mode

    def _frozen_modules(self) -> list[nn.Module]:
        if self.cfg.frozen_stages < 0:
            return []
        stages = range(1, min(self.cfg.frozen_stages, self.num_stages) + 1)
        return [self.conv1, self.bn1, *(getattr(self, f"layer{i}") for i in stages)]

    def _freeze_stages(self) -> None:
        for module in self._frozen_modules():
            module.eval()
            for p in module.parameters():
                p.requires_grad_(False)

    def train(self, mode: bool = True) -> ResNet:
        """`nn.Module.train`, keeping frozen stages (and with `norm_eval` every BatchNorm)
        in eval mode."""
        super().train(mode)
        self._freeze_stages()
        if mode and self.cfg.norm_eval:
            for m in self.modules():
                if isinstance(m, nn.modules.batchnorm._BatchNorm):
                    m.eval()
        return self

    # ------------------------------------------------------------------ forward

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """images: (N, 3, H, W) normalised RGB -> the maps of `cfg.out_stages`, each
        (N, out_channels[k], ceil(H / out_strides[k]), ceil(W / out_strides[k]))."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be (N, 3, H, W), got {tuple(images.shape)}")
        x = self.maxpool(self.relu(self.bn1(self.conv1(images))))
        outs = []
        for i in range(1, self.num_stages + 1):
            x = getattr(self, f"layer{i}")(x)
            if i in self.cfg.out_stages:
                outs.append(x)
        return tuple(outs)


def _make_layer(
    block: type[BasicBlock | Bottleneck], in_ch: int, planes: int, blocks: int, stride: int
) -> tuple[nn.Sequential, int]:
    """A stage of `blocks` blocks, the first with `stride` (and a 1x1 conv + BN shortcut when
    the shape changes); returns it and its output channels."""
    out_ch = planes * block.expansion
    downsample = None
    if stride != 1 or in_ch != out_ch:
        downsample = nn.Sequential(_conv1x1(in_ch, out_ch, stride), nn.BatchNorm2d(out_ch))
    layers: list[nn.Module] = [block(in_ch, planes, stride, downsample)]
    layers += [block(out_ch, planes) for _ in range(1, blocks)]
    return nn.Sequential(*layers), out_ch


def _listing(kind: str, keys: list[str]) -> str:
    shown = ", ".join(keys[:_SHOWN_PROBLEMS])
    more = f", ... {len(keys) - _SHOWN_PROBLEMS} more" if len(keys) > _SHOWN_PROBLEMS else ""
    return f"{len(keys)} {kind} [{shown}{more}]"
