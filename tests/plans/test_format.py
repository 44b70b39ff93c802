"""The plans file: round trip, strict JSON, read errors naming the line or sample, and
`ppad plan`'s writer (every sample, in cache order)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

from ppad_opt.data.cache import Cache
from ppad_opt.jobs.plan import plan
from ppad_opt.planners import GTPlanner
from ppad_opt.plans.format import (
    AgentForecasts,
    MapVectors,
    PlanRecord,
    PlansError,
    Producer,
    dataset_fingerprint,
    read_plans,
    write_plans,
)
from ppad_opt.plans.validation import validate_plans
from tests.plans.records import (
    assert_records_equal,
    forecasts,
    full_record,
    gt_plans,
)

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
