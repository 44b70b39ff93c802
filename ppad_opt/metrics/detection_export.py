"""Planning-frame agent forecasts -> the nuScenes detection submission format.

One box per forecast agent (the devkit's `DetectionBox.serialize` keys, less the GT-only ones):

    {"sample_token", "translation": [x, y, z] global [m], "size": [w, l, h] [m],
     "rotation": [w, x, y, z] global quaternion, "velocity": [vx, vy] global [m/s],
     "detection_name", "detection_score", "attribute_name"}

The planning frame is LiDAR_TOP of the sample's keyframe (`global_from_lidar = ego_to_global @
lidar_to_ego`, slightly tilted against the ground). Centres move with the full transform.
Boxes are upright in the global frame, as nuScenes annotates them: the global heading is the
horizontal direction whose planning-frame xy part points along `yaw_rad`, and the global
velocity the horizontal one whose planning-frame xy part is the forecast's (the exact inverse
of the converter, which rotates global vectors into the planning frame and drops z). Velocity:
the forecast's `velocity_mps`; without it, the displacement to the most likely mode's first
step over `step_s`; a non-finite velocity is written as 0 (the submission is strict JSON; a GT
box without velocity gives no velocity error anyway).

Attributes: the network predicts none, so they follow the convention of mmdet3d's
`NuScenesDataset._format_bbox`, which VAD (and so PPAD's Table 3) submits: moving (speed >
0.2 m/s) vehicles are `vehicle.moving`, moving cycles `cycle.with_rider`; a still pedestrian is
`pedestrian.standing`, a still bus `vehicle.stopped`; anything else takes the class default
(`DEFAULT_ATTRIBUTE`). Attributes passed in must be ones the devkit allows for the class
(`detection_name_to_rel_attributes`). Speeds cannot tell `vehicle.stopped` from
`vehicle.parked`, so ground truth scores 0 attribute error only when its own attributes are
passed (`attributes=`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from nuscenes.eval.detection.utils import detection_name_to_rel_attributes

from ppad_opt.atomic import atomic_write_json
from ppad_opt.geometry import transform_points, yaw_to_quaternion
from ppad_opt.plans.parts import AgentForecasts
from ppad_opt.types import DetectionClass

__all__ = [
    "DEFAULT_ATTRIBUTE",
    "MOVING_SPEED_MPS",
    "SUBMISSION_META",
    "attribute_name",
    "forecasts_to_boxes",
    "write_submission",
]

MOVING_SPEED_MPS = 0.2  # [m/s] mmdet3d `_format_bbox`: above it a box counts as moving

# mmdet3d `NuScenesDataset.DefaultAttribute` (VAD's dataset inherits it).
DEFAULT_ATTRIBUTE: dict[str, str] = {
    "car": "vehicle.parked",
    "pedestrian": "pedestrian.moving",
    "trailer": "vehicle.parked",
    "truck": "vehicle.parked",
    "bus": "vehicle.moving",
    "motorcycle": "cycle.without_rider",
    "construction_vehicle": "vehicle.parked",
    "bicycle": "cycle.without_rider",
    "barrier": "",
    "traffic_cone": "",
}
_MOVING_VEHICLES = ("car", "construction_vehicle", "bus", "truck", "trailer")

# The camera-only modality, as VAD / PPAD submit.
SUBMISSION_META: dict[str, bool] = {
    "use_camera": True,
    "use_lidar": False,
    "use_radar": False,
    "use_map": False,
    "use_external": False,
}


def attribute_name(detection_name: str, speed_mps: float) -> str:
    """The attribute of a predicted box of class `detection_name` moving at `speed_mps`."""
    if detection_name not in DEFAULT_ATTRIBUTE:
        raise ValueError(f"unknown detection name {detection_name!r}")
    if speed_mps > MOVING_SPEED_MPS:
        if detection_name in _MOVING_VEHICLES:
            return "vehicle.moving"
        if detection_name in ("bicycle", "motorcycle"):
            return "cycle.with_rider"
    elif detection_name == "pedestrian":
        return "pedestrian.standing"
    elif detection_name == "bus":
        return "vehicle.stopped"
    return DEFAULT_ATTRIBUTE[detection_name]


def _horizontal(global_from_lidar_rot: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(A, 3) global vectors with zero global z whose planning-frame xy part is `xy` (A, 2).

    The exact inverse of rotating a horizontal global vector into the (slightly tilted)
    planning frame and dropping its z, as the converter does for headings and velocities:
    v = R (x, y, w) with w chosen so that v_z = 0.
    """
    R = global_from_lidar_rot
    flat = np.concatenate([xy, np.zeros((xy.shape[0], 1))], axis=-1) @ R.T
    return flat - (flat[:, 2:] / R[2, 2]) * R[:, 2][None]


def _velocities(forecasts: AgentForecasts, step_s: float) -> np.ndarray:
    """(A, 2) planning-frame velocities [m/s], non-finite ones as 0."""
    if forecasts.velocity_mps is not None:
        v = np.asarray(forecasts.velocity_mps, dtype=np.float64).reshape(-1, 2)
    else:
        modes = np.asarray(forecasts.modes_xy, dtype=np.float64)
        a = modes.shape[0]
        if modes.ndim != 4 or modes.shape[1] == 0 or modes.shape[2] == 0:
            return np.zeros((a, 2))
        best = np.asarray(forecasts.scores, dtype=np.float64).argmax(-1)
        first = modes[np.arange(a), best, 0]  # (A, 2)
        v = (first - np.asarray(forecasts.center_m)[:, :2]) / step_s
    return np.where(np.isfinite(v), v, 0.0)


def forecasts_to_boxes(
    sample_token: str,
    forecasts: AgentForecasts,
    global_from_lidar: np.ndarray,
    attributes: Sequence[str] | None = None,
    step_s: float = 0.5,
) -> list[dict[str, Any]]:
    """Submission boxes of one sample's A forecast agents.

    global_from_lidar: (4, 4) maps planning-frame points to global [m]; attributes: (A,)
    attribute names to use instead of the speed rule (e.g. the GT's), "" for none;
    step_s: [s] time of the first forecast step. The agents must carry `detection_score`.
    Raises ValueError naming the agent for a label outside `DetectionClass`, a missing
    detection score or an attribute the devkit does not allow for the class.
    """
    if forecasts.detection_score is None:
        raise ValueError(f"sample {sample_token!r}: agent_forecasts carry no detection_score")
    center = np.asarray(forecasts.center_m, dtype=np.float64).reshape(-1, 3)
    a = center.shape[0]
    yaw = np.asarray(forecasts.yaw_rad, dtype=np.float64).reshape(a)
    size = np.asarray(forecasts.size_wlh_m, dtype=np.float64).reshape(a, 3)
    labels = np.asarray(forecasts.label).reshape(a)
    scores = np.asarray(forecasts.detection_score, dtype=np.float64).reshape(a)
    if attributes is not None and len(attributes) != a:
        raise ValueError(f"sample {sample_token!r}: {len(attributes)} attributes for {a} agents")
    T = np.asarray(global_from_lidar, dtype=np.float64)
    translation = np.asarray(transform_points(T, center))
    bad = ~(np.isfinite(center).all(-1) & np.isfinite(size).all(-1) & np.isfinite(yaw))
    if bad.any():
        raise ValueError(f"sample {sample_token!r}, agent {int(np.argmax(bad))}: non-finite box")
    R = T[:3, :3]
    heading = _horizontal(R, np.stack([np.cos(yaw), np.sin(yaw)], axis=-1))
    rotation = np.asarray(yaw_to_quaternion(np.arctan2(heading[:, 1], heading[:, 0])))
    v_lidar = _velocities(forecasts, step_s)
    velocity = _horizontal(R, v_lidar)[:, :2]
    speed = np.linalg.norm(v_lidar, axis=-1)
    names = [c.detection_name for c in DetectionClass]
    boxes = []
    for i in range(a):
        label = int(labels[i])
        if not 0 <= label < len(names):
            raise ValueError(f"sample {sample_token!r}, agent {i}: label {label} is not a class")
        name = names[label]
        attr = attribute_name(name, float(speed[i])) if attributes is None else attributes[i]
        if attr and attr not in detection_name_to_rel_attributes(name):
            raise ValueError(
                f"sample {sample_token!r}, agent {i}: attribute {attr!r} is not one of {name}'s"
            )
        if not np.isfinite(scores[i]):
            raise ValueError(f"sample {sample_token!r}, agent {i}: detection_score {scores[i]}")
        boxes.append(
            {
                "sample_token": sample_token,
                "translation": translation[i].tolist(),
                "size": size[i].tolist(),
                "rotation": rotation[i].tolist(),
                "velocity": velocity[i].tolist(),
                "detection_name": name,
                "detection_score": float(scores[i]),
                "attribute_name": attr,
            }
        )
    return boxes


def write_submission(
    path: str | Path,
    results: Mapping[str, list[dict[str, Any]]],
    meta: Mapping[str, bool] | None = None,
) -> Path:
    """Atomically write `{"meta": meta, "results": {sample_token: [box, ...]}}` (strict JSON).

    meta defaults to `SUBMISSION_META` (camera only). Returns the path.
    """
    payload = {"meta": dict(SUBMISSION_META if meta is None else meta), "results": dict(results)}
    return atomic_write_json(path, payload)
