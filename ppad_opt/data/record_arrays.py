"""SampleRecords <-> flat named numpy arrays (no pickle), for the cache's per-scene `.npz` files.

Per-sample scalars and fixed-size fields are stacked along a leading sample axis S. Ragged
fields (agents, future boxes, map vectors, cameras, extras) are concatenated along their item
axis with `<group>.offsets` (S + 1,): sample i owns rows offsets[i]:offsets[i+1]. Strings are
stored as int32 indices (`<name>.str`) into one unicode table `strings`, so repeated tokens
and category names cost 4 bytes each. Arrays keep their dtypes, so the round trip is exact.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from operator import attrgetter
from typing import Any

import numpy as np

from ppad_opt.types import (
    AgentBoxes,
    AgentFutures,
    CameraInfo,
    Command,
    EgoState,
    FutureBoxes,
    MapVectors,
    SampleRecord,
    Trajectory,
)

__all__ = ["SceneArrays", "arrays_to_records", "records_to_arrays"]

_STR = ".str"
_BOX_ARRAYS = ("center_m", "size_wlh_m", "yaw_rad", "velocity_mps", "label")
_BOX_ARRAYS_2 = ("num_lidar_pts", "visibility")
_BOX_STRINGS = ("category", "instance_token", "attribute")
_SAMPLE_STRINGS = (
    "sample_token",
    "scene_token",
    "scene_name",
    "location",
    "prev_token",
    "next_token",
)
_EGO_FLOATS = ("yaw_rate_rps", "length_m", "width_m", "can_speed_mps", "curvature_per_m")
_CAMERA_ARRAYS = ("intrinsics", "sensor_to_lidar", "width", "height", "timestamp_us")


class _Packer:
    """Collects named arrays and a shared string table."""

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}
        self._strings: dict[str, int] = {}

    def put(self, name: str, value: Any) -> None:
        self.arrays[name] = np.asarray(value)

    def put_str(self, name: str, values: Sequence[str]) -> None:
        idx = [self._strings.setdefault(v, len(self._strings)) for v in values]
        self.arrays[name + _STR] = np.asarray(idx, dtype=np.int32)

    def put_ragged(
        self, group: str, parts: Sequence[Any], fields: Mapping[str, Callable[[Any], Any]]
    ) -> None:
        """Concatenate per-sample items: `fields[name](part)` is an array of that part's rows."""
        lengths = [0] * len(parts)
        for name, get in fields.items():
            chunks = [np.asarray(get(p)) for p in parts]
            for i, c in enumerate(chunks):
                lengths[i] = len(c)
            self.arrays[f"{group}.{name}"] = np.concatenate(chunks)
        counts = np.array(lengths, dtype=np.int64)
        self.arrays[f"{group}.offsets"] = np.concatenate([np.zeros(1, np.int64), np.cumsum(counts)])

    def put_ragged_str(self, group: str, name: str, parts: Sequence[Sequence[str]]) -> None:
        self.put_str(f"{group}.{name}", [s for p in parts for s in p])

    def finish(self) -> dict[str, np.ndarray]:
        table = np.array(list(self._strings), dtype=str) if self._strings else np.zeros(0, "<U1")
        return {**self.arrays, "strings": table}


def _each(name: str) -> Callable[[Sequence[Any]], list[Any]]:
    """Getter of attribute `name` of every item of a sequence."""
    return lambda items: [getattr(item, name) for item in items]


def records_to_arrays(records: Sequence[SampleRecord]) -> dict[str, np.ndarray]:
    """Flatten the records of one scene into named arrays (see the module docstring)."""
    if not records:
        raise ValueError("records_to_arrays needs at least one record")
    pk = _Packer()
    for name in _SAMPLE_STRINGS:
        pk.put_str(name, [getattr(r, name) for r in records])
    pk.put("timestamp_us", np.array([r.timestamp_us for r in records], dtype=np.int64))
    pk.put("frame_index", np.array([r.frame_index for r in records], dtype=np.int64))
    pk.put("lidar_to_ego", np.stack([r.lidar_to_ego for r in records]))
    pk.put("ego_to_global", np.stack([r.ego_to_global for r in records]))
    for traj in ("ego_future", "ego_past"):
        pk.put(f"{traj}.xy", np.stack([getattr(r, traj).xy for r in records]))
        pk.put(f"{traj}.valid", np.stack([getattr(r, traj).valid for r in records]))
        pk.put(f"{traj}.dt_s", np.array([getattr(r, traj).dt_s for r in records], dtype=float))
    pk.put("command", np.array([int(r.command) for r in records], dtype=np.int64))
    pk.put("ego_state.velocity_mps", np.stack([r.ego_state.velocity_mps for r in records]))
    pk.put("ego_state.accel_mps2", np.stack([r.ego_state.accel_mps2 for r in records]))
    for name in _EGO_FLOATS:
        pk.put(f"ego_state.{name}", np.array([getattr(r.ego_state, name) for r in records], float))
    pk.put_str("ego_state.source", [r.ego_state.source for r in records])
    pk.put("can_bus", np.stack([r.can_bus for r in records]))
    pk.put("fut_valid", np.array([r.fut_valid for r in records], dtype=bool))

    for group, boxes in (
        ("agents", [r.agents for r in records]),
        ("future_boxes", [r.future_boxes.boxes for r in records]),
    ):
        pk.put_ragged(group, boxes, {n: attrgetter(n) for n in _BOX_ARRAYS + _BOX_ARRAYS_2})
        for name in _BOX_STRINGS:
            pk.put_ragged_str(group, name, [getattr(b, name) for b in boxes])
    pk.put("future_boxes.step", np.concatenate([r.future_boxes.step for r in records]))
    pk.put_ragged(
        "agent_futures",
        [r.agent_futures for r in records],
        {n: attrgetter(n) for n in ("xy", "yaw_rad", "valid")},
    )
    pk.put("agent_futures.dt_s", np.array([r.agent_futures.dt_s for r in records], dtype=float))
    pk.put_ragged(
        "map_vectors",
        [r.map_vectors for r in records],
        {n: attrgetter(n) for n in ("points_m", "label")},
    )
    cams = [r.cameras for r in records]
    pk.put_ragged(
        "cameras",
        cams,
        {n: _each(n) for n in _CAMERA_ARRAYS},
    )
    for name in ("channel", "image_path"):
        pk.put_ragged_str("cameras", name, [[getattr(c, name) for c in cs] for cs in cams])
    extras = [sorted(r.extras.items()) for r in records]
    lengths = np.array([len(e) for e in extras], dtype=np.int64)
    pk.put("extras.offsets", np.concatenate([np.zeros(1, np.int64), np.cumsum(lengths)]))
    pk.put_str("extras.key", [k for e in extras for k, _ in e])
    pk.put_str("extras.value", [v for e in extras for _, v in e])
    return pk.finish()


class SceneArrays:
    """Decoded arrays of one scene file; `record(i)` builds its i-th SampleRecord."""

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        self.a = arrays
        self.table: list[str] = arrays["strings"].tolist()
        self._s = {n: self.strs(n) for n in _SAMPLE_STRINGS}
        self._box = {
            g: {n: self.strs(f"{g}.{n}") for n in _BOX_STRINGS} for g in ("agents", "future_boxes")
        }
        self._cam = {n: self.strs(f"cameras.{n}") for n in ("channel", "image_path")}
        self._source = self.strs("ego_state.source")
        self._extras = (self.strs("extras.key"), self.strs("extras.value"))

    def __len__(self) -> int:
        return len(self._s["sample_token"])

    def strs(self, name: str) -> list[str]:
        return [self.table[i] for i in self.a[name + _STR].tolist()]

    def span(self, group: str, i: int) -> slice:
        off = self.a[f"{group}.offsets"]
        return slice(int(off[i]), int(off[i + 1]))

    def _boxes(self, group: str, i: int) -> AgentBoxes:
        sl, strs = self.span(group, i), self._box[group]
        a = {n: self.a[f"{group}.{n}"][sl] for n in _BOX_ARRAYS + _BOX_ARRAYS_2}
        return AgentBoxes(
            center_m=a["center_m"],
            size_wlh_m=a["size_wlh_m"],
            yaw_rad=a["yaw_rad"],
            velocity_mps=a["velocity_mps"],
            label=a["label"],
            category=tuple(strs["category"][sl]),
            instance_token=tuple(strs["instance_token"][sl]),
            attribute=tuple(strs["attribute"][sl]),
            num_lidar_pts=a["num_lidar_pts"],
            visibility=a["visibility"],
        )

    def record(self, i: int) -> SampleRecord:
        """The i-th record of the scene (0 <= i < len(self))."""
        a = self.a
        fb, mv, cm = (self.span(g, i) for g in ("future_boxes", "map_vectors", "cameras"))
        af, ex = self.span("agent_futures", i), self.span("extras", i)
        cameras = tuple(
            CameraInfo(
                channel=self._cam["channel"][j],
                image_path=self._cam["image_path"][j],
                intrinsics=a["cameras.intrinsics"][j],
                sensor_to_lidar=a["cameras.sensor_to_lidar"][j],
                width=int(a["cameras.width"][j]),
                height=int(a["cameras.height"][j]),
                timestamp_us=int(a["cameras.timestamp_us"][j]),
            )
            for j in range(cm.start, cm.stop)
        )
        ego = EgoState(
            velocity_mps=a["ego_state.velocity_mps"][i],
            accel_mps2=a["ego_state.accel_mps2"][i],
            **{n: float(a[f"ego_state.{n}"][i]) for n in _EGO_FLOATS},
            source=self._source[i],
        )
        traj = {
            t: Trajectory(a[f"{t}.xy"][i], a[f"{t}.valid"][i], float(a[f"{t}.dt_s"][i]))
            for t in ("ego_future", "ego_past")
        }
        keys, values = self._extras
        return SampleRecord(
            **{n: self._s[n][i] for n in _SAMPLE_STRINGS},
            timestamp_us=int(a["timestamp_us"][i]),
            frame_index=int(a["frame_index"][i]),
            lidar_to_ego=a["lidar_to_ego"][i],
            ego_to_global=a["ego_to_global"][i],
            ego_future=traj["ego_future"],
            ego_past=traj["ego_past"],
            command=Command(int(a["command"][i])),
            ego_state=ego,
            can_bus=a["can_bus"][i],
            agents=self._boxes("agents", i),
            agent_futures=AgentFutures(
                xy=a["agent_futures.xy"][af],
                yaw_rad=a["agent_futures.yaw_rad"][af],
                valid=a["agent_futures.valid"][af],
                dt_s=float(a["agent_futures.dt_s"][i]),
            ),
            future_boxes=FutureBoxes(
                boxes=self._boxes("future_boxes", i), step=a["future_boxes.step"][fb]
            ),
            map_vectors=MapVectors(
                points_m=a["map_vectors.points_m"][mv], label=a["map_vectors.label"][mv]
            ),
            cameras=cameras,
            fut_valid=bool(a["fut_valid"][i]),
            extras={keys[j]: values[j] for j in range(ex.start, ex.stop)},
        )


def arrays_to_records(arrays: dict[str, np.ndarray]) -> list[SampleRecord]:
    """Inverse of `records_to_arrays`."""
    scene = SceneArrays(arrays)
    return [scene.record(i) for i in range(len(scene))]
