"""`perception_metrics` end to end on the tiny world, and VAD's motion matching by hand."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from nuscenes.nuscenes import NuScenes

from ppad_opt.data.cache import Cache
from ppad_opt.metrics.detection_eval import DetectionResult
from ppad_opt.metrics.motion_eval import match_agents
from ppad_opt.metrics.perception_eval import (
    DETECTION_DIR,
    PerceptionResult,
    gt_attributes,
    gt_perception_records,
    perception_metrics,
)
from ppad_opt.plans.format import PlanRecord
from ppad_opt.types import DetectionClass


def pairs(cache: Cache) -> list[tuple[int, PlanRecord]]:
    idx = list(range(len(cache)))
    return list(zip(idx, gt_perception_records(cache, idx), strict=True))


def test_gt_records_score_perfectly(cache: Cache, nusc: NuScenes, tmp_path: Path) -> None:
    idx = list(range(len(cache)))
    attrs = gt_attributes(cache, idx)
    res = perception_metrics(cache, pairs(cache), tmp_path, attributes=attrs, nusc=nusc)
    assert res is not None and res.detection is not None and res.map_ap is not None
    assert res.samples == {"detection": len(cache), "map": len(cache), "motion": len(cache)}
    assert res.detection.nds == pytest.approx(1.0, abs=1e-6)
    assert res.detection.mean_ap == pytest.approx(1.0, abs=1e-6)
    assert res.detection.mean_ap_present == pytest.approx(1.0, abs=1e-6)
    assert sum(res.detection.class_gt.values()) == res.detection.gt_boxes
    assert res.map_ap.mean_ap == pytest.approx(1.0, abs=1e-9)
    assert all(res.map_ap.num_gt[c] > 0 for c in res.map_ap.ap)
    assert res.motion is not None
    for group in res.motion.values():
        assert group.ade_agents > 0 and group.fde_agents > 0
        assert group.min_ade_m == pytest.approx(0.0, abs=1e-9)
        assert group.min_fde_m == pytest.approx(0.0, abs=1e-9)
        assert group.miss_rate == 0.0 and group.epa == 1.0
    assert (tmp_path / DETECTION_DIR / "submission.json").is_file()
    assert (tmp_path / DETECTION_DIR / "metrics_summary.json").is_file()
    d = res.to_dict()
    assert set(d) == {"samples", "detection", "detection_in_patch", "map", "motion"}
    keys = {"nds", "mean_ap", "mATE", "mASE", "mAOE", "mAVE", "mAAE", "class_ap"}
    assert keys <= set(d["detection"])
    assert d["map"]["mean_ap"] == pytest.approx(1.0)
    assert set(d["motion"]) == {"vehicle", "pedestrian"}
    json.dumps(d, allow_nan=False)
    lines = res.format_lines()
    assert len(lines) > 5 and max(len(line) for line in lines) <= 100


def test_gt_motion_shifted_by_3_m_misses_every_agent(cache: Cache, tmp_path: Path) -> None:
    """Every forecast step 3 m off: minADE = minFDE = 3 m, MR = 1 (3 > 2 m), no hits, so
    EPA = (0 - 0.5 x 0) / GT = 0. No detection score: detection is not scored."""
    shifted = []
    for i, rec in pairs(cache):
        fc = rec.agent_forecasts
        assert fc is not None
        fc = dataclasses.replace(fc, modes_xy=fc.modes_xy + np.array([3.0, 0.0]),
                                 detection_score=None)  # fmt: skip
        shifted.append((i, dataclasses.replace(rec, agent_forecasts=fc, map_vectors=None)))
    res = perception_metrics(cache, shifted, tmp_path)
    assert res is not None and res.detection is None and res.map_ap is None
    assert res.motion is not None
    for group in res.motion.values():
        assert group.min_ade_m == pytest.approx(3.0) and group.min_fde_m == pytest.approx(3.0)
        assert group.miss_rate == 1.0 and group.epa == 0.0
    assert not (tmp_path / DETECTION_DIR).exists()


def test_map_vectors_alone_score_map_only(cache: Cache, tmp_path: Path) -> None:
    only_map = [(i, dataclasses.replace(r, agent_forecasts=None)) for i, r in pairs(cache)]
    res = perception_metrics(cache, only_map, tmp_path)
    assert isinstance(res, PerceptionResult)
    assert res.detection is None and res.motion is None and res.map_ap is not None
    assert res.to_dict()["detection"] is None and res.samples["map"] == len(cache)


def test_records_without_perception_give_none(cache: Cache, tmp_path: Path) -> None:
    bare = [(i, dataclasses.replace(r, agent_forecasts=None, map_vectors=None))
            for i, r in pairs(cache)]  # fmt: skip
    assert perception_metrics(cache, bare, tmp_path) is None
    assert perception_metrics(cache, [], tmp_path) is None


def test_record_of_another_sample_is_refused(cache: Cache, tmp_path: Path) -> None:
    (_, rec), *_ = pairs(cache)
    with pytest.raises(ValueError, match="cache sample 1 is"):
        perception_metrics(cache, [(1, rec)], tmp_path)


def test_match_agents_hungarian_by_hand() -> None:
    """GT cars at x = 0 and 3; predictions at 1.5 and 3.2. Pairs: p0-g0 1.5, p0-g1 1.5,
    p1-g1 0.2 (p1-g0 3.2 > 2 m is forbidden): the assignment takes p0-g0 and p1-g1. A barrier
    (not a dynamic class) right on a GT pedestrian matches nothing."""
    car, ped, barrier = (
        int(DetectionClass.CAR),
        int(DetectionClass.PEDESTRIAN),
        int(DetectionClass.BARRIER),
    )
    pred = np.array([[1.5, 0.0], [3.2, 0.0], [10.0, 0.0]])
    gt = np.array([[0.0, 0.0], [3.0, 0.0], [10.0, 0.0]])
    m = match_agents(pred, np.array([car, car, barrier]), gt, np.array([car, car, ped]))
    np.testing.assert_array_equal(m, [0, 1, -1])
    far = match_agents(pred[:1] + 5.0, np.array([car]), gt[:1], np.array([car]))
    np.testing.assert_array_equal(far, [-1])


def _inside_only(cache: Cache) -> list[tuple[int, PlanRecord]]:
    """GT records whose forecasts keep only the agents inside the +-15 x +-30 m patch."""
    out = []
    for i, rec in pairs(cache):
        fc = rec.agent_forecasts
        assert fc is not None and fc.detection_score is not None and fc.velocity_mps is not None
        keep = (np.abs(fc.center_m[:, 0]) <= 15.0) & (np.abs(fc.center_m[:, 1]) <= 30.0)
        cut = {f.name: getattr(fc, f.name)[keep] for f in dataclasses.fields(fc)}
        out.append((i, dataclasses.replace(rec, agent_forecasts=type(fc)(**cut))))
    return out


def test_detection_in_the_patch_ignores_the_boxes_outside(cache, nusc, tmp_path) -> None:
    """Predicting only the GT boxes inside the patch: the in-patch score is that of predicting
    every GT box (the boxes outside are out of both GT and predictions there), while the
    devkit's full-range score drops, for the GT outside the patch it now misses."""
    idx = list(range(len(cache)))
    attrs_all = gt_attributes(cache, idx)
    full = perception_metrics(cache, pairs(cache), tmp_path / "a", attributes=attrs_all,
                              nusc=nusc)  # fmt: skip
    inside = _inside_only(cache)
    attrs = {}
    for (_, rec), (_, cut) in zip(pairs(cache), inside, strict=True):
        fc, kept = rec.agent_forecasts, cut.agent_forecasts
        assert fc is not None and kept is not None
        keep = (np.abs(fc.center_m[:, 0]) <= 15.0) & (np.abs(fc.center_m[:, 1]) <= 30.0)
        attrs[rec.sample_token] = tuple(a for a, k in zip(attrs_all[rec.sample_token], keep,
                                                          strict=True) if k)  # fmt: skip
    part = perception_metrics(cache, inside, tmp_path / "b", attributes=attrs, nusc=nusc)
    assert full is not None and part is not None
    assert full.detection is not None and part.detection is not None
    a, b = full.detection_in_patch, part.detection_in_patch
    assert a is not None and b is not None
    assert 0 < a.gt_boxes < full.detection.gt_boxes  # the tiny world has boxes outside
    assert b.gt_boxes == a.gt_boxes and b.pred_boxes == a.pred_boxes == a.gt_boxes
    assert b.mean_ap == pytest.approx(a.mean_ap, abs=1e-9) and b.nds == pytest.approx(a.nds)
    assert part.detection.mean_ap < full.detection.mean_ap - 0.01
    assert (tmp_path / "b" / DETECTION_DIR / "metrics_summary_in_patch.json").is_file()


def test_mean_ap_present_leaves_out_the_classes_without_gt() -> None:
    d = DetectionResult(nds=0.0, mean_ap=0.12, class_ap={"car": 0.8, "bus": 0.0, "truck": 0.4},
                        tp_errors={}, class_tp_errors={}, samples=1, gt_boxes=7, pred_boxes=7,
                        class_gt={"car": 5, "bus": 0, "truck": 2})  # fmt: skip
    assert d.mean_ap_present == pytest.approx(0.6)
    assert d.to_dict()["mean_ap_present"] == pytest.approx(0.6)
