"""The refined part of a plans record, the refiner's knots (`RefinedKnots`): round trip, and
validation naming the sample and the field."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.data.cache import Cache
from ppad_opt.plans.format import PlansError, RefinedKnots, read_plans, write_plans
from ppad_opt.plans.validation import validate_plans
from tests.plans.records import gt_plans


def knots(k: int = 31, dt: float = 0.1) -> RefinedKnots:
    """A straight drive at 4 m/s: (K, 2) positions, velocities and zero accelerations."""
    t = dt * np.arange(k)
    xy = np.stack([np.zeros(k), 4.0 * t], axis=1)
    return RefinedKnots(dt, xy, np.tile([0.0, 4.0], (k, 1)), np.zeros((k, 2)))


def _refined(records, i: int, **changes):
    records = [dataclasses.replace(r, ego_plan_refined=r.ego_plan, refine_status="solved")
               for r in records]  # fmt: skip
    records[i] = dataclasses.replace(records[i], **changes)
    return records


def test_knots_round_trip(cache: Cache, tmp_path: Path) -> None:
    header, records = gt_plans(cache)
    records = _refined(records, 0, refined_knots=knots())
    path = write_plans(tmp_path / "p.jsonl", header, records)
    line = json.loads(path.read_text().splitlines()[1])
    assert line["refined_knots"]["knot_dt_s"] == 0.1 and "refined_knots" not in json.loads(
        path.read_text().splitlines()[2]
    )
    _, back = read_plans(path)
    k = back[0].refined_knots
    assert k is not None and k.knot_dt_s == 0.1
    for name in ("xy", "velocity_mps", "accel_mps2"):
        np.testing.assert_array_equal(getattr(k, name), getattr(knots(), name), err_msg=name)
    assert back[1].refined_knots is None
    validate_plans(header, back, cache)


CASES = {
    "wrong knot count": ({"refined_knots": knots(k=30)}, "refined_knots.xy",
                         "expected shape (31, 2)"),
    "zero knot spacing": ({"refined_knots": dataclasses.replace(knots(), knot_dt_s=0.0)},
                          "refined_knots.knot_dt_s", "expected > 0"),
    "nan velocity": ({"refined_knots": dataclasses.replace(
        knots(), velocity_mps=np.full((31, 2), np.nan))}, "refined_knots.velocity_mps",
        "non-finite"),
    "knots without a refined plan": ({"refined_knots": knots(), "ego_plan_refined": None},
                                     "refined_knots", "without ego_plan_refined"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_refined_parts_name_sample_and_field(cache: Cache, case: str) -> None:
    changes, field, reason = CASES[case]
    header, records = gt_plans(cache)
    records = _refined(records, 2, **changes)
    if case == "knots without a refined plan":  # the others have refined plans: make all so
        records = [dataclasses.replace(r, ego_plan_refined=None) if i != 2 else r
                   for i, r in enumerate(records)]  # fmt: skip
    with pytest.raises(PlansError) as info:
        validate_plans(header, records, cache)
    token = cache.tokens[2]
    assert f"sample {token!r}, field {field!r}" in str(info.value) and reason in str(info.value)


def test_unknown_knot_keys_are_refused_on_reading(cache: Cache, tmp_path: Path) -> None:
    header, records = gt_plans(cache)
    path = write_plans(tmp_path / "p.jsonl", header, _refined(records, 0, refined_knots=knots()))
    lines = path.read_text().splitlines()
    rec = json.loads(lines[1])
    rec["refined_knots"]["jerk"] = []
    lines[1] = json.dumps(rec)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(PlansError, match="field 'refined_knots': expected keys"):
        read_plans(path)
