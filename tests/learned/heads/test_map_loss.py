"""Map loss: the GT orderings against brute force, permutation invariance (a reversed
polyline, a shifted or reversed crossing polygon cost nothing), exact point and direction
terms, resampled predictions, padding, empty samples and config validation."""

from __future__ import annotations

import itertools

import pytest
import torch

from learned.heads.map_head import MapOutput
from learned.heads.map_loss import MapLossConfig, map_gt_permutations, map_loss, map_targets
from learned.perception.bev_grid import BEVGridConfig
from ppad_opt.types import MapClass
from tests.learned.head_batch import make_batch

GRID = BEVGridConfig(x_range_m=(-15.0, 15.0), y_range_m=(-30.0, 30.0), bev_h=10, bev_w=6)
K, NV, N = 3, 4, 5
DIVIDER = torch.stack([torch.full((N,), 2.0), torch.linspace(-20.0, 20.0, N)], dim=-1)
CROSSING = torch.tensor([[-4.0, 8.0], [4.0, 8.0], [4.0, 5.0], [-4.0, 5.0], [-4.0, 8.0]])


def _orderings_as_tuples(points: torch.Tensor, labels: torch.Tensor) -> set[tuple]:
    orderings, valid = map_gt_permutations(points, labels)
    return {tuple(map(tuple, o.tolist())) for o in orderings[0][valid[0]]}


def _brute_force(vertices: list[tuple[float, float]], closed: bool) -> set[tuple]:
    """Every ordering of the distinct vertices that keeps the element's adjacencies."""
    m = len(vertices)

    def adjacent(i: int, j: int) -> bool:
        return abs(i - j) == 1 or (closed and abs(i - j) == m - 1)

    out = set()
    for perm in itertools.permutations(range(m)):
        pairs = list(itertools.pairwise(perm)) + ([(perm[-1], perm[0])] if closed else [])
        if all(adjacent(i, j) for i, j in pairs):
            seq = [vertices[i] for i in perm] + ([vertices[perm[0]]] if closed else [])
            out.add(tuple(seq))
    return out


def test_orderings_of_a_polygon_and_a_polyline_equal_brute_force():
    ring = [(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)]
    closed = torch.tensor([[*ring, ring[0]]])
    got = _orderings_as_tuples(closed, torch.tensor([int(MapClass.PED_CROSSING)]))
    assert got == _brute_force(ring, closed=True) and len(got) == 2 * len(ring)
    line = [(0.0, 0.0), (1.0, 0.0), (3.0, 1.0), (4.0, 3.0)]
    got = _orderings_as_tuples(torch.tensor([line]), torch.tensor([int(MapClass.DIVIDER)]))
    assert got == _brute_force(line, closed=False) and len(got) == 2


def test_mixed_elements_pad_the_polyline_orderings_and_keep_the_original_first():
    points = torch.stack([DIVIDER, CROSSING])
    orderings, valid = map_gt_permutations(points, torch.tensor([0, 1]))
    assert orderings.shape == (2, 2 * (N - 1), N, 2)
    assert valid.sum(1).tolist() == [2, 2 * (N - 1)]
    torch.testing.assert_close(orderings[:, 0], points)
    torch.testing.assert_close(orderings[0, 1], DIVIDER.flip(0))
    only_crossings, valid = map_gt_permutations(points[:1], torch.tensor([0]), {1})
    assert only_crossings.shape[1] == 2 and valid.all()


def _output(batch, assignment: dict[int, torch.Tensor], num_points: int = N) -> MapOutput:
    """Sample 0: query q predicts assignment[q] (points [m]) with logit +30 at the class of
    the GT it copies (given by order: the q-th valid element) and -30 elsewhere; other
    queries sit in a corner with all logits -30."""
    t = map_targets(batch)
    points = torch.full((1, batch.batch_size, NV, num_points, 2), 14.0)
    logits = torch.full((1, batch.batch_size, NV, K), -30.0)
    for g, (q, pts) in enumerate(assignment.items()):
        points[0, 0, q] = pts
        logits[0, 0, q, t.labels[0][g]] = 30.0
    b = batch.batch_size
    return MapOutput(torch.zeros(b, NV, 8), torch.zeros(b, NV, num_points, 8), logits, points)


@pytest.mark.parametrize(
    "crossing_prediction",
    [CROSSING, torch.cat([CROSSING[2:4], CROSSING[:3]]), CROSSING.flip(0)],
    ids=["as-is", "shifted-by-2", "reversed"],
)
def test_a_reversed_polyline_and_a_re_ordered_polygon_cost_nothing(crossing_prediction):
    assert torch.equal(crossing_prediction[0], crossing_prediction[-1])
    batch = make_batch(maps=[[(DIVIDER, MapClass.DIVIDER), (CROSSING, MapClass.PED_CROSSING)]])
    out = _output(batch, {2: DIVIDER.flip(0), 0: crossing_prediction})
    terms, match = map_loss(out, batch, grid=GRID)
    pairs = dict(zip(match.pred_idx[0].tolist(), match.gt_idx[0].tolist(), strict=True))
    assert pairs == {2: 0, 0: 1}
    assert terms["map_pts"].item() == pytest.approx(0.0, abs=1e-6)
    assert terms["map_dir"].item() == pytest.approx(0.0, abs=1e-6)
    assert terms["map_cls"].item() < 1e-9


def test_an_offset_and_a_bend_cost_their_normalised_l1_and_direction_terms():
    batch = make_batch(maps=[[(DIVIDER, MapClass.DIVIDER)]])
    shifted = DIVIDER + torch.tensor([0.3, 0.0])  # 0.3 m = 0.01 of the 30 m x range
    bent = DIVIDER.clone()
    bent[-1, 0] += 10.0  # last segment (10 m along y) turned by 45 degrees
    cfg = MapLossConfig()
    terms, _ = map_loss(_output(batch, {1: shifted}), batch, cfg, grid=GRID)
    assert terms["map_pts"].item() == pytest.approx(cfg.pts_weight * N * 0.01, rel=1e-4)
    assert terms["map_dir"].item() == pytest.approx(0.0, abs=1e-6)
    terms, _ = map_loss(_output(batch, {1: bent}), batch, cfg, grid=GRID)
    assert terms["map_pts"].item() == pytest.approx(10.0 / 30.0, rel=1e-4)
    expected_dir = cfg.dir_weight * (1.0 - 2**-0.5)
    assert terms["map_dir"].item() == pytest.approx(expected_dir, rel=1e-4)


def test_predictions_with_fewer_points_are_resampled_to_the_gt():
    batch = make_batch(maps=[[(DIVIDER, MapClass.DIVIDER)]])
    three = DIVIDER[[0, 2, 4]]  # the same straight line with 3 points
    terms, match = map_loss(_output(batch, {3: three}, num_points=3), batch, grid=GRID)
    assert match.pred_idx[0].tolist() == [3]
    assert terms["map_pts"].item() == pytest.approx(0.0, abs=1e-6)


def test_padding_is_never_a_target():
    batch = make_batch(maps=[[(DIVIDER, MapClass.DIVIDER)]], max_map=3)
    batch.map_label[0, 1] = int(MapClass.BOUNDARY)  # real class, map_valid False
    batch.map_points[0, 1] = CROSSING
    batch.map_valid[0, 2] = True  # valid but label -1
    t = map_targets(batch)
    assert t.num_targets == 1 and t.map_index[0].tolist() == [0]
    _, match = map_loss(_output(batch, {1: DIVIDER}), batch, grid=GRID)
    assert match.gt_idx[0].tolist() == [0]


def test_samples_without_gt_give_finite_losses_and_gradients():
    batch = make_batch(maps=[[], [(CROSSING, MapClass.PED_CROSSING)]])
    logits = torch.randn(2, 2, NV, K, requires_grad=True)
    points = (torch.rand(2, 2, NV, N, 2) * 20 - 10).requires_grad_()
    out = MapOutput(torch.zeros(2, NV, 8), torch.zeros(2, NV, N, 8), logits, points)
    terms, match = map_loss(out, batch, grid=GRID)
    assert match.pred_idx[0].numel() == 0 and match.pred_idx[1].numel() == 1
    total = torch.stack(list(terms.values())).sum()
    total.backward()
    assert points.grad is not None and torch.isfinite(points.grad).all()
    assert torch.isfinite(total)
    empty = make_batch(maps=[[]])
    out = MapOutput(torch.zeros(1, NV, 8), torch.zeros(1, NV, N, 8), logits[:, :1], points[:, :1])
    terms, match = map_loss(out, empty, grid=GRID)
    assert match.num_matched == 0 and terms["map_pts"].item() == 0.0
    assert all(torch.isfinite(v) for v in terms.values())


@pytest.mark.parametrize(("field", "value"), [("dir_weight", -1.0), ("alpha", -0.1)])
def test_invalid_loss_configs_name_the_field(field: str, value: float):
    with pytest.raises(ValueError, match=field):
        MapLossConfig(**{field: value})
