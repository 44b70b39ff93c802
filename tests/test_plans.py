"""The plans file: round trip, strict JSON, and validation against a cache that names the
sample and the field of every problem (or, with skip_invalid, drops and counts them)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ppad_opt.data.cache import Cache
from ppad_opt.pipeline import plan, plans_header
from ppad_opt.planners import GTPlanner
from ppad_opt.plans import (
    AgentForecasts,
    MapVectors,
    PlanFlags,
    PlanRecord,
    PlansError,
    PlansHeader,
    Producer,
    dataset_fingerprint,
    read_plans,
    write_plans,
)
from ppad_opt.plans_validation import validate_plans
from ppad_opt.types import Command
from tests.planners.tiny_cache import convert_tiny_world


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("plans") / "cache")


@pytest.fixture(scope="module")
def val_cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    """Another dataset: the val split of the same world."""
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("val") / "c", "mini_val")


def gt_plans(cache: Cache) -> tuple[PlansHeader, list[PlanRecord]]:
    planner = GTPlanner()
    header = plans_header(cache, planner)
    return header, list(planner.plan_cache(cache, range(len(cache))))


def forecasts(a: int = 2, m: int = 3) -> AgentForecasts:
    rng = np.random.default_rng(1)
    return AgentForecasts(
        center_m=rng.normal(size=(a, 3)), size_wlh_m=rng.uniform(1, 4, size=(a, 3)),
        yaw_rad=rng.normal(size=a), label=np.arange(a, dtype=np.int64),
        modes_xy=rng.normal(size=(a, m, 6, 2)), scores=rng.uniform(size=(a, m)),
        velocity_mps=rng.normal(size=(a, 2)), detection_score=rng.uniform(size=a),
    )  # fmt: skip


def map_vectors(m: int = 3, p: int = 4) -> MapVectors:
    rng = np.random.default_rng(3)
    return MapVectors(
        points_m=rng.normal(size=(m, p, 2)), label=np.arange(m, dtype=np.int64) % 3,
        score=rng.uniform(size=m),
    )  # fmt: skip


def full_record(token: str) -> PlanRecord:
    rng = np.random.default_rng(2)
    return PlanRecord(
        sample_token=token, command=Command.LEFT, ego_plan=rng.normal(size=(6, 2)),
        ego_plans_per_command=rng.normal(size=(3, 6, 2)),
        ego_plan_refined=rng.normal(size=(6, 2)), refine_status="solved",
        agent_forecasts=forecasts(), map_vectors=map_vectors(),
    )  # fmt: skip


def assert_records_equal(a: PlanRecord, b: PlanRecord) -> None:
    for f in dataclasses.fields(PlanRecord):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        elif isinstance(x, AgentForecasts | MapVectors):
            assert type(x) is type(y), f.name
            for g in dataclasses.fields(x):
                u, v = getattr(x, g.name), getattr(y, g.name)
                assert (u is None) == (v is None), f"{f.name}.{g.name}"
                if u is not None:
                    np.testing.assert_array_equal(u, v, err_msg=f"{f.name}.{g.name}")
                    assert u.shape == v.shape, f"{f.name}.{g.name}"
        else:
            assert x == y, f.name


# ----------------------------------------------------------------------------- files


def test_round_trip_with_and_without_optional_fields(cache: Cache, tmp_path: Path) -> None:
    header, records = gt_plans(cache)
    records[0] = full_record(records[0].sample_token)
    path = write_plans(tmp_path / "p.jsonl", header, records)
    lines = path.read_text().splitlines()
    assert len(lines) == len(records) + 1
    assert json.loads(lines[0])["format"] == "ppad-plans"
    back_header, back = read_plans(path)
    assert back_header == header
    assert len(back) == len(records)
    for a, b in zip(records, back, strict=True):
        assert_records_equal(a, b)
    assert back[1].ego_plan_refined is None and back[1].agent_forecasts is None
    assert back[1].map_vectors is None
    assert back[0].map_vectors is not None and back[0].map_vectors.label.dtype == np.int64


def test_optional_forecast_fields_are_omitted_and_empty_groups_keep_their_shapes(
    cache: Cache, tmp_path: Path
) -> None:
    header, records = gt_plans(cache)
    plain = dataclasses.replace(forecasts(), velocity_mps=None, detection_score=None)
    empty = AgentForecasts(
        center_m=np.zeros((0, 3)), size_wlh_m=np.zeros((0, 3)), yaw_rad=np.zeros(0),
        label=np.zeros(0, dtype=np.int64), modes_xy=np.zeros((0, 6, 6, 2)),
        scores=np.zeros((0, 6)), velocity_mps=np.zeros((0, 2)), detection_score=np.zeros(0),
    )  # fmt: skip
    no_map = MapVectors(np.zeros((0, 20, 2)), np.zeros(0, dtype=np.int64), np.zeros(0))
    records[0] = dataclasses.replace(records[0], agent_forecasts=plain)
    records[1] = dataclasses.replace(records[1], agent_forecasts=empty, map_vectors=no_map)
    path = write_plans(tmp_path / "p.jsonl", header, records)
    first = json.loads(path.read_text().splitlines()[1])["agent_forecasts"]
    assert "velocity_mps" not in first and "detection_score" not in first
    _, back = read_plans(path)
    f0, f1, m1 = back[0].agent_forecasts, back[1].agent_forecasts, back[1].map_vectors
    assert f0 is not None and f0.velocity_mps is None and f0.detection_score is None
    assert f1 is not None and m1 is not None
    assert f1.center_m.shape == (0, 3) and f1.velocity_mps is not None
    assert f1.velocity_mps.shape == (0, 2) and f1.modes_xy.shape[0] == 0
    assert m1.points_m.shape[0] == 0 and m1.points_m.shape[-1] == 2
    assert validate_plans(*read_plans(path), cache).skipped == 0


def test_a_record_of_the_format_before_map_vectors_still_reads(
    cache: Cache, tmp_path: Path
) -> None:
    """Version-1 files written before velocity / detection score / map vectors existed."""
    header, records = gt_plans(cache)
    path = write_plans(tmp_path / "p.jsonl", header, records)
    lines = path.read_text().splitlines()
    old = records[0].to_dict()
    old["agent_forecasts"] = {k: v for k, v in forecasts().to_dict().items()
                              if k not in ("velocity_mps", "detection_score")}  # fmt: skip
    lines[1] = json.dumps(old)
    path.write_text("\n".join(lines) + "\n")
    back_header, back = read_plans(path)
    assert back_header.format_version == 1
    fc = back[0].agent_forecasts
    assert fc is not None and fc.velocity_mps is None and fc.detection_score is None
    assert back[0].map_vectors is None
    np.testing.assert_array_equal(fc.modes_xy, forecasts().modes_xy)
    assert validate_plans(back_header, back, cache).skipped == 0


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("agent_forecasts", {"center_m": []}, r"field 'agent_forecasts': expected keys"),
        ("map_vectors", {"points_m": [], "label": [], "score": [], "extra": 1},
         r"field 'map_vectors': expected keys"),
        ("map_vectors", [1, 2], r"field 'map_vectors': expected keys"),
    ],
)  # fmt: skip
def test_bad_keys_of_the_optional_groups_name_the_sample_and_field(
    cache: Cache, tmp_path: Path, field: str, value: object, match: str
) -> None:
    header, records = gt_plans(cache)
    path = write_plans(tmp_path / "p.jsonl", header, records)
    lines = path.read_text().splitlines()
    obj = json.loads(lines[1])
    obj[field] = value
    lines[1] = json.dumps(obj)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(PlansError, match=rf"sample '{obj['sample_token']}', {match}"):
        read_plans(path)


def test_header_names_producer_dataset_and_flags(cache: Cache) -> None:
    header, _ = gt_plans(cache)
    d = header.to_dict()
    assert set(d) == {"format", "format_version", "producer", "dataset", "flags",
                      "ppad_opt_version"}  # fmt: skip
    assert d["producer"]["planner"] == "gt" and d["dataset"]["samples"] == len(cache)
    assert d["dataset"] == dataclasses.asdict(dataset_fingerprint(cache.manifest))
    assert set(d["flags"]) == {"ego_status_in_bev", "ego_status_in_planner", "command_source"}


def test_non_finite_values_are_strict_json_nulls_read_as_nan(cache: Cache, tmp_path: Path) -> None:
    header, records = gt_plans(cache)
    bad = records[0].ego_plan.copy()
    bad[2, 1], bad[4, 0] = np.nan, np.inf
    records[0] = dataclasses.replace(records[0], ego_plan=bad)
    path = write_plans(tmp_path / "p.jsonl", header, records)

    def refuse(name: str) -> None:
        raise AssertionError(f"non-standard JSON constant {name}")

    for line in path.read_text().splitlines():
        json.loads(line, parse_constant=refuse)
    _, back = read_plans(path)
    assert np.isnan(back[0].ego_plan[2, 1]) and np.isnan(back[0].ego_plan[4, 0])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty plans file"),
        ('{"format": "other"}\n', "not a ppad-plans header"),
        ('{"format": "ppad-plans", "format_version": 99}\n', "format version 99"),
        ("HEADER\n{not json\n", r":2: not valid JSON"),
        ('HEADER\n{"sample_token": "s1", "command": "UP", "ego_plan": []}\n',
         r"sample 's1', field 'command'"),
        ('HEADER\n{"sample_token": "s1", "command": 0, "ego_plan": [], "x": 1}\n',
         r"sample 's1', field 'x'"),
    ],
)  # fmt: skip
def test_read_errors_name_the_line_or_sample(
    cache: Cache, tmp_path: Path, text: str, match: str
) -> None:
    header, _ = gt_plans(cache)
    path = tmp_path / "p.jsonl"
    path.write_text(text.replace("HEADER", json.dumps(header.to_dict())))
    with pytest.raises(PlansError, match=match):
        read_plans(path)


def test_ragged_array_is_kept_for_validation(cache: Cache, tmp_path: Path) -> None:
    header, records = gt_plans(cache)
    path = write_plans(tmp_path / "p.jsonl", header, records)
    lines = path.read_text().splitlines()
    obj = json.loads(lines[1])
    obj["ego_plan"] = [[1, 2], [3]]
    lines[1] = json.dumps(obj)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(PlansError, match=rf"sample '{obj['sample_token']}', field 'ego_plan'"):
        validate_plans(*read_plans(path), cache)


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


def test_pipeline_plan_writes_every_sample_in_cache_order(cache: Cache, tmp_path: Path) -> None:
    path = plan(cache, GTPlanner(), tmp_path / "gt.jsonl", progress=False)
    header, records = read_plans(path)
    assert header.producer == GTPlanner().producer()
    assert [r.sample_token for r in records] == list(cache.tokens)
    assert not list(tmp_path.glob(".*"))  # no temporary siblings left behind


def test_pipeline_plan_refuses_a_planner_that_mixes_up_samples(
    cache: Cache, tmp_path: Path
) -> None:
    class Shifted(GTPlanner):
        def plan_cache(self, cache: Cache, indices: Sequence[int]) -> Iterator[PlanRecord]:
            return iter([GTPlanner().plan(cache.record(1))])

    with pytest.raises(ValueError, match="returned sample"):
        plan(cache, Shifted(), tmp_path / "p.jsonl", progress=False)
    assert not (tmp_path / "p.jsonl").exists()


def test_producer_round_trips_checkpoint_fields(cache: Cache, tmp_path: Path) -> None:
    header, records = gt_plans(cache)
    header = dataclasses.replace(header, producer=Producer("ego-mlp", "0123abcd4567", "ffff"))
    back, _ = read_plans(write_plans(tmp_path / "p.jsonl", header, records))
    assert back.producer == Producer("ego-mlp", "0123abcd4567", "ffff")
