"""Validation of plans against a cache: every problem names the sample and the field (or,
with skip_invalid, the bad samples are dropped and counted)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ppad_opt.data.cache import Cache
from ppad_opt.jobs.plan import plan
from ppad_opt.planners import GTPlanner
from ppad_opt.plans.format import (
    PlanFlags,
    PlanRecord,
    PlansError,
    dataset_fingerprint,
    read_plans,
)
from ppad_opt.plans.validation import validate_plans
from ppad_opt.types import Command
from tests.plans.records import (
    forecasts,
    gt_plans,
    map_vectors,
)

# ----------------------------------------------------------------------------- validation

Mutation = Callable[[list[PlanRecord]], list[PlanRecord]]


def _set(i: int, **changes: object) -> Mutation:
    def mutate(records: list[PlanRecord]) -> list[PlanRecord]:
        records[i] = dataclasses.replace(records[i], **changes)  # type: ignore[arg-type]
        return records

    return mutate


def _nan_at(i: int, field: str) -> Mutation:
    def mutate(records: list[PlanRecord]) -> list[PlanRecord]:
        if field == "ego_plan_refined":  # every record refined, one of them badly
            records = [dataclasses.replace(r, ego_plan_refined=r.ego_plan) for r in records]
        arr = np.array(records[i].ego_plan, copy=True)
        arr[3, 0] = np.nan if field == "ego_plan" else np.inf
        changes: dict[str, Any] = {field: arr}
        records[i] = dataclasses.replace(records[i], **changes)
        return records

    return mutate


CASES: dict[str, tuple[Mutation, int, str, str]] = {
    # name: (mutation, index of the offending sample, field, reason fragment)
    "missing_sample": (lambda r: r[:4] + r[5:], 4, "sample_token", "not in the plans"),
    "unknown_token": (_set(2, sample_token="no-such-token"), -1, "sample_token", "not a sample"),
    "duplicate": (lambda r: [*r, r[6]], 6, "sample_token", "appears 2 times"),
    "wrong_shape": (_set(1, ego_plan=np.zeros((5, 2))), 1, "ego_plan", "expected shape (6, 2)"),
    "nan": (_nan_at(3, "ego_plan"), 3, "ego_plan", "non-finite"),
    "inf_refined": (_nan_at(5, "ego_plan_refined"), 5, "ego_plan_refined", "non-finite"),
    "per_command_shape": (_set(7, ego_plans_per_command=np.zeros((2, 6, 2))), 7,
                          "ego_plans_per_command", "expected shape (3, 6, 2)"),
    "forecast_shape": (_set(8, agent_forecasts=dataclasses.replace(
        forecasts(), scores=np.zeros((2, 4)))), 8, "agent_forecasts.scores", "expected shape"),
    "forecast_nan": (_set(9, agent_forecasts=dataclasses.replace(
        forecasts(), yaw_rad=np.array([0.0, np.nan]))), 9, "agent_forecasts.yaw_rad", "non-finite"),
    "velocity_shape": (_set(2, agent_forecasts=dataclasses.replace(
        forecasts(), velocity_mps=np.zeros((2, 3)))), 2, "agent_forecasts.velocity_mps",
        "expected shape (2, 2)"),
    "detection_score_nan": (_set(4, agent_forecasts=dataclasses.replace(
        forecasts(), detection_score=np.array([np.nan, 0.5]))), 4,
        "agent_forecasts.detection_score", "non-finite"),
    "detection_score_range": (_set(4, agent_forecasts=dataclasses.replace(
        forecasts(), detection_score=np.array([0.5, 1.5]))), 4,
        "agent_forecasts.detection_score", "not in [0, 1]"),
    "agent_label": (_set(5, agent_forecasts=dataclasses.replace(
        forecasts(), label=np.array([0, 10]))), 5, "agent_forecasts.label",
        "not a DetectionClass"),
    "map_points_shape": (_set(6, map_vectors=dataclasses.replace(
        map_vectors(), points_m=np.zeros((3, 4, 3)))), 6, "map_vectors.points_m",
        "expected shape (3, 4, 2)"),
    "map_one_point": (_set(6, map_vectors=dataclasses.replace(
        map_vectors(), points_m=np.zeros((3, 1, 2)))), 6, "map_vectors.points_m",
        "need 2"),
    "map_label_shape": (_set(7, map_vectors=dataclasses.replace(
        map_vectors(), label=np.zeros(2, dtype=np.int64))), 7, "map_vectors.label",
        "expected shape (3,)"),
    "map_label_value": (_set(7, map_vectors=dataclasses.replace(
        map_vectors(), label=np.array([0, 1, 3]))), 7, "map_vectors.label", "not a MapClass"),
    "map_score_inf": (_set(8, map_vectors=dataclasses.replace(
        map_vectors(), score=np.array([0.1, np.inf, 0.2]))), 8, "map_vectors.score",
        "non-finite"),
    "map_points_object": (_set(9, map_vectors=dataclasses.replace(
        map_vectors(), points_m=np.array(None, dtype=object))), 9, "map_vectors.points_m",
        "not a numeric array"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_problem_names_sample_and_field(cache: Cache, case: str) -> None:
    mutate, index, field, reason = CASES[case]
    header, records = gt_plans(cache)
    token = "no-such-token" if index < 0 else cache.tokens[index]
    records = mutate(records)
    with pytest.raises(PlansError) as info:
        validate_plans(header, records, cache)
    message = str(info.value)
    assert f"sample {token!r}, field {field!r}" in message and reason in message, message
    assert any(p.sample_token == token and p.field == field for p in info.value.problems)


def test_command_must_be_the_gt_command_when_the_plans_say_so(cache: Cache) -> None:
    header, records = gt_plans(cache)
    gt_header = dataclasses.replace(header, flags=PlanFlags(False, True, "gt"))
    validate_plans(gt_header, records, cache)  # the gt planner stores the GT command
    i = 0
    other = Command((int(cache.command[i]) + 1) % 3)
    records[i] = dataclasses.replace(records[i], command=other)
    validate_plans(header, records, cache)  # command_source "none": not checked
    with pytest.raises(PlansError, match=rf"sample '{cache.tokens[i]}', field 'command'"):
        validate_plans(gt_header, records, cache)


def test_refined_plans_in_some_records_only(cache: Cache) -> None:
    header, records = gt_plans(cache)
    records[0] = dataclasses.replace(records[0], ego_plan_refined=records[0].ego_plan)
    with pytest.raises(PlansError, match=rf"sample '{cache.tokens[1]}', field 'ego_plan_refined'"):
        validate_plans(header, records, cache)


def test_skip_invalid_drops_and_counts(cache: Cache) -> None:
    header, records = gt_plans(cache)
    for name in ("duplicate", "nan", "wrong_shape", "unknown_token", "missing_sample"):
        records = CASES[name][0](records)
    report = validate_plans(header, records, cache, skip_invalid=True)
    # unknown_token replaced sample 2's token, so sample 2 is missing too
    assert report.skipped == 5
    assert report.skipped_reasons == {
        "ego_plan: non_finite": 1, "ego_plan: shape": 1, "sample_token: duplicate": 1,
        "sample_token: missing": 2,
    }  # fmt: skip
    assert report.ignored_records == 1
    assert report.indices == tuple(i for i in range(len(cache)) if i not in (1, 2, 3, 4, 6))
    assert [r.sample_token for r in report.records] == [cache.tokens[i] for i in report.indices]


def test_plans_of_another_dataset_are_refused(
    cache: Cache, val_cache: Cache, tmp_path: Path
) -> None:
    path = plan(cache, GTPlanner(), tmp_path / "p.jsonl", progress=False)
    header, records = read_plans(path)
    assert dataset_fingerprint(val_cache.manifest) != header.dataset
    for skip in (False, True):
        with pytest.raises(PlansError, match="field 'dataset'"):
            validate_plans(header, records, val_cache, skip_invalid=skip)
