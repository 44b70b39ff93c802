"""`CameraBEV`: multi-camera images of a temporal queue -> the current frame's BEV features.

Per frame: the N images are padded at the bottom/right to a multiple of `pad_divisor` (mmdet's
`PadMultiViewImage`, so every feature map covers the canvas exactly and pixel coordinates map
to feature coordinates without rounding), go through the shared ResNet + FPN, and the BEV
encoder builds that frame's BEV with the previous frame's BEV aligned by ego motion
(`bev_grid.align_previous_bev`). Frames run oldest first; as in BEVFormer the previous frames
run in eval mode without gradients (`history_grad` False), only the current frame trains.
A queue frame marked invalid (the scene had no such frame) gives its successor no previous
BEV. The batch carries the current frame's CAN bus only, so with `ego_status_in_bev` every
frame of the queue gets the current one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from learned.perception.bev_encoder import BEVEncoder, BEVEncoderConfig
from learned.perception.bev_grid import BEVGridConfig, align_previous_bev
from learned.perception.fpn import FPN, FPNConfig
from learned.perception.resnet import ResNet, ResNetConfig
from ppad_opt.geometry import invert_rigid

__all__ = ["BEVFeatures", "CameraBEV", "CameraBEVConfig"]


@dataclass(frozen=True)
class CameraBEVConfig:
    """Defaults: VAD-base's sizes (ResNet-50 stages 2-4 with stage 1 and BN frozen, FPN to 4 levels
    of 256, the BEV encoder's defaults). backbone / fpn / bev: the parts (fpn.out_channels must
    equal bev.embed_dims and fpn.num_outs bev.num_levels); pad_divisor: [px] images are padded
    to a multiple of it (of the coarsest backbone stride; mmdet 32: FPN levels beyond the
    backbone's, made by stride-2 convs, then cover the canvas to within half a cell);
    history_grad: gradients through previous frames."""

    backbone: ResNetConfig = field(
        default_factory=lambda: ResNetConfig(
            depth=50, out_stages=(2, 3, 4), frozen_stages=1, norm_eval=True
        )
    )
    fpn: FPNConfig = field(default_factory=lambda: FPNConfig(out_channels=256, num_outs=4))
    bev: BEVEncoderConfig = field(default_factory=BEVEncoderConfig)
    pad_divisor: int = 32
    history_grad: bool = False

    def __post_init__(self) -> None:
        if self.fpn.out_channels != self.bev.embed_dims:
            raise ValueError(
                f"CameraBEVConfig: fpn.out_channels ({self.fpn.out_channels}) must equal "
                f"bev.embed_dims ({self.bev.embed_dims})"
            )
        if self.fpn.num_outs != self.bev.num_levels:
            raise ValueError(
                f"CameraBEVConfig: fpn.num_outs ({self.fpn.num_outs}) must equal "
                f"bev.num_levels ({self.bev.num_levels})"
            )
        coarsest = max(4 * 2 ** (s - 1) for s in self.backbone.out_stages)
        if self.pad_divisor < 1 or self.pad_divisor % coarsest:
            raise ValueError(
                f"CameraBEVConfig.pad_divisor ({self.pad_divisor}) must be a multiple of the "
                f"coarsest backbone stride ({coarsest})"
            )


@dataclass(frozen=True)
class BEVFeatures:
    """bev: (B, H W, C) the current frame's BEV, row-major (row i along y from y_min, column
    j along x from x_min, `bev_grid`); grid: its geometry."""

    bev: torch.Tensor
    grid: BEVGridConfig

    def as_map(self) -> torch.Tensor:
        """(B, C, H, W) view of `bev` for convolution / `grid_sample`."""
        b, _, c = self.bev.shape
        return self.bev.transpose(1, 2).reshape(b, c, self.grid.bev_h, self.grid.bev_w)


class CameraBEV(nn.Module):
    """Backbone + FPN + BEV encoder over a temporal queue (module docstring)."""

    def __init__(self, cfg: CameraBEVConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = ResNet(cfg.backbone)
        self.neck = FPN(self.backbone.out_channels, cfg.fpn)
        self.encoder = BEVEncoder(cfg.bev)

    def image_features(self, images: torch.Tensor) -> tuple[list[torch.Tensor], tuple[int, int]]:
        """images: (B, N, 3, H, W) normalised RGB -> (num_levels maps (B, N, C, H_l, W_l) of
        the padded canvas, canvas (H', W') [px])."""
        b, n, _, h, w = images.shape
        d = self.cfg.pad_divisor
        canvas = (-(-h // d) * d, -(-w // d) * d)
        flat = F.pad(images.flatten(0, 1), (0, canvas[1] - w, 0, canvas[0] - h))
        feats = self.neck(self.backbone(flat))
        return [f.view(b, n, *f.shape[1:]) for f in feats], canvas

    def frame_bev(
        self,
        images: torch.Tensor,
        lidar2img: torch.Tensor,
        prev_bev: torch.Tensor | None,
        prev_valid: torch.Tensor | None,
        can_bus: torch.Tensor | None,
    ) -> torch.Tensor:
        """One frame: images (B, N, 3, H, W), lidar2img (B, N, 4, 4), prev_bev (B, H W, C)
        aligned to this frame or None, prev_valid (B,) -> (B, H W, C)."""
        feats, canvas = self.image_features(images)
        hw = (int(images.shape[-2]), int(images.shape[-1]))
        return self.encoder(feats, lidar2img, hw, canvas, prev_bev, prev_valid, can_bus)

    def forward(
        self,
        images: torch.Tensor,
        lidar2img: torch.Tensor,
        queue_to_current: torch.Tensor,
        queue_valid: torch.Tensor,
        can_bus: torch.Tensor | None = None,
    ) -> BEVFeatures:
        """images: (B, T, N, 3, H, W) the queue, oldest first, current last; lidar2img:
        (B, T, N, 4, 4) each frame's planning frame -> pixels; queue_to_current: (B, T, 4, 4)
        each frame's planning frame -> the current one; queue_valid: (B, T) bool;
        can_bus: (B, 18). The `ppad_opt.data.batch.Batch` fields of the same names."""
        if images.ndim != 6:
            raise ValueError(f"images: expected (B, T, N, 3, H, W), got {tuple(images.shape)}")
        b, t = images.shape[:2]
        if t < 1:
            raise ValueError("images: the queue must hold at least the current frame (T >= 1)")
        if lidar2img.shape[:2] != (b, t) or queue_to_current.shape != (b, t, 4, 4):
            raise ValueError(
                f"lidar2img / queue_to_current: expected (B={b}, T={t}, ...), got "
                f"{tuple(lidar2img.shape)} / {tuple(queue_to_current.shape)}"
            )
        grid = self.cfg.bev.grid
        prev: torch.Tensor | None = None
        dtype = images.dtype
        to_current = queue_to_current.to(dtype)
        was_training = self.training
        for k in range(t):
            current = k == t - 1
            prev_valid = queue_valid[:, k - 1] if k > 0 else None
            if prev is not None:
                current_from_prev = invert_rigid(to_current[:, k]) @ to_current[:, k - 1]
                prev_map = BEVFeatures(prev, grid).as_map()
                aligned = align_previous_bev(prev_map, current_from_prev, grid)
                prev = aligned.flatten(2).transpose(1, 2)
            if current:
                self.train(was_training)
                bev = self.frame_bev(images[:, k], lidar2img[:, k], prev, prev_valid, can_bus)
            else:
                with torch.set_grad_enabled(self.cfg.history_grad and torch.is_grad_enabled()):
                    self.train(was_training and self.cfg.history_grad)
                    prev = self.frame_bev(images[:, k], lidar2img[:, k], prev, prev_valid, can_bus)
        self.train(was_training)
        return BEVFeatures(bev, grid)
