"""BEV grid, ego-motion alignment, pillar projection, TSA / SCA and the camera BEV network."""

from __future__ import annotations

import math

import pytest
import torch

from learned.perception.bev_encoder import BEVEncoder, BEVEncoderConfig
from learned.perception.bev_grid import (
    BEVGridConfig,
    align_previous_bev,
    bev_cell_centres,
    bev_normalised_centres,
    bev_pillar_points,
    xy_to_normalised,
)
from learned.perception.camera_bev import CameraBEV, CameraBEVConfig
from learned.perception.deformable_attention import MSDeformAttnConfig, ms_deform_attn
from learned.perception.fpn import FPNConfig
from learned.perception.resnet import ResNetConfig
from learned.perception.spatial_cross_attention import SpatialCrossAttention, project_pillars
from learned.perception.temporal_self_attention import TemporalSelfAttention

IMAGE_HW = (40, 72)  # [px] deliberately not a multiple of the stride: padded to (64, 96)
FOCAL_PX = 30.0


def _translation(dx: float, dy: float) -> torch.Tensor:
    t = torch.eye(4)
    t[0, 3], t[1, 3] = dx, dy
    return t


def _yaw(theta: float) -> torch.Tensor:
    t = torch.eye(4)
    c, s = math.cos(theta), math.sin(theta)
    t[:2, :2] = torch.tensor([[c, -s], [s, c]])
    return t


def ring_cameras(num_cams: int, image_hw: tuple[int, int] = IMAGE_HW) -> torch.Tensor:
    """(N, 4, 4) lidar2img of N pinhole cameras at the LiDAR origin, camera n looking along
    yaw n * 2 pi / N from straight ahead (+y), clockwise; principal point at the centre."""
    h, w = image_hw
    k = torch.tensor([[FOCAL_PX, 0, w / 2, 0], [0, FOCAL_PX, h / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    mats = []
    for n in range(num_cams):
        a = n * 2 * math.pi / num_cams
        forward = torch.tensor([math.sin(a), math.cos(a), 0.0])
        right = torch.tensor([math.cos(a), -math.sin(a), 0.0])
        down = torch.tensor([0.0, 0.0, -1.0])
        cam_from_lidar = torch.eye(4)
        cam_from_lidar[:3, :3] = torch.stack([right, down, forward])
        mats.append(k @ cam_from_lidar)
    return torch.stack(mats)


def tiny_cfg(ego_status: bool = False, history_grad: bool = False) -> CameraBEVConfig:
    grid = BEVGridConfig(bev_h=10, bev_w=6, pillar_z_m=(-1.5, 0.5))
    bev = BEVEncoderConfig(
        grid=grid,
        embed_dims=16,
        num_layers=1,
        num_heads=2,
        tsa_points=2,
        sca_points=2,
        ffn_dims=32,
        dropout=0.0,
        num_cams=3,
        num_levels=2,
        ego_status_in_bev=ego_status,
    )
    return CameraBEVConfig(
        backbone=ResNetConfig(depth=18, base_width=8, out_stages=(2, 3)),
        fpn=FPNConfig(out_channels=16, num_outs=2),
        bev=bev,
        pad_divisor=32,
        history_grad=history_grad,
    )


def queue_inputs(b: int, t: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    n = 3
    to_current = torch.stack([_translation(0.0, -1.5 * (t - 1 - k)) for k in range(t)])
    return {
        "images": torch.randn(b, t, n, 3, *IMAGE_HW, generator=g),
        "lidar2img": ring_cameras(n)[None, None].expand(b, t, n, 4, 4).clone(),
        "queue_to_current": to_current[None].expand(b, t, 4, 4).clone(),
        "queue_valid": torch.ones(b, t, dtype=torch.bool),
        "can_bus": torch.randn(b, 18, generator=g),
    }


# ----------------------------------------------------------------------------- grid


def test_cell_centres_of_a_two_by_four_grid() -> None:
    grid = BEVGridConfig(x_range_m=(-2.0, 2.0), y_range_m=(-1.0, 1.0), bev_h=2, bev_w=4)
    xy = bev_cell_centres(grid)
    expected = [[x, y] for y in (-0.5, 0.5) for x in (-1.5, -0.5, 0.5, 1.5)]
    assert torch.allclose(xy, torch.tensor(expected))
    assert torch.allclose(xy_to_normalised(xy, grid), bev_normalised_centres(grid))
    pillars = bev_pillar_points(grid)
    assert pillars.shape == (8, 4, 3) and torch.allclose(pillars[3, :, :2], xy[3].expand(4, 2))


def test_alignment_identity_keeps_the_map() -> None:
    grid = BEVGridConfig(bev_h=8, bev_w=5)
    prev = torch.randn(2, 3, 8, 5, dtype=torch.float64)
    out = align_previous_bev(prev, torch.eye(4, dtype=torch.float64).expand(2, 4, 4), grid)
    assert torch.allclose(out, prev, atol=1e-12)


def test_alignment_after_driving_one_cell_forward_shifts_one_row() -> None:
    grid = BEVGridConfig(x_range_m=(-2.0, 2.0), y_range_m=(-4.0, 4.0), bev_h=8, bev_w=4)
    prev = torch.randn(1, 2, 8, 4, dtype=torch.float64)
    # the ego moved 1 m (one row) forward: a previous-frame point is 1 m further back now
    current_from_prev = _translation(0.0, -1.0).to(torch.float64)[None]
    out = align_previous_bev(prev, current_from_prev, grid)
    assert torch.allclose(out[:, :, :-1], prev[:, :, 1:], atol=1e-12)
    assert torch.all(out[:, :, -1] == 0)  # ahead of the old grid: nothing seen


def test_alignment_after_a_half_turn_flips_the_map() -> None:
    grid = BEVGridConfig(x_range_m=(-3.0, 3.0), y_range_m=(-3.0, 3.0), bev_h=6, bev_w=6)
    prev = torch.randn(1, 1, 6, 6, dtype=torch.float64)
    out = align_previous_bev(prev, _yaw(math.pi).to(torch.float64)[None], grid)
    assert torch.allclose(out, prev.flip(-1, -2), atol=1e-9)


def test_alignment_rejects_a_map_of_another_grid() -> None:
    with pytest.raises(ValueError, match="prev_bev"):
        align_previous_bev(torch.zeros(1, 2, 3, 3), torch.eye(4)[None], BEVGridConfig(bev_h=4))


# ----------------------------------------------------------------------------- projection


def test_point_straight_ahead_projects_to_the_front_image_centre() -> None:
    cams = ring_cameras(4)[None]  # front, right, back, left
    points = torch.tensor([[[0.0, 10.0, 0.0]], [[0.0, -10.0, 0.0]], [[5.0, 10.0, 0.0]]])
    uv, hit = project_pillars(points, cams, IMAGE_HW)
    assert torch.allclose(uv[0, 0, 0, 0], torch.tensor([0.5, 0.5]))
    assert hit[0, :, 0, 0].tolist() == [True, False, False, False]
    assert hit[0, :, 1, 0].tolist() == [False, False, True, False]  # behind: the back camera
    # 5 m right at 10 m ahead: u = 36 + 30 * 0.5 = 51 px, inside the front image
    assert torch.allclose(uv[0, 0, 2, 0, 0], torch.tensor(51.0 / 72.0))
    canvas_uv, canvas_hit = project_pillars(points, cams, IMAGE_HW, canvas_hw=(64, 96))
    assert torch.allclose(canvas_uv[0, 0, 0, 0], torch.tensor([36.0 / 96.0, 20.0 / 64.0]))
    assert torch.equal(canvas_hit, hit)  # padding is not image: the hits do not change


# ----------------------------------------------------------------------------- attention


def _naive_sca(sca: SpatialCrossAttention, query, value, shapes, uv, hit) -> torch.Tensor:
    """Every camera attends with every query; unseen (camera, query) pairs are zeroed."""
    att, heads = sca.attention, sca.cfg.num_heads
    b, _, c = query.shape
    total = torch.zeros_like(query)
    for n in range(value.shape[1]):
        v = att.value_proj(value[:, n]).view(b, -1, heads, c // heads)
        loc, w = att.sampling(query, uv[:, n], shapes, z_anchors=True)
        out = ms_deform_attn(v, shapes, loc, w)
        total = total + out * hit[:, n].any(-1)[..., None]
    count = hit.any(-1).sum(1).clamp(min=1)[..., None]
    return query + att.output_proj(total / count)


def test_rebatched_spatial_cross_attention_equals_the_naive_sum() -> None:
    torch.manual_seed(0)
    cfg = MSDeformAttnConfig(embed_dims=8, num_heads=2, num_levels=2, num_points=4, dropout=0.0)
    sca = SpatialCrossAttention(cfg).double()
    shapes = [(4, 6), (2, 3)]
    b, n, q, z = 2, 3, 7, 2
    query = torch.randn(b, q, 8, dtype=torch.float64)
    value = torch.randn(b, n, 24 + 6, 8, dtype=torch.float64)
    uv = torch.rand(b, n, q, z, 2, dtype=torch.float64)
    hit = torch.rand(b, n, q, z) > 0.5
    hit[0, :, 0] = False  # query 0 of sample 0: no camera sees it
    out = sca(query, value, shapes, uv, hit)
    assert torch.allclose(out, _naive_sca(sca, query, value, shapes, uv, hit), atol=1e-12)
    bias_only = query[0, 0] + sca.attention.output_proj.bias
    assert torch.allclose(out[0, 0], bias_only, atol=1e-12)


def test_temporal_attention_without_previous_bev_reads_the_queries() -> None:
    torch.manual_seed(0)
    tsa = TemporalSelfAttention(MSDeformAttnConfig(8, 2, 1, 2, 0.0)).double()
    grid = BEVGridConfig(bev_h=4, bev_w=3)
    ref = bev_normalised_centres(grid, dtype=torch.float64)
    query = torch.randn(2, 12, 8, dtype=torch.float64)
    prev = torch.randn(2, 12, 8, dtype=torch.float64)
    alone = tsa(query, None, ref, (4, 3))
    assert torch.allclose(alone, tsa(query, query, ref, (4, 3)))
    mixed = tsa(query, prev, ref, (4, 3), prev_valid=torch.tensor([True, False]))
    assert torch.allclose(mixed[1], alone[1]) and not torch.allclose(mixed[0], alone[0])


def test_temporal_attention_needs_one_level() -> None:
    with pytest.raises(ValueError, match="num_levels 1"):
        TemporalSelfAttention(MSDeformAttnConfig(8, 2, 2, 2, 0.0))


# ----------------------------------------------------------------------------- network


@pytest.mark.parametrize("batch", [1, 3])
def test_camera_bev_shapes_and_gradients(batch: int) -> None:
    torch.manual_seed(0)
    cfg = tiny_cfg()
    model = CameraBEV(cfg)
    inputs = queue_inputs(batch, 2)
    out = model(**inputs)
    assert out.bev.shape == (batch, 60, 16)
    assert out.as_map().shape == (batch, 16, 10, 6)
    assert torch.isfinite(out.bev).all()
    out.bev.square().mean().backward()
    missing = [name for name, p in model.named_parameters() if p.grad is None]
    assert not missing, f"no gradient reaches {missing}"
    assert all(torch.isfinite(p.grad).all() for p in model.parameters())


def test_history_frames_get_no_gradient_unless_asked() -> None:
    for history_grad in (False, True):
        torch.manual_seed(0)
        model = CameraBEV(tiny_cfg(history_grad=history_grad))
        inputs = queue_inputs(1, 2)
        images = inputs["images"].requires_grad_(True)
        model(**inputs).bev.sum().backward()
        assert images.grad is not None
        assert images.grad[:, 1].abs().sum() > 0
        assert (images.grad[:, 0].abs().sum() > 0) == history_grad


def test_previous_frame_changes_the_bev_and_an_invalid_one_does_not() -> None:
    torch.manual_seed(0)
    model = CameraBEV(tiny_cfg()).eval()
    inputs = queue_inputs(2, 2)
    with torch.no_grad():
        current_only = model(**{k: v[:, -1:] if v.ndim > 2 else v for k, v in inputs.items()})
        with_history = model(**inputs)
        inputs["queue_valid"][1, 0] = False  # sample 1 has no previous frame
        masked = model(**inputs)
    assert not torch.allclose(with_history.bev[0], current_only.bev[0])
    assert torch.allclose(masked.bev[1], current_only.bev[1], atol=1e-6)
    assert torch.allclose(masked.bev[0], with_history.bev[0])


def test_ego_status_reaches_the_bev_only_when_switched_on() -> None:
    for switch in (False, True):
        torch.manual_seed(0)
        model = CameraBEV(tiny_cfg(ego_status=switch)).eval()
        inputs = queue_inputs(1, 1)
        with torch.no_grad():
            a = model(**inputs).bev
            inputs["can_bus"] = inputs["can_bus"] + 3.0
            b = model(**inputs).bev
        assert torch.allclose(a, b) != switch


def test_encoder_without_can_bus_refuses_when_ego_status_is_on() -> None:
    cfg = tiny_cfg(ego_status=True)
    encoder = BEVEncoder(cfg.bev)
    feats = [torch.zeros(1, 3, 16, 2, 3), torch.zeros(1, 3, 16, 1, 2)]
    with pytest.raises(ValueError, match="can_bus"):
        encoder(feats, ring_cameras(3)[None], IMAGE_HW)


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: BEVGridConfig(x_range_m=(1.0, -1.0)), "x_range_m"),
        (lambda: BEVEncoderConfig(embed_dims=30, num_heads=4), "num_heads"),
        (lambda: BEVEncoderConfig(sca_points=6), "sca_points"),
        (lambda: CameraBEVConfig(fpn=FPNConfig(out_channels=128)), "fpn.out_channels"),
        (lambda: CameraBEVConfig(pad_divisor=48), "pad_divisor"),
    ],
)
def test_invalid_configs_name_the_field(make, field: str) -> None:
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()
