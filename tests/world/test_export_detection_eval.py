"""The devkit's detection evaluation on `all_detection_classes`: GT as predictions scores
mAP = NDS = 1 (world_facts.md §4, "Conditions for GT-as-prediction to give NDS = 1.0")."""

import json
from pathlib import Path
from typing import Any

import pytest
from nuscenes import NuScenes
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.detection.evaluate import DetectionEval
from nuscenes.eval.detection.utils import category_to_detection_name
from nuscenes.utils.splits import create_splits_scenes

from tests.fixtures.named_scenes import FIXTURE_VERSION, VAL_SCENE, export_named_scenes


@pytest.fixture(scope="module")
def nusc(tmp_path_factory: pytest.TempPathFactory) -> NuScenes:
    root = export_named_scenes(tmp_path_factory.mktemp("eval") / "nuscenes")
    return NuScenes(FIXTURE_VERSION, str(root), verbose=False)


def _gt_submission(nusc: NuScenes, split: str) -> dict[str, Any]:
    names = set(create_splits_scenes()[split])
    attributes = {a["token"]: a["name"] for a in nusc.attribute}
    results: dict[str, list[dict[str, Any]]] = {}
    for sample in nusc.sample:
        if nusc.get("scene", sample["scene_token"])["name"] not in names:
            continue
        boxes = results.setdefault(sample["token"], [])
        for token in sample["anns"]:
            ann = nusc.get("sample_annotation", token)
            name = category_to_detection_name(ann["category_name"])
            if name is None:
                continue
            boxes.append(
                {
                    "sample_token": sample["token"],
                    "translation": ann["translation"],
                    "size": ann["size"],
                    "rotation": ann["rotation"],
                    "velocity": nusc.box_velocity(token)[:2].tolist(),
                    "detection_name": name,
                    "detection_score": 1.0,
                    "attribute_name": "".join(attributes[t] for t in ann["attribute_tokens"]),
                }
            )
    meta = dict.fromkeys(("use_camera", "use_lidar", "use_radar", "use_map", "use_external"), False)
    return {"meta": meta | {"use_lidar": True}, "results": results}


def test_val_scene_is_in_the_val_split(nusc: NuScenes) -> None:
    assert VAL_SCENE in create_splits_scenes()["val"]
    val_samples = [
        s for s in nusc.sample if nusc.get("scene", s["scene_token"])["name"] == VAL_SCENE
    ]
    classes = {
        category_to_detection_name(nusc.get("sample_annotation", t)["category_name"])
        for s in val_samples
        for t in s["anns"]
    }
    assert len(classes) == 10
    for s in val_samples:
        for t in s["anns"]:
            assert nusc.get("sample_annotation", t)["num_lidar_pts"] > 0


def test_ground_truth_as_prediction_scores_one(nusc: NuScenes, tmp_path: Path) -> None:
    result_path = tmp_path / "results.json"
    result_path.write_text(json.dumps(_gt_submission(nusc, "val")))
    evaluator = DetectionEval(
        nusc,
        config_factory("detection_cvpr_2019"),
        str(result_path),
        "val",
        output_dir=str(tmp_path / "eval"),
        verbose=False,
    )
    summary = evaluator.main(plot_examples=0, render_curves=False)
    assert all(ap == pytest.approx(1.0, abs=1e-12) for ap in summary["mean_dist_aps"].values())
    assert summary["mean_ap"] == pytest.approx(1.0, abs=1e-12)
    assert summary["nd_score"] == pytest.approx(1.0, abs=1e-12)
    assert all(err == pytest.approx(0.0, abs=1e-9) for err in summary["tp_errors"].values())
