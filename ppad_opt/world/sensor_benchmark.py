"""Timing of the sensor simulators on a busy street (not a test: numbers depend on the machine).

    .venv/bin/python -m ppad_opt.world.sensor_benchmark

prints one JSON line: median milliseconds of `CameraRenderer.render` (all 6 cameras) and of
`LidarSimulator.scan`, with the number of boxes within 50 m of the ego.
"""

import json
import sys
import time
from collections.abc import Callable

import numpy as np

from ppad_opt.world.camera_renderer import CameraRenderer
from ppad_opt.world.lidar import LidarSimulator
from ppad_opt.world.road_gen import generate_road_map
from ppad_opt.world.road_map import LaneKind, RoadMap
from ppad_opt.world.sensor_rig import BoxSet, build_rig
from ppad_opt.world.world_config import RoadMapConfig, SensorConfig

# (category, (w, l, h) [m], share) of a typical urban mix (nuScenes class means)
_MIX = (
    ("vehicle.car", (1.95, 4.6, 1.73), 0.5),
    ("vehicle.truck", (2.5, 6.9, 2.8), 0.08),
    ("vehicle.bus.rigid", (2.95, 11.2, 3.5), 0.04),
    ("human.pedestrian.adult", (0.67, 0.73, 1.77), 0.2),
    ("vehicle.bicycle", (0.6, 1.7, 1.3), 0.04),
    ("vehicle.motorcycle", (0.77, 2.1, 1.47), 0.04),
    ("movable_object.trafficcone", (0.41, 0.41, 1.07), 0.05),
    ("movable_object.barrier", (2.5, 0.5, 0.98), 0.05),
)


def benchmark_scene(
    num_boxes: int = 40, radius_m: float = 50.0, seed: int = 0
) -> tuple[RoadMap, np.ndarray, float, BoxSet]:
    """A default-size map, an ego on a road lane and `num_boxes` boxes on lanes within radius_m.

    Returns (road_map, ego_xy (2,) [m], ego_yaw [rad], boxes); deterministic in seed.
    """
    rng = np.random.default_rng(seed)
    road_map = generate_road_map(RoadMapConfig(), "boston-seaport", rng)
    lane = next(la for la in road_map.lanes if la.kind is LaneKind.ROAD and la.length > 60)
    ego_xy = lane.centerline.interpolate(lane.length / 2)
    ego_yaw = float(lane.centerline.heading(lane.length / 2))
    cats, sizes, shares = zip(*_MIX, strict=True)
    probs = np.asarray(shares) / np.sum(shares)
    centers: list[list[float]] = []
    wlhs: list[np.ndarray] = []
    yaws: list[float] = []
    names: list[str] = []
    while len(names) < num_boxes:
        other = road_map.lanes[int(rng.integers(len(road_map.lanes)))]
        s = float(rng.uniform(0, other.length))
        xy = other.centerline.interpolate(s) + rng.normal(0, 1.0, 2)
        if not 4.0 < float(np.linalg.norm(xy - ego_xy)) < radius_m:
            continue
        k = int(rng.choice(len(cats), p=probs))
        wlh = np.asarray(sizes[k])
        centers.append([xy[0], xy[1], wlh[2] / 2])
        wlhs.append(wlh)
        yaws.append(float(other.centerline.heading(s)))
        names.append(cats[k])
    boxes = BoxSet(
        np.asarray(centers), np.asarray(wlhs), np.asarray(yaws), tuple(names), np.arange(num_boxes)
    )
    return road_map, ego_xy, ego_yaw, boxes


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def benchmark_render(
    num_boxes: int = 40, repeats: int = 30, cfg: SensorConfig | None = None, seed: int = 0
) -> dict[str, float]:
    """Median wall time [ms] of a 6-camera render and of a LiDAR scan on `benchmark_scene`."""
    cfg = cfg or SensorConfig()
    road_map, ego_xy, ego_yaw, boxes = benchmark_scene(num_boxes, seed=seed)
    rig = build_rig(cfg)
    renderer = CameraRenderer(road_map, rig, cfg)
    lidar = LidarSimulator(rig, cfg, renderer.texture)
    return {
        "render_6cam_ms": _median_ms(lambda: renderer.render(ego_xy, ego_yaw, boxes), repeats),
        "lidar_scan_ms": _median_ms(lambda: lidar.scan(ego_xy, ego_yaw, boxes), repeats),
        "boxes_in_range": float(len(boxes)),
        "image_width": float(cfg.image_width),
        "lidar_rays": float(cfg.lidar_beams * cfg.lidar_azimuth_steps),
    }


if __name__ == "__main__":
    sys.stdout.write(json.dumps(benchmark_render()) + "\n")
