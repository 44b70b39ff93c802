"""Oracle perception: the GT raster by hand, token shapes, padding, gradients."""

from __future__ import annotations

import math

import pytest
import torch

from learned.perception.bev_grid import BEVGridConfig
from learned.perception.oracle_scene import OracleScene, OracleSceneConfig, rasterise_scene
from ppad_opt.types import DetectionClass, MapClass
from tests.learned.synthetic_batch import synthetic_batch

# 1 m cells over x in [-3, 3], y in [-4, 4]: cell (i, j) centre (j - 2.5, i - 3.5)
GRID = BEVGridConfig(x_range_m=(-3.0, 3.0), y_range_m=(-4.0, 4.0), bev_h=8, bev_w=6)


def divider_along_y_at_x0_and_car_ahead(b: int = 1):
    points = torch.zeros(b, 2, 3, 2)
    points[:, 0, :, 1] = torch.tensor([-4.0, 0.0, 4.0])  # x = 0, y from -4 to 4
    center = torch.zeros(b, 2, 3)
    center[:, 0, :2] = torch.tensor([1.5, 2.5])  # a 1 m x 1 m box around cell (6, 4)
    size = torch.ones(b, 2, 3)
    return synthetic_batch(
        b=b, a=2, m=2, n=3,
        map_points=points,
        map_label=torch.tensor([[int(MapClass.DIVIDER), -1]] * b),
        map_valid=torch.tensor([[True, False]] * b),
        agent_center=center,
        agent_size_wlh=size,
        agent_label=torch.tensor([[int(DetectionClass.CAR), -1]] * b),
        agent_valid=torch.tensor([[True, False]] * b),
    )  # fmt: skip


def test_raster_of_a_divider_and_a_car_by_hand() -> None:
    raster = rasterise_scene(divider_along_y_at_x0_and_car_ahead(), GRID)
    assert raster.shape == (1, 4, 8, 6)
    divider = raster[0, int(MapClass.DIVIDER)]
    # cell centres at |x| = 0.5 m from the line: 1 - 0.5 / 1 = 0.5; at 1.5 m: 0
    assert torch.allclose(divider[:, 2], torch.full((8,), 0.5))
    assert torch.allclose(divider[:, 3], torch.full((8,), 0.5))
    assert torch.all(divider[:, [0, 1, 4, 5]] == 0)
    assert torch.all(raster[0, int(MapClass.BOUNDARY)] == 0)  # no such element
    occupancy = raster[0, -1]
    assert occupancy[6, 4] == 1 and occupancy.sum() == 1


def test_a_rotated_car_covers_the_cells_of_its_rotated_box() -> None:
    batch = divider_along_y_at_x0_and_car_ahead()
    center = torch.zeros(1, 2, 3)
    center[0, 0, :2] = torch.tensor([0.5, 0.5])
    size = torch.ones(1, 2, 3)
    size[0, 0] = torch.tensor([0.9, 2.9, 1.5])  # w, l: the length along the yaw
    for yaw, cells in ((0.0, {(4, 2), (4, 3), (4, 4)}), (math.pi / 2, {(3, 3), (4, 3), (5, 3)})):
        b = synthetic_batch(
            b=1, a=2, m=2, n=3, map_points=batch.map_points, map_label=batch.map_label,
            map_valid=batch.map_valid, agent_center=center, agent_size_wlh=size,
            agent_yaw=torch.tensor([[yaw, 0.0]]), agent_label=batch.agent_label,
            agent_valid=batch.agent_valid,
        )  # fmt: skip
        occ = rasterise_scene(b, GRID)[0, -1]
        assert {tuple(ij) for ij in occ.nonzero().tolist()} == cells


@pytest.mark.parametrize("b", [1, 3])
def test_tokens_shapes_padding_and_gradients(b: int) -> None:
    torch.manual_seed(0)
    model = OracleScene(OracleSceneConfig(embed_dims=16, hidden_dims=8), GRID, num_map_points=3)
    tokens = model(divider_along_y_at_x0_and_car_ahead(b))
    assert tokens.agent_queries.shape == (b, 2, 16) and tokens.map_queries.shape == (b, 2, 16)
    assert tokens.bev.shape == (b, 48, 16)
    assert tokens.agent_valid[:, 1].logical_not().all() and tokens.map_valid[:, 0].all()
    loss = tokens.agent_queries.sum() + tokens.map_queries.sum() + tokens.bev.square().sum()
    loss.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.parameters())


def test_padding_content_does_not_change_the_tokens_of_real_elements() -> None:
    torch.manual_seed(0)
    model = OracleScene(OracleSceneConfig(embed_dims=8, hidden_dims=8), GRID, num_map_points=3)
    batch = divider_along_y_at_x0_and_car_ahead()
    ref = model(batch)
    noisy = synthetic_batch(
        b=1, a=2, m=2, n=3, map_points=batch.map_points + torch.tensor([0.0, 0.0])
        .expand_as(batch.map_points).clone().index_fill_(1, torch.tensor([1]), 7.0),
        map_label=batch.map_label, map_valid=batch.map_valid, agent_center=batch.agent_center,
        agent_size_wlh=batch.agent_size_wlh, agent_label=batch.agent_label,
        agent_valid=batch.agent_valid,
    )  # fmt: skip
    out = model(noisy)
    assert torch.allclose(out.map_queries[:, 0], ref.map_queries[:, 0])
    assert torch.allclose(out.map_queries[:, 1], ref.map_queries[:, 1])  # padding is zeroed
    assert torch.allclose(out.bev, ref.bev)


def test_a_map_with_another_point_count_is_refused() -> None:
    model = OracleScene(OracleSceneConfig(embed_dims=8, hidden_dims=8), GRID, num_map_points=20)
    with pytest.raises(ValueError, match="map_points"):
        model(divider_along_y_at_x0_and_car_ahead())
