"""SceneLogs -> the records of the 13 nuScenes tables (full official field set).

Conventions (what converters and the simulator can rely on):
- one log per scene: vehicle n015, logfile `n015-<local date-time of t0>`, date from t0 in the
  location's time zone (+0800 Singapore, -0400 Boston); one calibrated_sensor per log and
  channel (6 cameras + LIDAR_TOP; the sensor table lists all 12 official sensors);
- samples are the keyframes; sample, LIDAR_TOP and camera timestamps are all the keyframe's
  simulation-step time; non-key LIDAR_TOP sweeps sit on simulation steps evenly spread between
  two keyframes and belong to the *following* sample (as in nuScenes, so `get_boxes`
  interpolates them); one ego_pose per sample_data, sharing its token, from the EgoLog at that
  step (z = 0, quaternion from yaw); prev/next chain each channel in time;
- annotations: at every keyframe each present agent within ANNOTATION_RADIUS_M (2D, of the ego
  pose) is annotated; per stretch of consecutive present keyframes an instance is annotated on
  every keyframe from its first to its last in-range one (so prev/next link consecutive
  samples); z = AgentLog.z_m, size wlh, rotation from yaw; attribute_tokens = [the agent's
  attribute at that step] or []; num_lidar_pts = the keyframe scan's hits on the box,
  num_radar_pts = 0; visibility_token from the LiDAR visible fraction (< 0.4 '1', < 0.6 '2',
  < 0.8 '3', else '4'), a LiDAR proxy for nuScenes' camera-panorama visibility;
- tokens: `make_token(namespace, scene name, table, ...)`; ego_pose token = sample_data token.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from functools import partial
from typing import Any

import numpy as np

from ppad_opt.geometry import yaw_to_quaternion
from ppad_opt.world.scene_log import ATTRIBUTE_NAMES, SceneLog
from ppad_opt.world.sensor_rig import CAMERA_CHANNELS, VEHICLE, BoxSet, SensorRig
from ppad_opt.world.tokens import (
    ATTRIBUTE_TABLE,
    ATTRIBUTE_TOKENS,
    CATEGORY_TABLE,
    CATEGORY_TOKENS,
    SENSOR_TABLE,
    SENSOR_TOKENS,
    VISIBILITY_TABLE,
    make_token,
)

__all__ = [
    "ANNOTATION_RADIUS_M",
    "TABLE_NAMES",
    "KeyframeObservation",
    "box_set",
    "log_identity",
    "map_table",
    "scene_tables",
    "sensor_filename",
    "static_tables",
    "sweep_steps",
    "validate_scene",
    "visibility_token",
]

TABLE_NAMES: tuple[str, ...] = (
    "category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
    "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map",
)  # fmt: skip
ANNOTATION_RADIUS_M = 60.0
VISIBILITY_EDGES = (0.4, 0.6, 0.8)  # visible-fraction bin edges of tokens '1'..'4'
LIDAR = "LIDAR_TOP"
_UTC_OFFSET_H = {"singapore": 8, "boston": -4}


@dataclass(frozen=True)
class KeyframeObservation:
    """The keyframe LiDAR scan's view of the BoxSet: rows are agents `agent_ids` (A,),
    `hits_per_box` (A,) points on each box, `visible_fraction` (A,) in [0, 1]."""

    agent_ids: np.ndarray
    hits_per_box: np.ndarray
    visible_fraction: np.ndarray


def box_set(scene: SceneLog, step: int) -> BoxSet:
    """The map-frame boxes of all agents present at `step` (instance_id = agent index)."""
    ag = scene.agents
    ids = np.flatnonzero(ag.present[:, step]) if len(ag) else np.zeros(0, dtype=np.int64)
    center = np.concatenate([ag.xy[ids, step], ag.z_m[ids, None]], axis=1)
    return BoxSet(
        center=center.reshape(len(ids), 3),
        size_wlh=ag.size_wlh_m[ids].reshape(len(ids), 3),
        yaw=ag.yaw[ids, step],
        category=tuple(ag.category[i] for i in ids),
        instance_id=ids,
    )


def _attribute_family(category: str) -> str:
    """The attribute-name prefix a category may carry ('' = none), as in nuScenes."""
    if category in ("vehicle.bicycle", "vehicle.motorcycle"):
        return "cycle."
    if category.startswith("vehicle."):
        return "vehicle."
    return "pedestrian." if category.startswith("human.pedestrian.") else ""


def validate_scene(scene: SceneLog) -> None:
    """Raise ValueError unless the logs' shapes agree, every category is an official one and
    every attribute fits its category (vehicle.* / cycle.* / pedestrian.*, none for objects)."""
    t, ag = scene.num_steps, scene.agents
    a = len(ag)
    shapes = {
        "ego.yaw": (scene.ego.yaw.shape, (t,)),
        "agents.xy": (ag.xy.shape, (a, t, 2)),
        "agents.yaw": (ag.yaw.shape, (a, t)),
        "agents.present": (ag.present.shape, (a, t)),
        "agents.attribute": (ag.attribute.shape, (a, t)),
        "agents.size_wlh_m": (ag.size_wlh_m.shape, (a, 3)),
        "agents.z_m": (ag.z_m.shape, (a,)),
    }
    for field, (got, want) in shapes.items():
        if got != want:
            raise ValueError(f"{scene.name}: {field} has shape {got}, expected {want}")
    for i, category in enumerate(ag.category):
        if category not in CATEGORY_TOKENS:
            raise ValueError(f"{scene.name}: agent {i} has unknown category {category!r}")
        family = _attribute_family(category)
        for idx in np.unique(ag.attribute[i][ag.present[i]]):
            name = ATTRIBUTE_NAMES[idx] if idx >= 0 else ""
            if (idx >= 0) != bool(family) or not name.startswith(family):
                raise ValueError(
                    f"{scene.name}: agent {i} ({category}) has attribute {name or 'none'!r}; "
                    f"expected {family + '*' if family else 'none'}"
                )


def visibility_token(visible_fraction: float) -> str:
    """'1'..'4' for a visible fraction in [0, 0.4), [0.4, 0.6), [0.6, 0.8), [0.8, 1]."""
    return str(1 + int(np.searchsorted(VISIBILITY_EDGES, visible_fraction, side="right")))


def log_identity(scene: SceneLog) -> tuple[str, str]:
    """(logfile, date_captured) from t0 in the location's local time, e.g.
    ('n015-2018-08-01-19-26-40+0800', '2018-08-01')."""
    hours = next((h for k, h in _UTC_OFFSET_H.items() if scene.location.startswith(k)), None)
    if hours is None:
        raise ValueError(f"{scene.name}: unknown location {scene.location!r}")
    local = datetime.fromtimestamp(scene.t0_us // 1_000_000, tz=timezone(timedelta(hours=hours)))
    return f"{VEHICLE}-{local:%Y-%m-%d-%H-%M-%S}{hours:+03d}00", f"{local:%Y-%m-%d}"


def sensor_filename(logfile: str, channel: str, timestamp_us: int, is_key_frame: bool) -> str:
    """nuScenes relative path, e.g. samples/CAM_FRONT/<logfile>__CAM_FRONT__<t>.jpg."""
    folder = "samples" if is_key_frame else "sweeps"
    ext = "pcd.bin" if channel == LIDAR else "jpg"
    return f"{folder}/{channel}/{logfile}__{channel}__{timestamp_us}.{ext}"


def sweep_steps(scene: SceneLog, per_keyframe: int) -> list[int]:
    """Simulation steps of the non-key LiDAR sweeps, `per_keyframe` evenly between keyframes."""
    every = scene.keyframe_every
    if not 0 <= per_keyframe < every:
        raise ValueError(
            f"{scene.name}: lidar_sweeps_per_keyframe must be in [0, {every - 1}] with "
            f"keyframe_every={every}, got {per_keyframe}"
        )
    offsets = [round((j + 1) * every / (per_keyframe + 1)) for j in range(per_keyframe)]
    return [int(k) + o for k in scene.keyframe_steps[:-1] for o in offsets]


def static_tables() -> dict[str, list[dict[str, Any]]]:
    """category, attribute, visibility and sensor: the official records."""
    return {
        "category": [{"token": t, "name": n, "description": d} for n, t, d in CATEGORY_TABLE],
        "attribute": [{"token": t, "name": n, "description": d} for n, t, d in ATTRIBUTE_TABLE],
        "visibility": [
            {"description": d, "token": t, "level": lv} for t, lv, d in VISIBILITY_TABLE
        ],
        "sensor": [{"token": t, "channel": c, "modality": m} for c, m, t in SENSOR_TABLE],
    }


def map_table(namespace: str, location: str, log_tokens: Sequence[str]) -> list[dict[str, Any]]:
    """The one map record of `location`; its mask PNG is maps/<token>.png."""
    token = make_token(namespace, "map", location)
    return [
        {
            "category": "semantic_prior",
            "token": token,
            "filename": f"maps/{token}.png",
            "log_tokens": list(log_tokens),
        }
    ]


def _floats(values: Any) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def _annotation_runs(scene: SceneLog, radius_m: float) -> list[tuple[int, int, list[int]]]:
    """(agent, run, keyframe indices) of each instance, per the module doc's rule."""
    ag, keys = scene.agents, scene.keyframe_steps
    if not len(ag):
        return []
    present = ag.present[:, keys]
    dist = np.linalg.norm(ag.xy[:, keys] - scene.ego.xy[keys][None], axis=-1)
    near = present & (dist <= radius_m)
    runs = []
    for a in range(len(ag)):
        edges = np.diff(np.concatenate([[0], present[a].astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        for r, (i0, i1) in enumerate(zip(starts, ends, strict=True)):
            hit = np.flatnonzero(near[a, i0:i1])
            if hit.size:
                runs.append((a, r, list(range(i0 + hit[0], i0 + hit[-1] + 1))))
    return runs


def _chain(records: list[dict[str, Any]]) -> None:
    """Set prev/next of time-ordered records of one chain."""
    for i, rec in enumerate(records):
        rec["prev"] = records[i - 1]["token"] if i > 0 else ""
        rec["next"] = records[i + 1]["token"] if i + 1 < len(records) else ""


def scene_tables(
    namespace: str,
    scene: SceneLog,
    rig: SensorRig,
    observations: Sequence[KeyframeObservation],
    sweeps: Sequence[int],
) -> dict[str, list[dict[str, Any]]]:
    """log, calibrated_sensor, scene, sample, sample_data, ego_pose, instance and
    sample_annotation records of one scene.

    observations: one per keyframe (scene.keyframe_steps order); sweeps: non-key LiDAR steps.
    """
    validate_scene(scene)
    keys = [int(k) for k in scene.keyframe_steps]
    if len(observations) != len(keys):
        raise ValueError(
            f"{scene.name}: {len(observations)} observations for {len(keys)} keyframes"
        )
    tok: Callable[..., str] = partial(make_token, namespace, scene.name)
    logfile, date = log_identity(scene)
    out: dict[str, list[dict[str, Any]]] = {
        "log": [
            {
                "token": tok("log"),
                "logfile": logfile,
                "vehicle": VEHICLE,
                "date_captured": date,
                "location": scene.location,
            }
        ]
    }
    calib = [
        {
            "token": tok("calibrated_sensor", cam.channel),
            "sensor_token": SENSOR_TOKENS[cam.channel],
            "translation": _floats(cam.translation),
            "rotation": _floats(cam.rotation_wxyz),
            "camera_intrinsic": np.asarray(cam.intrinsics, dtype=float).tolist(),
        }
        for cam in rig.cameras
        if cam.channel in CAMERA_CHANNELS
    ]
    calib.append(
        {
            "token": tok("calibrated_sensor", LIDAR),
            "sensor_token": SENSOR_TOKENS[LIDAR],
            "translation": _floats(rig.lidar_translation),
            "rotation": _floats(rig.lidar_rotation_wxyz),
            "camera_intrinsic": [],
        }
    )
    out["calibrated_sensor"] = calib
    samples = [
        {"token": tok("sample", i), "timestamp": scene.timestamp_us(k), "scene_token": tok("scene")}
        for i, k in enumerate(keys)
    ]
    _chain(samples)
    out["sample"] = samples
    out["scene"] = [
        {
            "token": tok("scene"),
            "log_token": tok("log"),
            "nbr_samples": len(samples),
            "first_sample_token": samples[0]["token"],
            "last_sample_token": samples[-1]["token"],
            "name": scene.name,
            "description": scene.description,
        }
    ]
    out["sample_data"], out["ego_pose"] = _sample_data(scene, rig, keys, sweeps, logfile, tok)
    out["instance"], out["sample_annotation"] = _annotations(scene, observations, keys, tok)
    return out


def _sample_data(
    scene: SceneLog,
    rig: SensorRig,
    keys: list[int],
    sweeps: Sequence[int],
    logfile: str,
    tok: Callable[..., str],
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    sample_of = {k: i for i, k in enumerate(keys)}
    next_key = np.asarray(keys)
    channels: list[tuple[str, int, int]] = [(c.channel, c.width, c.height) for c in rig.cameras]
    ego_q = yaw_to_quaternion(np.asarray(scene.ego.yaw, dtype=np.float64)).tolist()
    records, poses = [], []
    for channel, width, height in [*channels, (LIDAR, 0, 0)]:
        steps = sorted({*keys, *sweeps}) if channel == LIDAR else keys
        chain = []
        for step in steps:
            is_key = step in sample_of
            sample_idx = sample_of.get(step, int(np.searchsorted(next_key, step)))
            ts = scene.timestamp_us(step)
            token = tok("sample_data", channel, step)
            chain.append(
                {
                    "token": token,
                    "sample_token": tok("sample", sample_idx),
                    "ego_pose_token": token,
                    "calibrated_sensor_token": tok("calibrated_sensor", channel),
                    "timestamp": ts,
                    "fileformat": "pcd" if channel == LIDAR else "jpg",
                    "is_key_frame": is_key,
                    "height": height,
                    "width": width,
                    "filename": sensor_filename(logfile, channel, ts, is_key),
                }
            )
            xy = scene.ego.xy[step]
            poses.append(
                {
                    "token": token,
                    "timestamp": ts,
                    "rotation": ego_q[step],
                    "translation": [float(xy[0]), float(xy[1]), 0.0],
                }
            )
        _chain(chain)
        records += chain
    return records, poses


def _annotations(
    scene: SceneLog,
    observations: Sequence[KeyframeObservation],
    keys: list[int],
    tok: Callable[..., str],
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    ag = scene.agents
    rows = [{int(a): r for r, a in enumerate(obs.agent_ids)} for obs in observations]
    agent_q = yaw_to_quaternion(np.asarray(ag.yaw, dtype=np.float64)).tolist()
    instances, annotations = [], []
    for a, run, kf_idx in _annotation_runs(scene, ANNOTATION_RADIUS_M):
        inst = tok("instance", a, run)
        chain = []
        for i in kf_idx:
            step, obs = keys[i], observations[i]
            row = rows[i].get(a)
            if row is None:
                raise ValueError(f"{scene.name}: agent {a} present at step {step} but not scanned")
            attr = int(ag.attribute[a, step])
            chain.append(
                {
                    "token": tok("sample_annotation", a, i),
                    "sample_token": tok("sample", i),
                    "instance_token": inst,
                    "visibility_token": visibility_token(float(obs.visible_fraction[row])),
                    "attribute_tokens": [ATTRIBUTE_TOKENS[ATTRIBUTE_NAMES[attr]]]
                    if attr >= 0
                    else [],
                    "translation": [*_floats(ag.xy[a, step]), float(ag.z_m[a])],
                    "size": _floats(ag.size_wlh_m[a]),
                    "rotation": agent_q[a][step],
                    "num_lidar_pts": int(obs.hits_per_box[row]),
                    "num_radar_pts": 0,
                }
            )
        _chain(chain)
        annotations += chain
        instances.append(
            {
                "token": inst,
                "category_token": CATEGORY_TOKENS[ag.category[a]],
                "nbr_annotations": len(chain),
                "first_annotation_token": chain[0]["token"],
                "last_annotation_token": chain[-1]["token"],
            }
        )
    return instances, annotations
