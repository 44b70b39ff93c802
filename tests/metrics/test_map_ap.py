"""MapTR-style map AP on scenes small enough to work out by hand.

Every scene is one sample with straight dividers 10 m long along y, unless it says otherwise;
resampled to 100 points, a copy shifted sideways by d has Chamfer distance exactly d (each
point's nearest neighbour is its own shifted copy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppad_opt.metrics.map_ap import (
    MapAPAccumulator,
    MapAPConfig,
    average_precision,
    chamfer_distance,
    chamfer_matrix,
    resample_polyline,
)
from ppad_opt.types import MapClass

DIVIDER, CROSSING, BOUNDARY = (
    int(MapClass.DIVIDER),
    int(MapClass.PED_CROSSING),
    int(MapClass.BOUNDARY),
)


def divider_at(x: float, points: int = 2) -> np.ndarray:
    """(points, 2) a 10 m divider along y at lateral offset x [m]."""
    return np.stack([np.full(points, x), np.linspace(0.0, 10.0, points)], axis=-1)


def scene_ap(
    preds: list[tuple[float, float, int]], gts: list[tuple[float, int]]
) -> dict[str, tuple[float, ...]]:
    """AP per class at 0.5 / 1.0 / 1.5 m; preds (x, score, label), gts (x, label)."""
    acc = MapAPAccumulator()
    acc.add(
        np.stack([divider_at(x) for x, _, _ in preds]).reshape(len(preds), 2, 2),
        np.array([c for _, _, c in preds], dtype=np.int64),
        np.array([s for _, s, _ in preds]),
        np.stack([divider_at(x, 5) for x, _ in gts]).reshape(len(gts), 5, 2),
        np.array([c for _, c in gts], dtype=np.int64),
    )
    return acc.result().ap


def test_resample_polyline_l_shape_every_metre() -> None:
    """(0,0) -> (0,3) -> (4,3) is 7 m long: 8 points land on every metre of it."""
    out = resample_polyline(np.array([[0.0, 0.0], [0.0, 3.0], [4.0, 3.0]]), 8)
    want = [[0, 0], [0, 1], [0, 2], [0, 3], [1, 3], [2, 3], [3, 3], [4, 3]]
    np.testing.assert_allclose(out, want, atol=1e-12)


def test_resample_polyline_of_zero_length_repeats_the_point() -> None:
    out = resample_polyline(np.array([[1.0, 2.0], [1.0, 2.0]]), 4)
    np.testing.assert_array_equal(out, np.tile([1.0, 2.0], (4, 1)))
    with pytest.raises(ValueError, match="finite"):
        resample_polyline(np.array([[0.0, np.nan], [1.0, 1.0]]), 4)


def test_chamfer_distance_by_hand() -> None:
    """a = (0,0), (1,0); b = (0,1), (1,1), (2,1).
    a -> b: 1, 1 (mean 1); b -> a: 1, 1, sqrt(2) (mean (2 + sqrt 2) / 3);
    Chamfer = (1 + (2 + sqrt 2) / 3) / 2 = 1.0690."""
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]])
    want = (1.0 + (2.0 + math.sqrt(2.0)) / 3.0) / 2.0
    assert chamfer_distance(a, b) == pytest.approx(want, abs=1e-12)
    assert chamfer_distance(b, a) == pytest.approx(want, abs=1e-12)


def test_chamfer_matrix_equals_pairwise_and_skips_far_pairs() -> None:
    """Entries equal `chamfer_distance`; a pair whose boxes are > max_distance_m apart is inf
    (here a divider 20 m away with max 1.5 m), a near one is still computed."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 30, 2)), rng.normal(size=(3, 20, 2))
    want = [[chamfer_distance(x, y) for y in b] for x in a]
    np.testing.assert_allclose(chamfer_matrix(a, b), want, atol=1e-12)
    pair = chamfer_matrix(
        np.stack([divider_at(0.0, 5), divider_at(20.0, 5)]), divider_at(0.4, 5)[None], 1.5
    )
    assert pair[0, 0] == pytest.approx(0.4) and np.isinf(pair[1, 0])


def test_divider_shifted_sideways_by_0_7_m() -> None:
    """Chamfer 0.7 m: a false positive at 0.5 m (AP 0), a true positive at 1.0 and 1.5 m
    (AP 1); the class AP is 2/3 and so is the mean (the other classes have no GT)."""
    acc = MapAPAccumulator()
    acc.add(divider_at(0.7)[None], [DIVIDER], [0.9], divider_at(0.0, 7)[None], [DIVIDER])
    res = acc.result()
    assert res.ap["divider"] == pytest.approx((0.0, 1.0, 1.0))
    assert res.class_ap("divider") == pytest.approx(2 / 3)
    assert res.mean_ap == pytest.approx(2 / 3)
    assert math.isnan(res.class_ap("boundary")) and res.num_gt["boundary"] == 0


def test_false_positive_above_the_true_positive_halves_the_precision() -> None:
    """By score: FP (0.9), then TP (0.8). Recall 0, 1; precision 0, 1/2. The envelope is 1/2
    over the recall step 0 -> 1, so AP = 1 x 1/2 = 0.5 at every threshold."""
    ap = scene_ap([(6.0, 0.9, DIVIDER), (0.1, 0.8, DIVIDER)], [(0.0, DIVIDER)])
    assert ap["divider"] == pytest.approx((0.5, 0.5, 0.5))


def test_false_positive_below_the_true_positive_costs_nothing() -> None:
    """TP (0.9) first: recall reaches 1 at precision 1; the later FP only adds (1, 1/2),
    under the envelope, so AP = 1."""
    ap = scene_ap([(0.1, 0.9, DIVIDER), (6.0, 0.8, DIVIDER)], [(0.0, DIVIDER)])
    assert ap["divider"] == pytest.approx((1.0, 1.0, 1.0))


def test_prediction_whose_nearest_gt_is_taken_is_a_false_positive() -> None:
    """GT at x = 0 and 1.2. p1 (x 0.1, 0.9) takes GT 0. p2 (x 0.3, 0.8) is nearest GT 0 too
    (0.3 m), already taken, so it is a FP although GT 1.2 lies 0.9 m away (MapTR does not fall
    back to the next GT). At 1.0 m: recall 1/2, 1/2; precision 1, 1/2 -> AP 1/2 x 1 = 0.5."""
    ap = scene_ap([(0.1, 0.9, DIVIDER), (0.3, 0.8, DIVIDER)], [(0.0, DIVIDER), (1.2, DIVIDER)])
    assert ap["divider"][1] == pytest.approx(0.5)


def test_prediction_of_another_class_never_matches() -> None:
    """A boundary exactly on a divider: divider AP 0 (missed), boundary AP NaN (no GT)."""
    ap = scene_ap([(0.0, 0.9, BOUNDARY)], [(0.0, DIVIDER)])
    assert ap["divider"] == (0.0, 0.0, 0.0)
    assert all(math.isnan(v) for v in ap["boundary"])


def test_average_precision_voc_area_by_hand() -> None:
    """Recall 1/2, 1/2, 1 with precision 1, 1/2, 2/3: envelope 1 up to recall 1/2, then 2/3;
    AP = 1/2 x 1 + 1/2 x 2/3 = 5/6."""
    ap = average_precision(np.array([0.5, 0.5, 1.0]), np.array([1.0, 0.5, 2 / 3]))
    assert ap == pytest.approx(5 / 6)
    assert average_precision(np.zeros(0), np.zeros(0)) == 0.0


def test_two_samples_merged_equal_one_pass() -> None:
    """Accumulating sample by sample in two accumulators and merging changes nothing; a
    crossing and a boundary of 4-point polylines score AP 1 on their own copies."""
    rng = np.random.default_rng(0)
    samples = []
    for _ in range(2):
        gt = rng.normal(size=(3, 4, 2)) * 5
        pred = gt + rng.normal(size=gt.shape) * 0.3
        samples.append((pred, np.array([DIVIDER, CROSSING, BOUNDARY]), rng.uniform(size=3), gt))
    one, a, b = MapAPAccumulator(), MapAPAccumulator(), MapAPAccumulator()
    for k, (pred, labels, scores, gt) in enumerate(samples):
        one.add(pred, labels, scores, gt, labels)
        (a if k == 0 else b).add(pred, labels, scores, gt, labels)
    a.merge(b)
    assert a.result() == one.result()
    exact = MapAPAccumulator()
    exact.add(samples[0][3], samples[0][1], np.ones(3), samples[0][3], samples[0][1])
    assert exact.result().mean_ap == pytest.approx(1.0)


def test_bad_labels_and_config_are_refused() -> None:
    acc = MapAPAccumulator()
    with pytest.raises(ValueError, match="label 3"):
        acc.add(divider_at(0.0)[None], [3], [1.0], divider_at(0.0)[None], [DIVIDER])
    with pytest.raises(ValueError, match="thresholds_m"):
        MapAPConfig(thresholds_m=(0.5, -1.0))
    with pytest.raises(ValueError, match="num_points"):
        MapAPConfig(num_points=1)
