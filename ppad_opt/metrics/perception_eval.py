"""The network's other outputs scored as PPAD's Table 3: detection, map, motion.

Given the evaluated samples as (cache index, PlanRecord) pairs:

- detection (records whose `agent_forecasts` carry `detection_score`): the forecasts exported
  to a nuScenes submission (`detection_export`) and scored by the devkit on exactly those
  samples (`detection_eval`): NDS, mAP, per-class AP, mATE/mASE/mAOE/mAVE/mAAE; and again on
  the boxes inside the perception patch (`PerceptionConfig.detection_patch_m`, VAD's
  pc_range), since the devkit's 30-50 m class ranges reach past a BEV model's grid;
- map (records with `map_vectors`): MapTR Chamfer AP at 0.5 / 1.0 / 1.5 m against the cache's
  GT map vectors (`map_ap`);
- motion (records with `agent_forecasts`): VAD's minADE / minFDE / MR / EPA of the forecast
  modes of predictions matched to GT agents at t0 (`motion_eval`: Hungarian on centre
  distance <= 2 m among dynamic classes, score > 0.6, perception range; vehicle and
  pedestrian groups).

`gt_perception_records` builds records whose perception IS the ground truth; with
`attributes=gt_attributes(...)` they score NDS = mAP = map mAP = 1 and zero motion error
(without, mAAE measures the speed rule for attributes against the world's GT attributes).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from nuscenes.nuscenes import NuScenes

from ppad_opt.data.cache import Cache
from ppad_opt.geometry import invert_rigid
from ppad_opt.metrics.detection_eval import (
    DetectionPatch,
    DetectionResult,
    evaluate_detection,
    load_nuscenes,
)
from ppad_opt.metrics.detection_export import forecasts_to_boxes, write_submission
from ppad_opt.metrics.map_ap import MapAPAccumulator, MapAPConfig, MapAPResult
from ppad_opt.metrics.motion_eval import MotionEvalAccumulator, MotionEvalConfig, MotionGroupResult
from ppad_opt.plans.format import PLAN_STEP_S, AgentForecasts, MapVectors, PlanRecord
from ppad_opt.types import SampleRecord

__all__ = [
    "DETECTION_DIR",
    "PerceptionConfig",
    "PerceptionResult",
    "gt_attributes",
    "gt_perception_records",
    "perception_metrics",
]

DETECTION_DIR = "detection"  # under out_dir: submission.json, metrics_summary.json


@dataclass(frozen=True)
class PerceptionConfig:
    """detection_config: devkit config name; detection_patch_m: (|x|, |y|) [m] half extents
    of the LiDAR-frame patch detection is also scored in (None: not); map_ap / motion: the
    parts' constants."""

    detection_config: str = "detection_cvpr_2019"
    detection_patch_m: tuple[float, float] | None = (15.0, 30.0)
    map_ap: MapAPConfig = field(default_factory=MapAPConfig)
    motion: MotionEvalConfig = field(default_factory=MotionEvalConfig)


def _fmt(x: float, digits: int = 3) -> str:
    return "  n/a" if math.isnan(x) else f"{x:.{digits}f}"


@dataclass(frozen=True)
class PerceptionResult:
    """The parts that could be scored (None otherwise) and the sample count of each;
    detection_in_patch: detection on the boxes inside `PerceptionConfig.detection_patch_m`."""

    detection: DetectionResult | None
    map_ap: MapAPResult | None
    motion: dict[str, MotionGroupResult] | None
    samples: dict[str, int]
    detection_in_patch: DetectionResult | None = None

    def to_dict(self) -> dict[str, Any]:
        """{"samples": {"detection", "map", "motion"}, "detection": {...} | None,
        "detection_in_patch": {...} | None, "map": {...} | None, "motion": {"vehicle": {...},
        "pedestrian": {...}} | None}."""
        patch = self.detection_in_patch
        return {
            "samples": dict(self.samples),
            "detection": None if self.detection is None else self.detection.to_dict(),
            "detection_in_patch": None if patch is None else patch.to_dict(),
            "map": None if self.map_ap is None else self.map_ap.to_dict(),
            "motion": None
            if self.motion is None
            else {k: v.to_dict() for k, v in self.motion.items()},
        }

    def format_lines(self) -> list[str]:
        """A console table (<= 100 characters a line)."""
        s = self.samples
        lines = [
            f"perception (samples: detection {s['detection']}, map {s['map']}, "
            f"motion {s['motion']})"
        ]
        if self.detection is not None:
            d = self.detection
            errs = "  ".join(f"{k} {_fmt(v)}" for k, v in d.tp_errors.items())
            lines.append(f"  detection  NDS {_fmt(d.nds, 4)}  mAP {_fmt(d.mean_ap, 4)}  {errs}")
            aps = [f"{c} {_fmt(v)}" for c, v in d.class_ap.items()]
            for k in range(0, len(aps), 5):
                lines.append("    AP  " + "  ".join(aps[k : k + 5]))
        if self.detection_in_patch is not None:
            d = self.detection_in_patch
            lines.append(f"  in patch   NDS {_fmt(d.nds, 4)}  mAP {_fmt(d.mean_ap, 4)}  "
                         f"({d.gt_boxes} GT boxes inside the perception patch)")  # fmt: skip
        if self.map_ap is not None:
            m = self.map_ap
            ths = "/".join(f"{t:g}" for t in m.thresholds_m)
            lines.append(f"  map        mAP {_fmt(m.mean_ap, 4)}  (AP at {ths} m)")
            for c, aps_c in m.ap.items():
                per = "/".join(_fmt(v) for v in aps_c)
                lines.append(f"    {c:<13} {per}  mean {_fmt(m.class_ap(c))}  GT {m.num_gt[c]}")
        if self.motion is not None:
            lines.append("  motion     minADE [m]  minFDE [m]  MR      EPA     matched  GT(full)")
            for name, g in self.motion.items():
                lines.append(
                    f"    {name:<10} {_fmt(g.min_ade_m):>9}  {_fmt(g.min_fde_m):>10}  "
                    f"{_fmt(g.miss_rate):<6}  {_fmt(g.epa):<6}  {g.ade_agents:>7}  {g.gt_full:>8}"
                )
        return lines


def _check_token(cache: Cache, i: int, record: PlanRecord) -> None:
    if cache.tokens[i] != record.sample_token:
        raise ValueError(
            f"cache sample {i} is {cache.tokens[i]!r}, the plan record {record.sample_token!r}"
        )


def perception_metrics(
    cache: Cache,
    tokens_and_records: Sequence[tuple[int, PlanRecord]],
    out_dir: str | Path,
    cfg: PerceptionConfig | None = None,
    *,
    attributes: Mapping[str, Sequence[str]] | None = None,
    nusc: NuScenes | None = None,
) -> PerceptionResult | None:
    """Score the records' forecasts and map vectors (module docstring); None if none has any.

    attributes: sample token -> per-agent attribute names overriding the speed rule of
    `detection_export` (`gt_attributes` for GT records); nusc: an already loaded
    `NuScenes` of the cache's dataroot and version (loaded from the manifest otherwise).
    Writes `out_dir/detection/{submission,metrics_summary}.json` when detection is scored.
    """
    cfg = cfg or PerceptionConfig()
    det: dict[str, list[dict[str, Any]]] = {}
    map_acc = MapAPAccumulator(cfg.map_ap)
    motion_acc = MotionEvalAccumulator(cfg.motion)
    counts = {"detection": 0, "map": 0, "motion": 0}
    lidar_from_global: dict[str, np.ndarray] = {}
    for i, rec in tokens_and_records:
        _check_token(cache, i, rec)
        fc, mv = rec.agent_forecasts, rec.map_vectors
        if fc is None and mv is None:
            continue
        gt = cache.record(i)
        if fc is not None:
            counts["motion"] += 1
            motion_acc.add(fc, gt.agents, gt.agent_futures)
            if fc.detection_score is not None:
                counts["detection"] += 1
                attrs = None if attributes is None else attributes.get(rec.sample_token)
                global_from_lidar = gt.ego_to_global @ gt.lidar_to_ego
                det[rec.sample_token] = forecasts_to_boxes(
                    rec.sample_token, fc, global_from_lidar, attrs, PLAN_STEP_S
                )
                lidar_from_global[rec.sample_token] = np.asarray(invert_rigid(global_from_lidar))
        if mv is not None:
            counts["map"] += 1
            g = gt.map_vectors
            map_acc.add(mv.points_m, mv.label, mv.score, g.points_m, g.label)
    if not any(counts.values()):
        return None
    detection = in_patch = None
    if det:
        folder = Path(out_dir) / DETECTION_DIR
        path = write_submission(folder / "submission.json", det)
        if nusc is None:
            nusc = load_nuscenes(cache.manifest["dataroot"], cache.manifest["version"])
        detection = evaluate_detection(nusc, path, list(det), folder, cfg.detection_config)
        if cfg.detection_patch_m is not None:
            patch = DetectionPatch(cfg.detection_patch_m, lidar_from_global)
            in_patch = evaluate_detection(nusc, path, list(det), folder, cfg.detection_config,
                                          patch, "metrics_summary_in_patch.json")  # fmt: skip
    return PerceptionResult(
        detection=detection,
        detection_in_patch=in_patch,
        map_ap=map_acc.result() if counts["map"] else None,
        motion=motion_acc.result() if counts["motion"] else None,
        samples=counts,
    )


def _gt_rows(record: SampleRecord) -> np.ndarray:
    """The agents the devkit evaluates: the 10 classes, >= 1 LiDAR point (the world writes no
    radar points; on real nuScenes the devkit also keeps radar-only boxes)."""
    a = record.agents
    return np.flatnonzero((a.label >= 0) & (a.num_lidar_pts > 0))


def gt_perception_records(cache: Cache, indices: Sequence[int]) -> list[PlanRecord]:
    """Plan records (GT ego plan and command) whose forecasts and map vectors are the GT.

    Agents of `_gt_rows`: GT boxes, GT velocity (0 where the devkit has none), one mode = the
    GT future (invalid steps hold the last known position) with probability 1; map vectors:
    the cache's, score 1. Detection scores fall from 1 to just above 0.9 in record order
    instead of all being 1: with tied scores the devkit's TP-error interpolation sees only the
    first box of each class, so the check that GT has zero TP errors would be empty.
    """
    records = [cache.record(int(i)) for i in indices]
    rows = [_gt_rows(r) for r in records]
    total = max(sum(len(x) for x in rows), 1)
    start = 0
    out = []
    for r, pick in zip(records, rows, strict=True):
        a, n = r.agents, len(pick)
        velocity = a.velocity_mps[pick]
        forecasts = AgentForecasts(
            center_m=a.center_m[pick], size_wlh_m=a.size_wlh_m[pick], yaw_rad=a.yaw_rad[pick],
            label=a.label[pick].astype(np.int64),
            modes_xy=r.agent_futures.xy[pick][:, None], scores=np.ones((n, 1)),
            velocity_mps=np.where(np.isfinite(velocity), velocity, 0.0),
            detection_score=1.0 - 0.1 * (start + np.arange(n)) / total,
        )  # fmt: skip
        start += n
        m = r.map_vectors
        maps = MapVectors(points_m=m.points_m, label=m.label.astype(np.int64),
                          score=np.ones(len(m)))  # fmt: skip
        out.append(
            PlanRecord(
                sample_token=r.sample_token,
                command=r.command,
                ego_plan=r.ego_future.xy.copy(),
                agent_forecasts=forecasts,
                map_vectors=maps,
            )
        )
    return out


def gt_attributes(cache: Cache, indices: Sequence[int]) -> dict[str, tuple[str, ...]]:
    """Sample token -> the GT attribute names of the agents of `gt_perception_records`."""
    out = {}
    for i in indices:
        r = cache.record(int(i))
        out[r.sample_token] = tuple(r.agents.attribute[j] for j in _gt_rows(r).tolist())
    return out
