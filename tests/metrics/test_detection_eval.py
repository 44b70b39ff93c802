"""The devkit detection evaluation on the tiny world: the export lands on the annotations,
GT scores NDS 1, perturbed GT scores less, and our sample-token selection gives the same
numbers as the devkit's own `DetectionEval` on a split-converted cache."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.detection.constants import DETECTION_NAMES
from nuscenes.eval.detection.evaluate import DetectionEval
from nuscenes.eval.detection.utils import detection_name_to_rel_attributes
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.splits import create_splits_scenes

from ppad_opt.data.cache import Cache
from ppad_opt.metrics.detection_eval import (
    SUMMARY_FILE,
    DetectionResult,
    evaluate_detection,
    quiet,
)
from ppad_opt.metrics.detection_export import (
    attribute_name,
    forecasts_to_boxes,
    write_submission,
)
from ppad_opt.metrics.perception_eval import gt_attributes, gt_perception_records
from ppad_opt.plans.format import AgentForecasts, PlanRecord
from ppad_opt.types import DetectionClass
from tests.planners.tiny_cache import convert_tiny_world

Edit = Callable[[AgentForecasts], AgentForecasts]


def run(
    cache: Cache,
    nusc: NuScenes,
    out: Path,
    edit: Edit | None = None,
    gt_attrs: bool = True,
) -> DetectionResult:
    """Export the GT records of every sample (optionally edited) and evaluate them."""
    idx = list(range(len(cache)))
    attrs = gt_attributes(cache, idx) if gt_attrs else {}
    results = {}
    for i, rec in zip(idx, gt_perception_records(cache, idx), strict=True):
        assert rec.agent_forecasts is not None
        fc = rec.agent_forecasts if edit is None else edit(rec.agent_forecasts)
        r = cache.record(i)
        results[rec.sample_token] = forecasts_to_boxes(
            rec.sample_token, fc, r.ego_to_global @ r.lidar_to_ego, attrs.get(rec.sample_token)
        )
    path = write_submission(out / "submission.json", results)
    return evaluate_detection(nusc, path, list(results), out)


def test_detection_classes_are_the_devkits_in_order() -> None:
    assert [c.detection_name for c in DetectionClass] == DETECTION_NAMES


def test_speed_rule_gives_attributes_the_devkit_allows() -> None:
    for name in DETECTION_NAMES:
        for speed in (0.0, 0.2, 3.0):
            attr = attribute_name(name, speed)
            assert attr in detection_name_to_rel_attributes(name) or (
                attr == "" and name in ("barrier", "traffic_cone")
            )
    assert attribute_name("car", 3.0) == "vehicle.moving"
    assert attribute_name("pedestrian", 0.1) == "pedestrian.standing"


def test_world_scene_names_are_in_the_devkit_splits(cache: Cache) -> None:
    """The world names its scenes from `create_splits_scenes()`, one per mini split here."""
    splits = create_splits_scenes()
    names = [s["name"] for s in cache.scenes]
    assert names[0] in splits["mini_train"] and names[1] in splits["mini_val"]


def test_export_lands_on_the_devkit_annotations(cache: Cache, nusc: NuScenes) -> None:
    """GT forecasts exported from the planning frame equal the sample_annotation records."""
    r = cache.record(3)
    rec = gt_perception_records(cache, [3])[0]
    assert rec.agent_forecasts is not None
    boxes = forecasts_to_boxes(
        r.sample_token, rec.agent_forecasts, r.ego_to_global @ r.lidar_to_ego
    )
    anns = {
        tuple(np.round(a["translation"], 6)): a
        for a in (
            nusc.get("sample_annotation", t) for t in nusc.get("sample", r.sample_token)["anns"]
        )
    }
    assert boxes
    for box in boxes:
        ann = anns[tuple(np.round(box["translation"], 6))]
        np.testing.assert_allclose(box["size"], ann["size"], atol=1e-9)
        q, g = np.array(box["rotation"]), np.array(ann["rotation"])
        assert abs(abs(q @ g) - 1.0) < 1e-12  # same rotation (q and -q alike)
        v = nusc.box_velocity(ann["token"])[:2]
        if np.isfinite(v).all():
            np.testing.assert_allclose(box["velocity"], v, atol=1e-9)


def test_gt_as_predictions_scores_one(
    cache: Cache, nusc: NuScenes, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = run(cache, nusc, tmp_path)
    assert capsys.readouterr() == ("", "")  # the devkit stays silent
    assert res.nds == pytest.approx(1.0, abs=1e-6)
    assert res.mean_ap == pytest.approx(1.0, abs=1e-6)
    assert all(v == pytest.approx(1.0, abs=1e-6) for v in res.class_ap.values())
    assert all(v == pytest.approx(0.0, abs=1e-6) for v in res.tp_errors.values())
    assert res.samples == len(cache) and res.gt_boxes == res.pred_boxes > 0
    summary = json.loads((tmp_path / SUMMARY_FILE).read_text())
    assert summary["nd_score"] == pytest.approx(res.nds) and summary["meta"]["use_camera"]


def test_speed_rule_attributes_cost_only_maae(cache: Cache, nusc: NuScenes, tmp_path: Path) -> None:
    """Speeds cannot tell a stopped from a parked car: mAAE > 0, everything else perfect."""
    res = run(cache, nusc, tmp_path, gt_attrs=False)
    assert res.mean_ap == pytest.approx(1.0, abs=1e-6)
    assert 0.0 < res.tp_errors["mAAE"] < 0.2
    assert res.tp_errors["mATE"] == pytest.approx(0.0, abs=1e-6)
    assert res.nds < 1.0


def test_boxes_shifted_by_1_5_m_lower_nds_and_map(
    cache: Cache, nusc: NuScenes, tmp_path: Path
) -> None:
    """A 1.5 m shift misses the 0.5 and 1 m thresholds and meets 2 and 4 m: mAP 1/2 (with
    exactly 1 m the tilted LiDAR x axis gives 0.99998 m in global xy, a match at 1 m),
    mATE 1.5 m; NDS = (5 x 0.5 + 0 (mATE > 1) + 4 x 1) / 10 = 0.65."""

    def shift(fc: AgentForecasts) -> AgentForecasts:
        return dataclasses.replace(fc, center_m=fc.center_m + np.array([1.5, 0.0, 0.0]))

    res = run(cache, nusc, tmp_path, shift)
    assert res.mean_ap == pytest.approx(0.5, abs=0.02)
    assert res.tp_errors["mATE"] == pytest.approx(1.5, abs=0.05)
    assert res.nds == pytest.approx(0.65, abs=0.02)


def test_dropping_half_the_boxes_lowers_map(cache: Cache, nusc: NuScenes, tmp_path: Path) -> None:
    def half(fc: AgentForecasts) -> AgentForecasts:
        keep = np.arange(len(fc.label)) % 2 == 0
        arrays = {f.name: getattr(fc, f.name) for f in dataclasses.fields(fc)}
        return dataclasses.replace(fc, **{k: v[keep] for k, v in arrays.items() if v is not None})

    res = run(cache, nusc, tmp_path, half, gt_attrs=False)
    assert 0.3 < res.mean_ap < 0.7
    assert res.nds < 0.8


def test_same_numbers_as_the_devkits_detection_eval(
    tiny_world: Path, nusc: NuScenes, tmp_path: Path
) -> None:
    """On a `mini_val` cache, our token selection equals `DetectionEval(eval_set='mini_val')`."""
    val = convert_tiny_world(tiny_world, tmp_path / "val", "mini_val")

    def shift(fc: AgentForecasts) -> AgentForecasts:
        return dataclasses.replace(fc, center_m=fc.center_m + np.array([0.3, -0.6, 0.0]))

    ours = run(val, nusc, tmp_path / "ours", shift, gt_attrs=False)
    cfg = config_factory("detection_cvpr_2019")
    with quiet():
        ev = DetectionEval(nusc, cfg, str(tmp_path / "ours" / "submission.json"), "mini_val",
                           str(tmp_path / "devkit"), verbose=False)  # fmt: skip
        metrics, _ = ev.evaluate()
    assert ours.nds == pytest.approx(metrics.nd_score, abs=1e-12)
    assert ours.mean_ap == pytest.approx(metrics.mean_ap, abs=1e-12)
    assert 0.0 < ours.nds < 1.0


def test_missing_results_are_refused(cache: Cache, nusc: NuScenes, tmp_path: Path) -> None:
    path = write_submission(tmp_path / "s.json", {cache.tokens[0]: []})
    with pytest.raises(ValueError, match="no results for 1 samples"):
        evaluate_detection(nusc, path, list(cache.tokens[:2]), tmp_path)
    with pytest.raises(ValueError, match="no sample tokens"):
        evaluate_detection(nusc, path, [], tmp_path)


def test_bad_forecasts_are_refused(cache: Cache) -> None:
    rec: PlanRecord = gt_perception_records(cache, [0])[0]
    fc = rec.agent_forecasts
    assert fc is not None
    eye = np.eye(4)
    with pytest.raises(ValueError, match="no detection_score"):
        forecasts_to_boxes("t", dataclasses.replace(fc, detection_score=None), eye)
    with pytest.raises(ValueError, match="label 10"):
        forecasts_to_boxes("t", dataclasses.replace(fc, label=np.full_like(fc.label, 10)), eye)
    with pytest.raises(ValueError, match="not one of"):
        forecasts_to_boxes("t", fc, eye, ["cycle.with_rider"] * len(fc.label))
