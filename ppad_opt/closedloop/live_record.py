"""The live frame of a closed-loop run -> the SampleRecord that `ppad world` + `ppad convert`
would have written for a keyframe at that step.

`log` is the run recorded so far (a SceneLog; only steps 0..step are read). Every field is
built with the exporter's and the converter's own functions (ppad_opt/world/export_*.py,
ppad_opt/data/{ego,agents,map_vectors}.py):
- ego_to_global: the ego pose at `step` (rear axle, z = 0, quaternion from yaw: the exporter's
  ego_pose); lidar_to_ego and the cameras from the rig (`build_rig`); a camera's
  sensor_to_lidar = lidar_from_global · global_from_ego · ego_from_camera, chained as the
  converter chains them; `image_path` is "" (no file exists: `LiveCameras` renders the images);
- ego_past: the LiDAR origins of the `past_steps` previous keyframes of the log, every
  `keyframe_every` steps (0.5 s) before `step`; invalid before the log's first step;
- ego_state and can_bus: the CAN `pose` and `steeranglefeedback` messages the exporter writes at
  this step's utime (`can_bus_messages` of the log's one step: `interpolate_ego` returns a
  one-step log unchanged, and a simulation-step time is always a message time, so these are
  the messages the converter reads), read as the converter reads them (`CanTrack`,
  `ego_state_from_can`, `can_bus_vector`); a scene the devkit's CAN blacklist names gets the
  converter's pose-difference fallback (`ego_state_from_poses`, no CAN part in can_bus);
- agents: those the exporter annotates at this step as far as the past decides it: present
  and within ANNOTATION_RADIUS_M of the ego (`export_tables`: an agent beyond it is also
  annotated between two in-range keyframes of one presence run, which needs the future), of
  the 10 detection classes (converter), ordered by AgentLog index (the devkit's `anns`
  order). velocity = speed x heading at `step`, not the devkit's centred `box_velocity`
  ((next - previous annotation) / time), which needs the next annotation; num_lidar_pts and
  visibility are 0 (no LiDAR is simulated live; 0 = unknown visibility); instance_token is
  `agent-<AgentLog index>`, stable over the run;
- the future does not exist: ego_future and agent_futures are all invalid, holding the
  current pose (the converter's convention at a scene's end), future_boxes is empty,
  fut_valid False; the command is the caller's (from the route ahead);
- map_vectors: `MapGeometry.from_map` of the devkit's `NuScenesMap` of the world map's
  expansion (`export_map.build_map_expansion`), written once by the builder into a
  temporary directory that it removes as soon as the geometry is built;
- identity: sample_token / prev_token are the caller's, scene_token is the scene name,
  frame_index = step // keyframe_every, next_token "", extras empty. `step` need not be a
  keyframe: the past is always taken `keyframe_every` steps apart, backwards from it.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
from nuscenes.map_expansion.map_api import NuScenesMap

from ppad_opt.atomic import atomic_write_json
from ppad_opt.data import agents as ag
from ppad_opt.data import ego
from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.data.dataroot import has_can_bus
from ppad_opt.data.map_vectors import MapGeometry
from ppad_opt.geometry import invert_rigid, quaternion_to_matrix, rigid_transform, yaw_to_quaternion
from ppad_opt.types import CameraInfo, Command, EgoState, SampleRecord
from ppad_opt.world.export_can import can_bus_messages
from ppad_opt.world.export_map import build_map_expansion
from ppad_opt.world.export_tables import ANNOTATION_RADIUS_M
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.scene_log import ATTRIBUTE_NAMES, EgoLog, SceneLog
from ppad_opt.world.sensor_rig import build_rig
from ppad_opt.world.world_config import WorldConfig

__all__ = ["LiveRecordBuilder", "map_geometry"]

_MAP_NAMESPACE = "ppad-live"  # map-record tokens only; the geometry does not depend on them


def map_geometry(road_map: RoadMap) -> MapGeometry:
    """The converter's MapGeometry of `road_map`, read by the devkit from its map expansion.

    The expansion JSON is written into a temporary directory, loaded with `NuScenesMap`
    exactly as `open_dataroot` loads a dataroot's, and the directory is removed.
    """
    with tempfile.TemporaryDirectory(prefix="ppad-live-map-") as tmp:
        path = Path(tmp) / "maps" / "expansion" / f"{road_map.location}.json"
        atomic_write_json(path, build_map_expansion(road_map, _MAP_NAMESPACE))
        return MapGeometry.from_map(NuScenesMap(dataroot=tmp, map_name=road_map.location))


def _log_at(log: SceneLog, step: int) -> SceneLog:
    """The one-step SceneLog of `log` at `step` (its ego only; t0 moved to that step)."""
    ego_now = EgoLog(**{f.name: getattr(log.ego, f.name)[step : step + 1] for f in fields(EgoLog)})
    return replace(log, t0_us=log.timestamp_us(step), ego=ego_now)


class LiveRecordBuilder:
    """Turns the live frame of a run into the SampleRecord of the converter (module doc).

    road_map: the world's map (for its map vectors); world_cfg: the world (sensor rig);
    convert_cfg: what the records hold, as for `ppad convert`. Building costs the map
    expansion and its geometry once; `record` is per call.
    """

    def __init__(
        self,
        road_map: RoadMap,
        world_cfg: WorldConfig,
        convert_cfg: ConvertConfig = ConvertConfig(),  # noqa: B008 - frozen, so a shared default is safe
    ) -> None:
        self.cfg = convert_cfg
        self.location = road_map.location
        rig = build_rig(world_cfg.sensors)
        channels = {cam.channel for cam in rig.cameras}
        missing = [c for c in convert_cfg.cameras if c not in channels]
        if missing:
            raise ValueError(f"convert_cfg.cameras: the rig has no {missing}")
        self._cameras = tuple(rig.camera(c) for c in convert_cfg.cameras)
        self._ego_from_cam = np.stack([np.asarray(c.ego_from_sensor) for c in self._cameras])
        self.lidar_to_ego = np.asarray(rig.ego_from_lidar, dtype=np.float64)  # (4, 4)
        self.geometry = map_geometry(road_map)
        self._labels: dict[str, int] = {}

    def record(
        self, log: SceneLog, step: int, command: Command, token: str, prev_token: str
    ) -> SampleRecord:
        """The SampleRecord of `log` at `step`, named `token`, following `prev_token` ("" none).

        Reads steps 0..step of `log` only; command: the high-level command from the route.
        """
        if not 0 <= step < log.num_steps:
            raise ValueError(f"step {step} is outside the log's steps 0..{log.num_steps - 1}")
        if log.location != self.location:
            raise ValueError(f"log location {log.location!r} is not the map's {self.location!r}")
        cfg, every = self.cfg, log.keyframe_every
        back = max(cfg.past_steps, 2)  # the pose fallback reads the 2 previous keyframes
        steps = [step - j * every for j in range(back, -1, -1) if step - j * every >= 0]
        ego_q = yaw_to_quaternion(np.asarray(log.ego.yaw[steps], dtype=np.float64))
        xyz = np.concatenate([log.ego.xy[steps], np.zeros((len(steps), 1))], axis=1)
        E2G = np.asarray(rigid_transform(ego_q, xyz))  # (K, 4, 4) global_from_ego
        G_L = E2G @ self.lidar_to_ego  # (K, 4, 4) global_from_lidar, oldest first
        L_G = np.asarray(invert_rigid(G_L))[-1]  # (4, 4) lidar_from_global of `step`
        dt_s = every * log.dt_s  # keyframe spacing [s]
        t_us = log.timestamp_us(step)
        past = G_L[:-1][max(0, len(steps) - 1 - cfg.past_steps) :]
        state, can_bus = self._ego_status(log, step, steps, G_L, L_G, ego_q[-1])
        anns = self._annotations(log, step)
        rows = anns.rows_of_keyframe[0]
        return SampleRecord(
            sample_token=token,
            scene_token=log.name,
            scene_name=log.name,
            location=log.location,
            timestamp_us=t_us,
            frame_index=step // every,
            prev_token=prev_token,
            next_token="",
            lidar_to_ego=self.lidar_to_ego.copy(),
            ego_to_global=E2G[-1],
            ego_future=ego.ego_future(L_G, np.zeros((0, 4, 4)), cfg.future_steps, dt_s),
            ego_past=ego.ego_past(L_G, past, cfg.past_steps, dt_s),
            command=Command(command),
            ego_state=state,
            can_bus=can_bus,
            agents=ag.agent_boxes(anns, rows, L_G),
            agent_futures=ag.agent_futures(anns, 0, L_G, cfg.future_steps, dt_s),
            future_boxes=ag.future_boxes(anns, 0, L_G, cfg.future_steps),
            map_vectors=self.geometry.vectors(G_L[-1], cfg),
            cameras=self._camera_infos(L_G, E2G[-1], t_us),
            fut_valid=False,
        )

    def _ego_status(
        self,
        log: SceneLog,
        step: int,
        steps: Sequence[int],
        G_L: np.ndarray,
        L_G: np.ndarray,
        ego_q: np.ndarray,
    ) -> tuple[EgoState, np.ndarray]:
        """EgoState and the (18,) can_bus vector, as the converter derives them."""
        t_us = log.timestamp_us(step)
        track, pose_index, state = None, None, None
        if has_can_bus(log.name):
            messages = can_bus_messages(_log_at(log, step))
            track = ego.CanTrack.from_messages(messages["pose"], messages["steeranglefeedback"])
            state = ego.ego_state_from_can(track, t_us, self.lidar_to_ego, self.cfg)
            pose_index = track.pose_index(t_us)
        if state is None:
            poses = ego.lidar_poses_2d(L_G, G_L[-3:])
            times_s = np.array([log.timestamp_us(s) for s in steps[-3:]], dtype=np.int64) * 1e-6
            state = ego.ego_state_from_poses(poses, times_s, self.cfg)
        x, y = (float(v) for v in log.ego.xy[step])
        can_bus = ego.can_bus_vector([x, y, 0.0], ego_q.tolist(), track, pose_index)
        return state, can_bus

    def _label(self, category: str) -> int:
        if category not in self._labels:
            self._labels[category] = ag.detection_label(category)
        return self._labels[category]

    def _annotations(self, log: SceneLog, step: int) -> ag.SceneAnnotations:
        """The agents annotated at `step` (module doc) as one keyframe's SceneAnnotations."""
        a = log.agents
        dist = np.linalg.norm(a.xy[:, step] - log.ego.xy[step][None], axis=-1)
        labels = np.array([self._label(c) for c in a.category], dtype=np.int64).reshape(len(a))
        ids = np.flatnonzero(a.present[:, step] & (dist <= ANNOTATION_RADIUS_M) & (labels >= 0))
        n = len(ids)
        quats = yaw_to_quaternion(np.asarray(a.yaw[ids, step], dtype=np.float64)).reshape(n, 4)
        heading = np.asarray(quaternion_to_matrix(quats))[:, :, 0].reshape(n, 3)
        center = np.concatenate([a.xy[ids, step], a.z_m[ids, None]], axis=1).reshape(n, 3)
        attrs = a.attribute[ids, step]
        pick = ids.tolist()
        return ag.SceneAnnotations(
            token=tuple(f"{log.name}/{step}/agent-{i}" for i in pick),
            instance_token=tuple(f"agent-{i}" for i in pick),
            category=tuple(a.category[i] for i in pick),
            attribute=tuple(ATTRIBUTE_NAMES[k] if k >= 0 else "" for k in attrs.tolist()),
            keyframe=np.zeros(n, dtype=np.int64),
            center=center,
            heading=heading,
            size_wlh=np.asarray(a.size_wlh_m[ids], dtype=np.float64).reshape(n, 3),
            velocity=a.speed_mps[ids, step][:, None] * heading,
            label=labels[ids],
            num_lidar_pts=np.zeros(n, dtype=np.int64),
            visibility=np.zeros(n, dtype=np.int64),
            next_row=np.full(n, -1, dtype=np.int64),
            rows_of_keyframe=(np.arange(n),),
        )

    def _camera_infos(
        self, lidar_from_global: np.ndarray, global_from_ego: np.ndarray, t_us: int
    ) -> tuple[CameraInfo, ...]:
        c = len(self._cameras)
        lidar_from_cam = (
            np.repeat(lidar_from_global[None], c, axis=0)
            @ np.repeat(global_from_ego[None], c, axis=0)
            @ self._ego_from_cam
        )
        return tuple(
            CameraInfo(
                channel=cam.channel,
                image_path="",
                intrinsics=np.asarray(cam.intrinsics, dtype=np.float64).reshape(3, 3),
                sensor_to_lidar=lidar_from_cam[i],
                width=int(cam.width),
                height=int(cam.height),
                timestamp_us=t_us,
            )
            for i, cam in enumerate(self._cameras)
        )
