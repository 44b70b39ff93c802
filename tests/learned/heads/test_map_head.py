"""Map head: hierarchical query shapes, map queries as the per-instance mean, points inside
the grid, per-sample independence, gradients of every parameter from the map loss, and
config validation."""

from __future__ import annotations

from typing import Any

import pytest
import torch

from learned.heads.map_head import MapHead, MapHeadConfig, MapOutput
from learned.heads.map_loss import map_loss
from learned.perception.bev_grid import BEVGridConfig
from ppad_opt.types import MapClass
from tests.learned.head_batch import make_batch

GRID = BEVGridConfig(x_range_m=(-15.0, 15.0), y_range_m=(-30.0, 30.0), bev_h=10, bev_w=6)
CFG = MapHeadConfig(
    embed_dims=16,
    num_vectors=4,
    num_points=5,
    num_layers=2,
    num_heads=2,
    num_deform_points=2,
    ffn_dims=32,
)
DIVIDER = torch.stack([torch.full((5,), 2.0), torch.linspace(-20.0, 20.0, 5)], dim=-1)
CROSSING = torch.tensor([[-4.0, 8.0], [4.0, 8.0], [4.0, 5.0], [-4.0, 5.0], [-4.0, 8.0]])


def _head(seed: int = 0) -> MapHead:
    torch.manual_seed(seed)
    return MapHead(CFG, GRID)


@pytest.mark.parametrize("b", [1, 3])
def test_shapes_and_map_queries_are_instance_means(b: int):
    out = _head()(torch.randn(b, GRID.num_cells, CFG.embed_dims))
    nv, np_, c, layers = CFG.num_vectors, CFG.num_points, CFG.embed_dims, CFG.num_layers
    assert out.queries.shape == (b, nv, c) and out.point_queries.shape == (b, nv, np_, c)
    assert out.logits.shape == (layers, b, nv, CFG.num_classes)
    assert out.points.shape == (layers, b, nv, np_, 2)
    torch.testing.assert_close(out.queries, out.point_queries.mean(2))
    xy = out.points_xy
    assert xy.shape == (b, nv, np_, 2)
    assert ((xy[..., 0] > -15) & (xy[..., 0] < 15) & (xy[..., 1] > -30) & (xy[..., 1] < 30)).all()
    assert out.scores.shape == (b, nv) and ((out.scores > 0) & (out.scores < 1)).all()


def test_samples_are_decoded_independently():
    head = _head().eval()
    bev = torch.randn(3, GRID.num_cells, CFG.embed_dims)
    whole, last = head(bev), head(bev[2:])
    torch.testing.assert_close(whole.points[:, 2:], last.points, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(whole.logits[:, 2:], last.logits, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("b", [1, 3])
def test_every_parameter_gets_a_finite_gradient_from_the_loss(b: int):
    head = _head()
    maps = [[(DIVIDER, MapClass.DIVIDER), (CROSSING, MapClass.PED_CROSSING)]] + [
        [(DIVIDER, MapClass.BOUNDARY)]
    ] * (b - 1)
    batch = make_batch(maps=maps, batch_size=b)
    terms, match = map_loss(head(torch.randn(b, GRID.num_cells, CFG.embed_dims)), batch, grid=GRID)
    assert set(terms) == {f"map_{n}{s}" for n in ("cls", "pts", "dir") for s in ("", "_d0")}
    assert match.num_matched == b + 1
    torch.stack(list(terms.values())).sum().backward()
    for name, p in head.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_a_bev_of_the_wrong_width_is_refused():
    with pytest.raises(ValueError, match="bev"):
        _head()(torch.randn(1, GRID.num_cells, CFG.embed_dims + 1))


def test_an_output_with_inconsistent_shapes_is_refused():
    with pytest.raises(ValueError, match="points"):
        MapOutput(
            torch.zeros(1, 4, 8),
            torch.zeros(1, 4, 5, 8),
            torch.zeros(2, 1, 4, 3),
            torch.zeros(2, 1, 3, 5, 2),
        )


@pytest.mark.parametrize(
    ("field", "value"),
    [("num_vectors", 0), ("num_points", 1), ("num_layers", 0), ("num_deform_points", 0),
     ("embed_dims", 12), ("dropout", -0.1)],
)  # fmt: skip
def test_invalid_configs_name_the_field(field: str, value: Any):
    with pytest.raises(ValueError, match=field):
        MapHeadConfig(**{field: value})
