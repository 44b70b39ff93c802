"""Annotated agents of a keyframe, their futures and the boxes of future keyframes.

The annotations of one scene are read from the devkit once (`SceneAnnotations`, global frame)
and then moved into each keyframe's planning frame (LiDAR_TOP: x right, y forward, z up) with
array operations. Only the 10 detection classes are kept, mapped by category *name* with the
devkit's `category_to_detection_name` (../shared/research/world_facts.md §4).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from nuscenes.eval.detection.utils import category_to_detection_name
from nuscenes.nuscenes import NuScenes

from ppad_opt.data.stable_atan2 import atan2
from ppad_opt.geometry import quaternion_to_matrix
from ppad_opt.types import AgentBoxes, AgentFutures, DetectionClass, FutureBoxes

__all__ = [
    "VISIBILITY_LEVELS",
    "SceneAnnotations",
    "agent_boxes",
    "agent_futures",
    "detection_label",
    "future_boxes",
]

# visibility.json `level` -> our integer level (0 = unknown).
VISIBILITY_LEVELS: dict[str, int] = {"v0-40": 1, "v40-60": 2, "v60-80": 3, "v80-100": 4}
_LABELS: dict[str, int] = {c.detection_name: int(c) for c in DetectionClass}


def detection_label(category_name: str) -> int:
    """`DetectionClass` index of a nuScenes category name, -1 outside the 10 classes."""
    name = category_to_detection_name(category_name)
    return -1 if name is None else _LABELS[name]


@dataclass(frozen=True)
class SceneAnnotations:
    """The detection-class annotations of one scene, N rows, in the global frame.

    keyframe: (N,) position of the annotation's sample in the scene's keyframe chain;
    center: (N, 3) [m]; heading: (N, 3) unit length axis of the box; size_wlh: (N, 3) [m];
    velocity: (N, 3) [m/s] from `NuScenes.box_velocity` (NaN where it has none);
    label, num_lidar_pts, visibility: (N,) int; next_row: (N,) row of the instance's next
    annotation, -1 at the end of its track; rows_of_keyframe[k]: rows of keyframe k.
    """

    token: tuple[str, ...]
    instance_token: tuple[str, ...]
    category: tuple[str, ...]
    attribute: tuple[str, ...]
    keyframe: np.ndarray
    center: np.ndarray
    heading: np.ndarray
    size_wlh: np.ndarray
    velocity: np.ndarray
    label: np.ndarray
    num_lidar_pts: np.ndarray
    visibility: np.ndarray
    next_row: np.ndarray
    rows_of_keyframe: tuple[np.ndarray, ...]

    @staticmethod
    def from_nusc(
        nusc: NuScenes, sample_tokens: Sequence[str], max_time_diff_s: float = 1.5
    ) -> SceneAnnotations:
        """Read the annotations of the keyframes `sample_tokens` (the scene's chain, in order)."""
        visibility = {
            v["token"]: VISIBILITY_LEVELS.get(v.get("level", ""), 0) for v in nusc.visibility
        }
        records, keyframes, labels = [], [], []
        for k, token in enumerate(sample_tokens):
            for ann_token in nusc.get("sample", token)["anns"]:
                ann = nusc.get("sample_annotation", ann_token)
                label = detection_label(ann["category_name"])
                if label >= 0:
                    records.append(ann)
                    keyframes.append(k)
                    labels.append(label)
        n = len(records)
        row_of = {ann["token"]: i for i, ann in enumerate(records)}
        attribute = []
        for ann in records:
            tokens = ann.get("attribute_tokens") or []
            attribute.append(nusc.get("attribute", tokens[0])["name"] if tokens else "")
        quats = np.array([ann["rotation"] for ann in records], dtype=np.float64).reshape(n, 4)
        keyframe = np.array(keyframes, dtype=np.int64)
        return SceneAnnotations(
            token=tuple(ann["token"] for ann in records),
            instance_token=tuple(ann["instance_token"] for ann in records),
            category=tuple(ann["category_name"] for ann in records),
            attribute=tuple(attribute),
            keyframe=keyframe,
            center=np.array([a["translation"] for a in records], dtype=np.float64).reshape(n, 3),
            heading=np.asarray(quaternion_to_matrix(quats))[:, :, 0].reshape(n, 3),
            size_wlh=np.array([a["size"] for a in records], dtype=np.float64).reshape(n, 3),
            velocity=np.array(
                [nusc.box_velocity(a["token"], max_time_diff=max_time_diff_s) for a in records],
                dtype=np.float64,
            ).reshape(n, 3),
            label=np.array(labels, dtype=np.int64),
            num_lidar_pts=np.array([a.get("num_lidar_pts", 0) for a in records], dtype=np.int64),
            visibility=np.array(
                [visibility.get(a.get("visibility_token", ""), 0) for a in records], dtype=np.int64
            ),
            next_row=np.array([row_of.get(a["next"], -1) for a in records], dtype=np.int64),
            rows_of_keyframe=tuple(
                np.flatnonzero(keyframe == k) for k in range(len(sample_tokens))
            ),
        )


def _rotate(v: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(N, 3) rows of v rotated by R (3, 3): out_i = (v_0 R_i0 + v_1 R_i1) + v_2 R_i2, one
    IEEE operation at a time. Not `v @ R.T`: BLAS picks its kernel by CPU and memory layout
    (with or without fused multiply-adds), which changed the last bit of a third of the yaws
    between a contiguous and a strided copy of the same rows."""
    out = np.empty(v.shape, dtype=np.float64)
    for i in range(3):
        out[:, i] = v[:, 0] * R[i, 0] + v[:, 1] * R[i, 1] + v[:, 2] * R[i, 2]
    return out


def _in_frame(
    anns: SceneAnnotations, rows: np.ndarray, lidar_from_global: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres (R, 3), yaws (R,) and xy velocities (R, 2) of `rows` in the given frame."""
    R, t = lidar_from_global[:3, :3], lidar_from_global[:3, 3]
    center = _rotate(anns.center[rows], R) + t
    heading = _rotate(anns.heading[rows], R)
    yaw = atan2(heading[:, 1], heading[:, 0])  # not np.arctan2: see stable_atan2
    velocity = _rotate(anns.velocity[rows], R)[:, :2]
    return center, yaw, velocity


def agent_boxes(
    anns: SceneAnnotations, rows: np.ndarray, lidar_from_global: np.ndarray
) -> AgentBoxes:
    """AgentBoxes of annotation `rows` (R,) in the frame of `lidar_from_global` (4, 4).

    Yaw is that of the box's length axis after the rotation (as devkit `Box.rotate` +
    `quaternion_yaw`); the velocity is `box_velocity` rotated into the frame, NaN kept.
    """
    center, yaw, velocity = _in_frame(anns, rows, lidar_from_global)
    pick = rows.tolist()
    return AgentBoxes(
        center_m=center,
        size_wlh_m=anns.size_wlh[rows],
        yaw_rad=yaw,
        velocity_mps=velocity,
        label=anns.label[rows],
        category=tuple(anns.category[i] for i in pick),
        instance_token=tuple(anns.instance_token[i] for i in pick),
        attribute=tuple(anns.attribute[i] for i in pick),
        num_lidar_pts=anns.num_lidar_pts[rows],
        visibility=anns.visibility[rows],
    )


def agent_futures(
    anns: SceneAnnotations, keyframe: int, lidar_from_global: np.ndarray, steps: int, dt_s: float
) -> AgentFutures:
    """Futures of the agents of `keyframe`, following `sample_annotation.next`.

    Each next annotation goes to step (its keyframe - `keyframe`), so a keyframe on which the
    instance is not annotated leaves a gap instead of shifting the rest; annotations beyond
    `steps` are dropped. xy: (N, steps, 2) and yaw (N, steps) in the *current* planning frame;
    invalid steps hold the last known pose (the current one before the first valid step).
    """
    rows = anns.rows_of_keyframe[keyframe]
    n = len(rows)
    center, yaw, _ = _in_frame(anns, rows, lidar_from_global)
    src = np.full((n, steps), -1, dtype=np.int64)  # annotation row per (agent, step)
    for a, row in enumerate(rows.tolist()):
        nxt = int(anns.next_row[row])
        while nxt >= 0:
            step = int(anns.keyframe[nxt]) - keyframe
            if step > steps or step < 1:
                break
            src[a, step - 1] = nxt
            nxt = int(anns.next_row[nxt])
    valid = src >= 0
    xy = np.zeros((n, steps, 2))
    yaws = np.zeros((n, steps))
    if valid.any():
        c, y, _ = _in_frame(anns, src[valid], lidar_from_global)
        xy[valid], yaws[valid] = c[:, :2], y
    # Hold the last known pose through invalid steps.
    last_xy, last_yaw = center[:, :2].copy(), yaw.copy()
    for k in range(steps):
        v = valid[:, k]
        last_xy[v], last_yaw[v] = xy[v, k], yaws[v, k]
        xy[~v, k], yaws[~v, k] = last_xy[~v], last_yaw[~v]
    return AgentFutures(xy=xy, yaw_rad=yaws, valid=valid, dt_s=dt_s)


def future_boxes(
    anns: SceneAnnotations, keyframe: int, lidar_from_global: np.ndarray, steps: int
) -> FutureBoxes:
    """Every annotation of keyframes `keyframe`+1 .. +`steps`, in the current planning frame."""
    last = min(keyframe + steps, len(anns.rows_of_keyframe) - 1)
    parts = [anns.rows_of_keyframe[k] for k in range(keyframe + 1, last + 1)]
    rows = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
    return FutureBoxes(
        boxes=agent_boxes(anns, rows.astype(np.int64), lidar_from_global),
        step=(anns.keyframe[rows.astype(np.int64)] - keyframe).astype(np.int64),
    )
