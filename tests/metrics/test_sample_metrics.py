"""`evaluate_sample`: the oracle, constant offsets, partial futures and bad plans."""

import numpy as np
import pytest

from ppad_opt.metrics import (
    DETECTORS,
    MetricsConfig,
    PlanError,
    PlanningAccumulator,
    evaluate_sample,
    sample_row,
)
from ppad_opt.metrics.l2 import per_step_l2
from tests.metrics.records import (
    Agent,
    T,
    empty_road,
    make_record,
    pedestrian_ahead,
    road_between_curbs,
    stopped_car_10m_ahead,
)

CFG = MetricsConfig()
SCENES = (empty_road, stopped_car_10m_ahead, pedestrian_ahead, road_between_curbs)


def test_per_step_l2_is_the_euclidean_distance_and_zero_where_masked():
    plan = np.array([[3.0, 4.0], [0.0, 0.0]])
    assert per_step_l2(plan, np.zeros((2, 2)), np.array([True, False])).tolist() == [5.0, 0.0]


@pytest.mark.parametrize("scene", SCENES, ids=lambda s: s.__name__)
def test_the_gt_plan_scores_zero_everywhere(scene):
    record = scene()
    m = evaluate_sample(record, record.ego_future.xy, CFG)
    assert (m.l2_m == 0).all() and m.valid.all() and m.fut_valid
    for det in DETECTORS:
        assert not m.collision[det].any() and not m.gt_collision[det].any()
    assert not m.curb.any() and not m.gt_curb.any()
    acc = PlanningAccumulator(CFG)
    acc.add(m)
    res = acc.result()
    for conv in res.conventions.values():
        assert conv.samples == 1
        assert all(v == 0 for v in conv.l2.values())
        assert all(v == 0 for d in DETECTORS for v in conv.collision[d].values())
        assert all(v == 0 for v in conv.curb.values())


@pytest.mark.parametrize("offset", [(1.0, 0.0), (0.0, -1.0), (0.6, 0.8)])
def test_a_constant_one_metre_offset_gives_l2_exactly_one(offset):
    record = empty_road()
    m = evaluate_sample(record, record.ego_future.xy + np.array(offset), CFG)
    assert np.allclose(m.l2_m, 1.0, rtol=0, atol=1e-12)
    acc = PlanningAccumulator(CFG)
    acc.add(m)
    for conv in ("stp3", "uniad"):
        l2 = acc.result().conventions[conv].l2
        assert l2 == pytest.approx({"1s": 1.0, "2s": 1.0, "3s": 1.0, "avg": 1.0}, abs=1e-12)


def test_a_partial_future_is_masked_per_step():
    valid = np.array([1, 1, 1, 0, 0, 0], bool)
    record = make_record(ego_future_valid=valid, agents=[Agent(xy=(0.0, 40.0))])
    plan = record.ego_future.xy + np.array([0.0, 2.0])
    plan[3:] = [0.0, 40.0]  # far off, into the car: must not count on the missing steps
    m = evaluate_sample(record, plan, CFG)
    assert not m.fut_valid and m.valid.tolist() == valid.tolist()
    assert m.l2_m.tolist() == [2.0, 2.0, 2.0, 0.0, 0.0, 0.0]
    assert m.collision["box"][3:].all()  # raw test; the aggregation masks it
    assert not any(m.gt_collision[d].any() for d in DETECTORS)


@pytest.mark.parametrize(
    ("plan", "message"),
    [
        (np.zeros((5, 2)), "shape (5, 2), expected (6, 2)"),
        (np.zeros((6, 3)), "shape (6, 3)"),
        (np.where(np.arange(12).reshape(6, 2) == 7, np.nan, 0.0), "not finite at step(s) [4]"),
        (np.full((6, 2), np.inf), "not finite"),
        ([["a", "b"]] * 6, "not numeric"),
    ],
)
def test_bad_plans_raise_naming_the_sample_and_the_problem(plan, message):
    with pytest.raises(PlanError, match="sample empty_road") as err:
        evaluate_sample(empty_road(), plan, CFG)
    assert message in str(err.value)


def test_sample_row_flattens_every_step():
    m = evaluate_sample(
        stopped_car_10m_ahead(), np.column_stack([np.zeros(T), 2.0 * np.arange(1, 7)]), CFG
    )
    row = sample_row(m)
    assert row["sample_token"] == "stopped_car_10m_ahead" and row["fut_valid"] == 1
    assert [row[f"col_box_{k}"] for k in range(1, 7)] == [0, 0, 1, 1, 1, 1]
    assert row["l2_6"] == pytest.approx(12.0)
