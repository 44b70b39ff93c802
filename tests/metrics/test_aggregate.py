"""`stp3` vs `uniad` aggregation on hand-made samples, GT floor, slices, merging."""

import json
import math

import numpy as np
import pytest

from ppad_opt.metrics import (
    DETECTORS,
    MetricsConfig,
    PlanningAccumulator,
    SampleMetrics,
    evaluate_sample,
)
from ppad_opt.types import Command
from tests.metrics.records import Agent, make_record

CFG = MetricsConfig()


def metrics(
    token: str,
    l2: list[float],
    col: list[int],
    gt_col: list[int],
    valid: list[int] | None = None,
    command: Command = Command.STRAIGHT,
    speed: float = 3.0,
    curb: list[int] | None = None,
) -> SampleMetrics:
    """SampleMetrics with the same per-step collisions in every detector."""
    v = np.ones(6, bool) if valid is None else np.array(valid, bool)
    c, g = np.array(col, bool), np.array(gt_col, bool)
    return SampleMetrics(
        sample_token=token,
        command=int(command),
        speed_mps=speed,
        fut_valid=bool(v.all()),
        valid=v,
        l2_m=np.array(l2, float),
        collision={d: c for d in DETECTORS},
        gt_collision={d: g for d in DETECTORS},
        curb=np.zeros(6, bool) if curb is None else np.array(curb, bool),
        gt_curb=np.zeros(6, bool),
    )


# A: complete future, L2 1..6 m, plan collides at steps 4-6, GT never.
# B: partial future (3 valid steps), L2 2 m on them; plan collides at steps 1-2, GT at step 2.
SAMPLE_A = metrics("A", [1, 2, 3, 4, 5, 6], [0, 0, 0, 1, 1, 1], [0] * 6)
SAMPLE_B = metrics(
    "B",
    [2, 2, 2, 0, 0, 0],
    [1, 1, 0, 0, 0, 0],
    [0, 1, 0, 0, 0, 0],
    valid=[1, 1, 1, 0, 0, 0],
    command=Command.LEFT,
    speed=7.0,
)


def two_sample_result():
    acc = PlanningAccumulator(CFG)
    acc.add(SAMPLE_A)
    acc.add(SAMPLE_B)
    return acc.result()


def test_stp3_averages_steps_up_to_the_horizon_over_complete_futures_only():
    r = two_sample_result().conventions["stp3"]
    assert r.samples == 1  # B has a partial future: excluded
    # L2: mean(1, 2) = 1.5; mean(1..4) = 2.5; mean(1..6) = 3.5; avg = 2.5
    assert r.l2 == pytest.approx({"1s": 1.5, "2s": 2.5, "3s": 3.5, "avg": 2.5})
    # collision per step (A) 0 0 0 1 1 1: 0/2, 1/4, 3/6; avg = (0 + 0.25 + 0.5) / 3
    for det in DETECTORS:
        assert r.collision[det] == pytest.approx({"1s": 0, "2s": 0.25, "3s": 0.5, "avg": 0.25})


def test_uniad_takes_the_horizon_step_over_all_samples_with_missing_steps_masked():
    r = two_sample_result().conventions["uniad"]
    assert r.samples == 2  # every sample is in the denominator
    # L2 at step 2: (2 + 2) / 2 = 2; step 4: (4 + 0 masked) / 2 = 2; step 6: (6 + 0) / 2 = 3
    assert r.l2 == pytest.approx({"1s": 2.0, "2s": 2.0, "3s": 3.0, "avg": 7 / 3})
    # collision at step 2: A 0, B plan hit but GT hit too -> masked: 0 / 2
    # step 4: A 1, B masked (no GT step) -> 1 / 2; step 6: 1 / 2
    for det in DETECTORS:
        assert r.collision[det] == pytest.approx({"1s": 0, "2s": 0.5, "3s": 0.5, "avg": 1 / 3})


def test_gt_floor_per_convention():
    floor = two_sample_result().gt_floor
    for det in DETECTORS:
        assert floor["stp3"][det] == pytest.approx({"1s": 0, "2s": 0, "3s": 0, "avg": 0})
        # B's GT collides at step 2 = the 1 s value; over 2 samples: 0.5
        assert floor["uniad"][det] == pytest.approx({"1s": 0.5, "2s": 0, "3s": 0, "avg": 1 / 6})
    assert floor["uniad"]["curb"]["avg"] == 0


def test_gt_masking_also_applies_in_stp3():
    m = metrics("C", [0] * 6, [1, 1, 1, 1, 0, 0], [1, 0, 1, 0, 0, 0])
    acc = PlanningAccumulator(CFG)
    acc.add(m)
    r = acc.result()
    # counted plan hits: steps 2 and 4 -> 1/2, 2/4, 2/6; GT floor 1/2, 2/4, 2/6
    expect = {"1s": 0.5, "2s": 0.5, "3s": 1 / 3, "avg": (0.5 + 0.5 + 1 / 3) / 3}
    assert r.conventions["stp3"].collision["grid"] == pytest.approx(expect)
    assert r.gt_floor["stp3"]["box"] == pytest.approx(expect)


def test_slices_by_command_and_speed():
    res = two_sample_result()
    assert set(res.slices) == {
        "command:right",
        "command:left",
        "command:straight",
        "speed:0-5",
        "speed:5-10",
        "speed:10+",
    }
    assert res.slices["command:straight"]["stp3"].samples == 1  # A, 3 m/s
    assert res.slices["speed:0-5"]["uniad"].samples == 1
    assert res.slices["command:left"]["stp3"].samples == 0  # B is not in stp3
    assert math.isnan(res.slices["command:left"]["stp3"].l2["1s"])
    assert res.slices["speed:5-10"]["uniad"].l2["1s"] == pytest.approx(2.0)
    assert res.slices["command:right"]["uniad"].samples == 0


def test_to_dict_is_json_with_nan_as_null():
    d = two_sample_result().to_dict()
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    assert back["conventions"]["stp3"]["l2"]["1s"] == pytest.approx(1.5)
    assert back["slices"]["command:right"]["stp3"]["l2"]["avg"] is None
    assert back["gt_floor"]["uniad"]["box"]["1s"] == pytest.approx(0.5)


def random_metrics(rng: np.random.Generator, i: int) -> SampleMetrics:
    valid = np.ones(6, bool) if rng.random() < 0.8 else np.arange(6) < rng.integers(1, 6)
    return SampleMetrics(
        sample_token=f"s{i}",
        command=int(rng.integers(3)),
        speed_mps=float(rng.uniform(0, 15)),
        fut_valid=bool(valid.all()),
        valid=valid,
        l2_m=rng.uniform(0, 5, 6) * valid,
        collision={d: rng.random(6) < 0.2 for d in DETECTORS},
        gt_collision={d: (rng.random(6) < 0.05) & valid for d in DETECTORS},
        curb=rng.random(6) < 0.1,
        gt_curb=(rng.random(6) < 0.05) & valid,
    )


def test_merging_two_halves_equals_one_accumulator():
    rng = np.random.default_rng(0)
    samples = [random_metrics(rng, i) for i in range(301)]
    one, a, b = PlanningAccumulator(CFG), PlanningAccumulator(CFG), PlanningAccumulator(CFG)
    for i, m in enumerate(samples):
        one.add(m)
        (a if i % 2 else b).add(m)
    a.merge(b)
    np.testing.assert_allclose(a.state, one.state, rtol=1e-14, atol=0)  # float sums, reordered
    ra, r1 = a.result().to_dict(), one.result().to_dict()

    def flat(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v

    fa, f1 = dict(flat(ra)), dict(flat(r1))
    assert fa.keys() == f1.keys()
    for k in f1:
        if f1[k] is None:
            assert fa[k] is None, k
        else:
            assert abs(fa[k] - f1[k]) <= 1e-12, k


def test_merge_refuses_another_config():
    with pytest.raises(ValueError, match="different configs"):
        PlanningAccumulator(CFG).merge(PlanningAccumulator(MetricsConfig(horizons_s=(1, 2))))


def test_partial_future_end_to_end_excluded_from_stp3_and_masked_in_uniad():
    valid = np.array([1, 1, 1, 0, 0, 0], bool)
    partial = make_record("partial", ego_future_valid=valid, agents=[Agent(xy=(0.0, 40.0))])
    plan = partial.ego_future.xy + np.array([1.0, 0.0])
    plan[3:] = [0.0, 40.0]  # into the car on the steps without GT
    full = make_record("full")
    acc = PlanningAccumulator(CFG)
    acc.add(evaluate_sample(partial, plan, CFG))
    acc.add(evaluate_sample(full, full.ego_future.xy + np.array([1.0, 0.0]), CFG))
    res = acc.result()
    stp3, uniad = res.conventions["stp3"], res.conventions["uniad"]
    assert stp3.samples == 1 and stp3.l2 == pytest.approx({"1s": 1, "2s": 1, "3s": 1, "avg": 1})
    assert uniad.samples == 2
    # step 2: (1 + 1) / 2; steps 4 and 6: (1 + 0 masked) / 2
    assert uniad.l2 == pytest.approx({"1s": 1.0, "2s": 0.5, "3s": 0.5, "avg": 2 / 3})
    for det in DETECTORS:
        assert uniad.collision[det]["avg"] == 0 and stp3.collision[det]["avg"] == 0
