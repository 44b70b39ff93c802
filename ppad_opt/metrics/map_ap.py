"""Vectorised-map average precision with Chamfer matching, as MapTR evaluates it.

Per `MapClass` (divider, ped_crossing, boundary) and threshold tau (0.5 / 1.0 / 1.5 m):

- every polyline, predicted or GT, is resampled to `num_points` points evenly spaced along its
  length (MapTR evaluates with 100);
- Chamfer(a, b) = (mean_i min_j |a_i - b_j| + mean_j min_i |a_i - b_j|) / 2 [m] (MapTR
  `custom_polyline_score`);
- in each sample, predictions of the class are visited by descending score; a prediction is a
  true positive if its nearest GT of the class (over all of them, matched or not) is within tau
  and not yet taken, otherwise a false positive. As MapTR `custom_tpfp_gen`, a prediction
  whose nearest GT is already taken does not fall back to the next nearest one;
- over all samples, the flags are sorted by score; recall = TP / #GT, precision = TP / (TP +
  FP), and AP is the area under the precision envelope (VOC 'area' mode, mmdet
  `average_precision`, which MapTR calls).

A class without GT has AP NaN and is left out of the means (mmdet `eval_map` averages the
classes with GT). `mean_ap` = mean over classes of the class AP averaged over the thresholds.
Positions are in the planning frame [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ppad_opt.types import MapClass

__all__ = [
    "MAP_CLASS_NAMES",
    "MapAPAccumulator",
    "MapAPConfig",
    "MapAPResult",
    "average_precision",
    "chamfer_distance",
    "chamfer_matrix",
    "match_predictions",
    "resample_polyline",
]

MAP_CLASS_NAMES: tuple[str, ...] = tuple(c.name.lower() for c in MapClass)


@dataclass(frozen=True)
class MapAPConfig:
    """thresholds_m: [m] Chamfer thresholds (MapTR); num_points: resampling per polyline."""

    thresholds_m: tuple[float, ...] = (0.5, 1.0, 1.5)
    num_points: int = 100

    def __post_init__(self) -> None:
        if not self.thresholds_m or any(not t > 0 for t in self.thresholds_m):
            raise ValueError(f"thresholds_m: expected positive values, got {self.thresholds_m}")
        if self.num_points < 2:
            raise ValueError(f"num_points: expected >= 2, got {self.num_points}")


def resample_polyline(points: np.ndarray, num_points: int) -> np.ndarray:
    """(P, 2) polyline [m] -> (num_points, 2) points evenly spaced along its length.

    The first and last points are kept; a polyline of zero length gives its first point
    repeated. Raises ValueError for non-finite or missing points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0 or not np.isfinite(pts).all():
        raise ValueError(f"resample_polyline: expected finite (P, 2) points, got {pts.shape}")
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=-1))])
    if arc[-1] <= 0.0:
        return np.repeat(pts[:1], num_points, axis=0)
    s = np.linspace(0.0, arc[-1], num_points)
    return np.stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])], axis=-1)


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance [m] of point sets a (Na, 2) and b (Nb, 2) (module docstring)."""
    d = np.linalg.norm(np.asarray(a, float)[:, None] - np.asarray(b, float)[None], axis=-1)
    return float((d.min(axis=1).mean() + d.min(axis=0).mean()) / 2.0)


def chamfer_matrix(
    pred: np.ndarray, gt: np.ndarray, max_distance_m: float = math.inf
) -> np.ndarray:
    """(N, G) Chamfer distances [m] of resampled polylines pred (N, K, 2) and gt (G, K', 2).

    A pair whose bounding boxes lie farther apart than max_distance_m gets inf without being
    computed: its Chamfer distance is at least its closest point distance, so at least that gap.
    """
    out = np.full((pred.shape[0], gt.shape[0]), np.inf)
    lo_p, hi_p, lo_g, hi_g = pred.min(1), pred.max(1), gt.min(1), gt.max(1)
    gap = np.maximum(np.maximum(lo_g[None] - hi_p[:, None], lo_p[:, None] - hi_g[None]), 0.0)
    near = np.linalg.norm(gap, axis=-1) <= max_distance_m  # (N, G)
    for g in range(gt.shape[0]):
        rows = np.flatnonzero(near[:, g])
        if rows.size:
            diff = pred[rows][:, :, None] - gt[g][None, None]  # (n, K, K', 2)
            d2 = np.einsum("...i,...i->...", diff, diff)
            ab, ba = np.sqrt(d2.min(axis=2)).mean(1), np.sqrt(d2.min(axis=1)).mean(1)
            out[rows, g] = (ab + ba) / 2.0
    return out


def match_predictions(dist: np.ndarray, scores: np.ndarray, threshold_m: float) -> np.ndarray:
    """(N,) bool true positives of one sample and class (MapTR rule, module docstring).

    dist: (N, G) Chamfer distances [m]; scores: (N,) confidences.
    """
    n, g = dist.shape
    tp = np.zeros(n, dtype=bool)
    if g == 0:
        return tp
    nearest, nearest_d = dist.argmin(axis=1), dist.min(axis=1)
    taken = np.zeros(g, dtype=bool)
    for i in np.argsort(-scores, kind="stable"):
        if nearest_d[i] <= threshold_m and not taken[nearest[i]]:
            taken[nearest[i]] = True
            tp[i] = True
    return tp


def average_precision(recall: np.ndarray, precision: np.ndarray) -> float:
    """Area under the precision envelope (VOC 'area' mode) of a recall-ordered PR curve."""
    mrec = np.concatenate([[0.0], np.asarray(recall, float), [1.0]])
    mpre = np.concatenate([[0.0], np.asarray(precision, float), [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    step = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[step + 1] - mrec[step]) * mpre[step + 1]))


@dataclass(frozen=True)
class MapAPResult:
    """ap[class][i]: AP at thresholds_m[i] (NaN for a class without GT); num_gt / num_pred
    per class name."""

    thresholds_m: tuple[float, ...]
    ap: dict[str, tuple[float, ...]]
    num_gt: dict[str, int]
    num_pred: dict[str, int]

    def class_ap(self, name: str) -> float:
        """The class's AP averaged over the thresholds (NaN without GT)."""
        return float(np.mean(self.ap[name]))

    @property
    def mean_ap(self) -> float:
        """Mean over the classes with GT of `class_ap` (NaN if no class has GT)."""
        aps = [self.class_ap(c) for c in self.ap if self.num_gt[c] > 0]
        return float(np.mean(aps)) if aps else math.nan

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: {"mean_ap", "class_ap", "ap": {class: {"0.5": ...}}, "num_gt",
        "num_pred", "thresholds_m"} (NaN -> None)."""

        def fix(x: float) -> float | None:
            return None if math.isnan(x) else x

        return {
            "mean_ap": fix(self.mean_ap),
            "class_ap": {c: fix(self.class_ap(c)) for c in self.ap},
            "ap": {
                c: {f"{t:g}": fix(v) for t, v in zip(self.thresholds_m, aps, strict=True)}
                for c, aps in self.ap.items()
            },
            "num_gt": dict(self.num_gt),
            "num_pred": dict(self.num_pred),
            "thresholds_m": list(self.thresholds_m),
        }


class MapAPAccumulator:
    """Collects per-sample TP flags and scores per class and threshold (mergeable)."""

    def __init__(self, cfg: MapAPConfig | None = None) -> None:
        self.cfg = cfg or MapAPConfig()
        k = len(MAP_CLASS_NAMES)
        self.num_gt = np.zeros(k, dtype=np.int64)
        self.scores: list[list[np.ndarray]] = [[] for _ in range(k)]
        self.tp: list[list[np.ndarray]] = [[] for _ in range(k)]  # (N, thresholds) bool

    def _resampled(self, points: np.ndarray) -> np.ndarray:
        return np.stack([resample_polyline(p, self.cfg.num_points) for p in points]).reshape(
            len(points), self.cfg.num_points, 2
        )

    def add(
        self,
        pred_points: npt.ArrayLike,
        pred_labels: npt.ArrayLike,
        pred_scores: npt.ArrayLike,
        gt_points: npt.ArrayLike,
        gt_labels: npt.ArrayLike,
    ) -> None:
        """One sample: predictions (N, P, 2) [m] with labels (N,) `MapClass` and scores (N,),
        GT (G, P', 2) with labels (G,). ValueError for an unknown label."""
        p_labels, g_labels = np.asarray(pred_labels), np.asarray(gt_labels)
        p_points, g_points = np.asarray(pred_points), np.asarray(gt_points)
        for labels, what in ((p_labels, "prediction"), (g_labels, "GT")):
            bad = labels[(labels < 0) | (labels >= len(MAP_CLASS_NAMES))]
            if bad.size:
                raise ValueError(f"map {what} label {int(bad[0])} is not a MapClass")
        scores_all = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
        for c in range(len(MAP_CLASS_NAMES)):
            p_idx, g_idx = np.flatnonzero(p_labels == c), np.flatnonzero(g_labels == c)
            self.num_gt[c] += g_idx.size
            if p_idx.size == 0:
                continue
            pred = self._resampled(p_points[p_idx])
            if g_idx.size:
                gts = self._resampled(g_points[g_idx])
                dist = chamfer_matrix(pred, gts, max(self.cfg.thresholds_m))
            else:
                dist = np.zeros((p_idx.size, 0))
            scores = scores_all[p_idx]
            flags = [match_predictions(dist, scores, t) for t in self.cfg.thresholds_m]
            self.scores[c].append(scores)
            self.tp[c].append(np.stack(flags, axis=-1))

    def merge(self, other: MapAPAccumulator) -> None:
        """Add another accumulator's samples (same config)."""
        self.num_gt += other.num_gt
        for c in range(len(MAP_CLASS_NAMES)):
            self.scores[c] += other.scores[c]
            self.tp[c] += other.tp[c]

    def result(self) -> MapAPResult:
        """AP per class and threshold over all samples added."""
        nt = len(self.cfg.thresholds_m)
        ap: dict[str, tuple[float, ...]] = {}
        num_pred: dict[str, int] = {}
        for c, name in enumerate(MAP_CLASS_NAMES):
            scores = np.concatenate(self.scores[c]) if self.scores[c] else np.zeros(0)
            tp = np.concatenate(self.tp[c]) if self.tp[c] else np.zeros((0, nt), dtype=bool)
            num_pred[name] = int(scores.size)
            if self.num_gt[c] == 0:
                ap[name] = (math.nan,) * nt
                continue
            order = np.argsort(-scores, kind="stable")
            tps = np.cumsum(tp[order], axis=0)  # (N, thresholds)
            fps = np.cumsum(~tp[order], axis=0)
            recall = tps / self.num_gt[c]
            precision = tps / np.maximum(tps + fps, np.finfo(np.float64).eps)
            ap[name] = tuple(average_precision(recall[:, k], precision[:, k]) for k in range(nt))
        num_gt = {n: int(self.num_gt[c]) for c, n in enumerate(MAP_CLASS_NAMES)}
        return MapAPResult(tuple(self.cfg.thresholds_m), ap, num_gt, num_pred)
