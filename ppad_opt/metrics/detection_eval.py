"""The nuscenes-devkit detection evaluation (NDS, mAP, TP errors) on exactly the given samples.

`DetectionEval.__init__` picks its samples by split name: a predefined split (`mini_val`,
`val`, ...) takes every sample of the split's scenes, and the predictions must cover exactly
those. The procedural worlds do use the devkit's scene names (`world/scene_names.py` draws
them from `create_splits_scenes()`), so a cache converted with `--split mini_val` matches the
split, but a cache converted without `--split` holds train and val scenes together and
`ppad eval --skip-invalid` evaluates a subset. So `_SampleTokenEval` replaces only that
selection: GT from the devkit's `load_gt_of_sample_tokens` (the same reader and category /
attribute mapping as `load_gt`, without the split filter), predictions from
`load_prediction_of_sample_tokens`, then the devkit's `add_center_dist` and
`filter_eval_boxes` (class range, zero-point GT, bike racks) on both; `DetectionEval.evaluate`
itself (`accumulate`, `calc_ap`, `calc_tp`, the traffic-cone / barrier NaN rules,
`DetectionMetrics`) runs unchanged. Everything the devkit prints or draws as progress bars is
swallowed.

Optionally (`patch`), both GT and predictions are then also limited to a rectangle of the
sample's LiDAR frame, |x| <= hx and |y| <= hy: the area the network perceives (VAD's pc_range,
+-15 x +-30 m). The devkit's class ranges reach 30-50 m from the ego, so a BEV model is also
scored on boxes it has no BEV cell for; the patch score says how well it detects what it sees.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.common.loaders import (
    add_center_dist,
    filter_eval_boxes,
    load_gt_of_sample_tokens,
    load_prediction_of_sample_tokens,
)
from nuscenes.eval.detection.data_classes import DetectionBox
from nuscenes.eval.detection.evaluate import DetectionEval
from nuscenes.nuscenes import NuScenes

from ppad_opt.atomic import atomic_write_json

__all__ = [
    "SUMMARY_FILE",
    "TP_ERROR_NAMES",
    "DetectionPatch",
    "DetectionResult",
    "evaluate_detection",
    "load_nuscenes",
    "quiet",
]

SUMMARY_FILE = "metrics_summary.json"
# devkit TP metric -> the name the papers print
TP_ERROR_NAMES: dict[str, str] = {
    "trans_err": "mATE",
    "scale_err": "mASE",
    "orient_err": "mAOE",
    "vel_err": "mAVE",
    "attr_err": "mAAE",
}


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Swallow stdout and stderr (the devkit's prints and tqdm bars) inside the block."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        yield


def load_nuscenes(dataroot: str | Path, version: str) -> NuScenes:
    """The devkit's `NuScenes(version, dataroot)`, silently; FileNotFoundError without tables."""
    if not (Path(dataroot) / version).is_dir():
        raise FileNotFoundError(f"no nuScenes tables {version}/ under dataroot {dataroot}")
    with quiet():
        return NuScenes(version=version, dataroot=str(dataroot), verbose=False)


def _none_if_nan(x: float) -> float | None:
    return None if math.isnan(x) else x


@dataclass(frozen=True)
class DetectionResult:
    """The devkit's detection metrics over `samples` samples.

    nds, mean_ap in [0, 1]; class_ap: detection name -> AP averaged over the distance
    thresholds (0.5, 1, 2, 4 m); tp_errors: mATE [m], mASE [1 - IoU], mAOE [rad], mAVE [m/s],
    mAAE [1 - acc] (class means, NaN classes left out, as the devkit); class_tp_errors:
    detection name -> devkit TP metric -> error (NaN where the devkit defines none);
    gt_boxes / pred_boxes: boxes left after the devkit's filters; class_gt: those GT boxes
    per detection name.
    """

    nds: float
    mean_ap: float
    class_ap: dict[str, float]
    tp_errors: dict[str, float]
    class_tp_errors: dict[str, dict[str, float]]
    samples: int
    gt_boxes: int
    pred_boxes: int
    class_gt: dict[str, int] = field(default_factory=dict)

    @property
    def mean_ap_present(self) -> float:
        """The mean AP over the classes with GT boxes (NaN without any). The devkit's mean_ap
        counts a class without GT as AP 0: on all of nuScenes val every class has GT and the
        two agree, on a few frames of one scene they do not."""
        aps = [ap for c, ap in self.class_ap.items() if self.class_gt.get(c, 0) > 0]
        return float(np.mean(aps)) if aps else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN -> None)."""
        return {
            "nds": self.nds,
            "mean_ap": self.mean_ap,
            **{k: _none_if_nan(v) for k, v in self.tp_errors.items()},
            "class_ap": dict(self.class_ap),
            "class_tp_errors": {
                c: {k: _none_if_nan(v) for k, v in errs.items()}
                for c, errs in self.class_tp_errors.items()
            },
            "samples": self.samples,
            "gt_boxes": self.gt_boxes,
            "pred_boxes": self.pred_boxes,
            "class_gt": dict(self.class_gt),
            "mean_ap_present": _none_if_nan(self.mean_ap_present),
        }


def _filtered(nusc: NuScenes, boxes: Any, class_range: dict[str, float]) -> Any:
    """The devkit's `add_center_dist` + `filter_eval_boxes` (which fails on no boxes at all)."""
    boxes = add_center_dist(nusc, boxes)
    return filter_eval_boxes(nusc, boxes, class_range) if boxes.all else boxes


@dataclass(frozen=True)
class DetectionPatch:
    """The rectangle |x| <= half_extent_m[0], |y| <= half_extent_m[1] [m] of each sample's
    LiDAR frame; lidar_from_global: sample token -> (4, 4) global -> LiDAR transform."""

    half_extent_m: tuple[float, float]
    lidar_from_global: Mapping[str, np.ndarray]


def _in_patch(boxes: Any, patch: DetectionPatch) -> Any:
    """`boxes` (devkit EvalBoxes, global frame) with only the boxes whose centre lies in the
    patch (in place, as the devkit's own filters)."""
    hx, hy = patch.half_extent_m
    for token in boxes.sample_tokens:
        kept = boxes[token]
        if not kept:
            continue
        xyz1 = np.array([[*b.translation, 1.0] for b in kept])
        local = xyz1 @ np.asarray(patch.lidar_from_global[token]).T
        inside = (np.abs(local[:, 0]) <= hx) & (np.abs(local[:, 1]) <= hy)
        boxes.boxes[token] = [b for b, ok in zip(kept, inside, strict=True) if ok]
    return boxes


class _SampleTokenEval(DetectionEval):
    """`DetectionEval` on the given sample tokens instead of a split's (module docstring)."""

    def __init__(
        self,
        nusc: NuScenes,
        config: Any,
        result_path: Path,
        sample_tokens: Sequence[str],
        output_dir: Path,
        patch: DetectionPatch | None = None,
    ) -> None:
        self.nusc, self.cfg, self.verbose = nusc, config, False
        self.result_path, self.output_dir = str(result_path), str(output_dir)
        self.eval_set = "sample_tokens"
        tokens = list(sample_tokens)
        with open(result_path, encoding="utf-8") as f:
            submitted = set(json.load(f)["results"])
        missing = [t for t in tokens if t not in submitted]
        if missing:
            raise ValueError(
                f"{result_path}: no results for {len(missing)} samples, e.g. {missing[0]!r}"
            )
        self.pred_boxes, self.meta = load_prediction_of_sample_tokens(
            self.result_path, config.max_boxes_per_sample, DetectionBox, tokens, verbose=False
        )
        gt = load_gt_of_sample_tokens(nusc, tokens, DetectionBox, verbose=False)
        self.pred_boxes = _filtered(nusc, self.pred_boxes, config.class_range)
        self.gt_boxes = _filtered(nusc, gt, config.class_range)
        if patch is not None:
            self.pred_boxes = _in_patch(self.pred_boxes, patch)
            self.gt_boxes = _in_patch(self.gt_boxes, patch)
        self.sample_tokens = self.gt_boxes.sample_tokens


def evaluate_detection(
    nusc: NuScenes,
    submission_path: str | Path,
    sample_tokens: Sequence[str],
    out_dir: str | Path,
    config_name: str = "detection_cvpr_2019",
    patch: DetectionPatch | None = None,
    summary_name: str = SUMMARY_FILE,
) -> DetectionResult:
    """Evaluate the submission JSON on `sample_tokens` with the devkit's `config_name` config
    (and, with `patch`, on the boxes inside it only: module docstring).

    The submission must hold results for every token (more are ignored). Writes the devkit's
    summary (its `serialize()` plus the submission's meta) as `summary_name` into `out_dir`.
    Raises ValueError for no tokens or missing results.
    """
    if not sample_tokens:
        raise ValueError("evaluate_detection: no sample tokens to evaluate")
    cfg = config_factory(config_name)
    out = Path(out_dir)
    with quiet():
        ev = _SampleTokenEval(nusc, cfg, Path(submission_path), sample_tokens, out, patch)
        metrics, _ = ev.evaluate()
    summary = metrics.serialize()
    summary["meta"] = dict(ev.meta)
    atomic_write_json(out / summary_name, summary, indent=2)
    class_names = list(cfg.class_names)
    return DetectionResult(
        nds=float(metrics.nd_score),
        mean_ap=float(metrics.mean_ap),
        class_ap={c: float(v) for c, v in metrics.mean_dist_aps.items()},
        tp_errors={TP_ERROR_NAMES[k]: float(v) for k, v in metrics.tp_errors.items()},
        class_tp_errors={
            c: {k: float(metrics.get_label_tp(c, k)) for k in TP_ERROR_NAMES} for c in class_names
        },
        samples=len(sample_tokens),
        gt_boxes=len(ev.gt_boxes.all),
        pred_boxes=len(ev.pred_boxes.all),
        class_gt={c: sum(b.detection_name == c for b in ev.gt_boxes.all) for c in class_names},
    )
