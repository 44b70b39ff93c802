"""What a converted cache contains, and a first interaction check of the data.

The interaction check drives two plans through each sample's ground-truth agent futures with
an exact oriented-box test: the expert's own future, and a planner that keeps its current
speed straight ahead while ignoring everyone. If interactions matter, the second collides
clearly more often. (The metrics package has the full VAD/UniAD detectors; this check only
needs boxes.)
"""

from collections import Counter
from dataclasses import dataclass

import numpy as np
import shapely

from ppad_opt.data.cache import Cache
from ppad_opt.geometry import box_corners_2d, heading_from_xy
from ppad_opt.types import Command, DetectionClass, MapClass, SampleRecord

EGO_CENTER_AHEAD_M = 0.5  # box centre ahead of the LiDAR origin (VAD)
STATIONARY_MPS = 0.5


@dataclass(frozen=True)
class DatasetSummary:
    """Counts and rates over one cache; collision rates are over samples with `fut_valid`."""

    samples: int
    scenes: int
    fut_valid: int
    commands: dict[str, int]
    mean_speed_mps: float
    stationary_fraction: float
    agents_per_sample: float
    agents_by_class: dict[str, int]
    map_vectors_by_class: dict[str, int]
    expert_collision_rate: float
    straight_collision_rate: float

    @property
    def turn_fraction(self) -> float:
        turns = self.commands.get("LEFT", 0) + self.commands.get("RIGHT", 0)
        return turns / max(self.samples, 1)


def _ego_boxes(xy: np.ndarray, length_m: float, width_m: float) -> np.ndarray:
    """(T, 4, 2) ego footprints at planned LiDAR positions xy (T, 2), heading along the path."""
    yaw = heading_from_xy(xy[None], np.zeros((1, 2)))[0]
    yaw = np.where(
        np.linalg.norm(np.diff(np.vstack([[0, 0], xy]), axis=0), axis=1) > 1e-3, yaw, np.pi / 2
    )
    center = xy + EGO_CENTER_AHEAD_M * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    return box_corners_2d(center, length_m, width_m, yaw)


def first_collision_step(record: SampleRecord, plan_xy: np.ndarray) -> int | None:
    """First step k (1-based) at which the ego footprint at plan_xy[k - 1] overlaps an agent's
    ground-truth future box, or None. plan_xy: (T, 2) planning frame [m]."""
    futures, agents = record.agent_futures, record.agents
    if len(agents) == 0:
        return None
    size = record.ego_state
    ego = shapely.polygons(_ego_boxes(plan_xy, size.length_m, size.width_m))
    for k in range(min(plan_xy.shape[0], futures.xy.shape[1])):
        ok = futures.valid[:, k]
        if not ok.any():
            continue
        wlh, yaw = agents.size_wlh_m[ok], futures.yaw_rad[ok, k]
        boxes = box_corners_2d(futures.xy[ok, k], wlh[:, 1], wlh[:, 0], yaw)
        if shapely.intersects(ego[k], shapely.polygons(boxes)).any():
            return k + 1
    return None


def plan_collides(record: SampleRecord, plan_xy: np.ndarray) -> bool:
    """Whether the ego footprint along plan_xy (T, 2) overlaps any agent's future box."""
    return first_collision_step(record, plan_xy) is not None


def straight_ahead_plan(record: SampleRecord) -> np.ndarray:
    """(6, 2) the current speed held straight ahead (+y of the planning frame)."""
    speed = float(np.linalg.norm(record.ego_state.velocity_mps))
    steps = np.arange(1, record.ego_future.num_steps + 1) * record.ego_future.dt_s
    return np.stack([np.zeros_like(steps), speed * steps], axis=-1)


def dataset_summary(cache: Cache) -> DatasetSummary:
    """Summarise every record of a cache."""
    commands: Counter[str] = Counter()
    agents: Counter[str] = Counter()
    vectors: Counter[str] = Counter()
    speeds, n_agents = [], []
    valid = expert_hits = straight_hits = 0
    scenes = set()
    for i in range(len(cache)):
        r = cache.record(i)
        scenes.add(r.scene_token)
        commands[Command(r.command).name] += 1
        speeds.append(float(np.linalg.norm(r.ego_state.velocity_mps)))
        n_agents.append(len(r.agents))
        agents.update(DetectionClass(int(lb)).detection_name for lb in r.agents.label if lb >= 0)
        vectors.update(MapClass(int(lb)).name.lower() for lb in r.map_vectors.label)
        if r.fut_valid:
            valid += 1
            expert_hits += plan_collides(r, r.ego_future.xy)
            straight_hits += plan_collides(r, straight_ahead_plan(r))
    sp = np.asarray(speeds) if speeds else np.zeros(1)
    return DatasetSummary(
        samples=len(cache),
        scenes=len(scenes),
        fut_valid=valid,
        commands=dict(commands),
        mean_speed_mps=float(sp.mean()),
        stationary_fraction=float((sp < STATIONARY_MPS).mean()),
        agents_per_sample=float(np.mean(n_agents)) if n_agents else 0.0,
        agents_by_class=dict(sorted(agents.items())),
        map_vectors_by_class=dict(sorted(vectors.items())),
        expert_collision_rate=expert_hits / max(valid, 1),
        straight_collision_rate=straight_hits / max(valid, 1),
    )


def format_summary(s: DatasetSummary, title: str) -> str:
    """A console table of a summary."""
    cmd = ", ".join(f"{k.lower()} {v}" for k, v in sorted(s.commands.items()))
    lines = [
        f"== {title}",
        f"samples {s.samples} in {s.scenes} scenes, {s.fut_valid} with a full 3 s future",
        f"commands: {cmd}  (turns {100 * s.turn_fraction:.1f}%)",
        f"ego speed: mean {s.mean_speed_mps:.2f} m/s, "
        f"stationary {100 * s.stationary_fraction:.1f}%",
        f"agents per sample {s.agents_per_sample:.1f}: "
        + ", ".join(f"{k} {v}" for k, v in s.agents_by_class.items()),
        "map vectors: " + ", ".join(f"{k} {v}" for k, v in s.map_vectors_by_class.items()),
        "collision with GT agent futures (box check): "
        f"expert {100 * s.expert_collision_rate:.1f}%, "
        f"straight ahead at current speed {100 * s.straight_collision_rate:.1f}%",
    ]
    return "\n".join(lines)
