"""`FPN`: the feature pyramid neck of the camera network (Lin et al. 2017), as mmdet's `FPN`.

The backbone maps (`learned.perception.resnet.ResNet`, finest first) get 1x1 lateral convs to a
common width, a top-down pathway adds each coarser lateral, nearest-upsampled to the finer one's
size (`size=`, so odd sizes such as 90x160 / 32 work), to the finer lateral, and a 3x3 conv smooths
every level. Levels beyond the inputs come from stride-2 3x3 convs on the last output (mmdet's
`add_extra_convs='on_output'`). VAD/PPAD use it on ResNet-50 stage 4 only: `FPN((2048,),
FPNConfig(out_channels=256, num_outs=1))`.

Initialisation as mmdet's FPN: Xavier-uniform conv weights, zero biases.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["FPN", "FPNConfig"]


@dataclass(frozen=True)
class FPNConfig:
    """out_channels: width of every returned level (VAD 256); num_outs: levels returned,
    starting from the finest input level (fewer than the inputs drops the coarsest outputs,
    though every input still feeds the top-down pathway; more adds coarser levels, each a
    stride-2 3x3 conv of the previous output); relu_before_extra_convs: a ReLU before the
    second and later extra convs (mmdet's option; VAD sets it, irrelevant with num_outs 1)."""

    out_channels: int = 256
    num_outs: int = 1
    relu_before_extra_convs: bool = False

    def __post_init__(self) -> None:
        if self.out_channels < 1:
            raise ValueError(f"out_channels must be >= 1, got {self.out_channels}")
        if self.num_outs < 1:
            raise ValueError(f"num_outs must be >= 1, got {self.num_outs}")


class FPN(nn.Module):
    """Lateral 1x1 convs, nearest top-down sums, 3x3 output convs, stride-2 extra levels.

    in_channels: channels of the input maps, finest first (e.g. `ResNet.out_channels`)."""

    def __init__(self, in_channels: Sequence[int], cfg: FPNConfig) -> None:
        super().__init__()
        in_channels = tuple(in_channels)
        if not in_channels or min(in_channels) < 1:
            raise ValueError(f"in_channels must be positive channel counts, got {in_channels}")
        self.cfg = cfg
        self.in_channels = in_channels
        self.num_ins = len(in_channels)
        width = cfg.out_channels
        self.lateral_convs = nn.ModuleList(nn.Conv2d(c, width, kernel_size=1) for c in in_channels)
        self.fpn_convs = nn.ModuleList(
            nn.Conv2d(width, width, kernel_size=3, padding=1)
            for _ in range(min(cfg.num_outs, self.num_ins))
        )
        self.extra_convs = nn.ModuleList(
            nn.Conv2d(width, width, kernel_size=3, stride=2, padding=1)
            for _ in range(cfg.num_outs - self.num_ins)
        )
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    @property
    def out_channels(self) -> int:
        """Channels of every returned level."""
        return self.cfg.out_channels

    def forward(self, feats: Sequence[torch.Tensor]) -> tuple[torch.Tensor, ...]:
        """feats: `num_ins` maps, finest first, (N, in_channels[l], H_l, W_l) ->
        `num_outs` maps (N, out_channels, H_l, W_l): the input levels' sizes, then for each
        extra level ceil(H / 2), ceil(W / 2) of the previous one."""
        if len(feats) != self.num_ins:
            raise ValueError(f"FPN built for {self.num_ins} input levels, got {len(feats)}")
        for level, (x, c) in enumerate(zip(feats, self.in_channels, strict=True)):
            if x.ndim != 4 or x.shape[1] != c:
                raise ValueError(
                    f"FPN input level {level} must be (N, {c}, H, W), got {tuple(x.shape)}"
                )
        laterals = [conv(x) for conv, x in zip(self.lateral_convs, feats, strict=True)]
        for i in range(self.num_ins - 1, 0, -1):
            finer = laterals[i - 1]
            laterals[i - 1] = finer + F.interpolate(
                laterals[i], size=finer.shape[-2:], mode="nearest"
            )
        outs = [conv(lat) for conv, lat in zip(self.fpn_convs, laterals, strict=False)]
        for k, conv in enumerate(self.extra_convs):
            source = outs[-1]
            if k > 0 and self.cfg.relu_before_extra_convs:
                source = F.relu(source)
            outs.append(conv(source))
        return tuple(outs)
