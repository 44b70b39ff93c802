"""The plans and boxes projected into a camera image (CAM_FRONT by default): what the driver
would see, and whether the annotations line up with the pixels (a wrong frame, extrinsic or
intrinsic shows at once as boxes beside their cars).

Each plan (GT, raw, refined; planning frame = LiDAR_TOP, metres) starts at the ego and is
lifted to the ground under the LiDAR (z = -(LiDAR height above the ego frame), the ego frame's
origin being on the ground), densified along its segments (so a line bends with the lens and
stops at the image border), moved into the camera by the inverse of `CameraInfo.sensor_to_lidar`
and projected with its intrinsics. Points closer than `min_depth_m` in front of the camera are
dropped. Marked (violating) waypoints get the same crosses as the BEV picture. The GT boxes of
the record (`AgentBoxes`, planning frame) and, when the plans carry them, the detected boxes
with a detection score of at least `_MIN_DETECTION_SCORE` are drawn as 3D wireframes
(`geometry.box_corners_3d`), each only when all its corners are in front of the camera.
"""

from __future__ import annotations

import io
import itertools
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ppad_opt.atomic import atomic_write_bytes
from ppad_opt.data.cache import Cache
from ppad_opt.geometry import box_corners_3d, invert_rigid
from ppad_opt.plans.format import PlanRecord
from ppad_opt.types import CameraInfo, SampleRecord
from ppad_opt.viz.bev import BevStyle

__all__ = ["draw_camera", "project_boxes", "project_ground", "project_points", "render_camera"]

_STEPS_PER_SEGMENT = 10
_MIN_DEPTH_M = 0.5
_MIN_WIDTH_PX = 900
_MIN_DETECTION_SCORE = 0.3
# the 12 edges of a `box_corners_3d` box: front face, back face, the four joining them
_BOX_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
              (0, 4), (1, 5), (2, 6), (3, 7))  # fmt: skip


def project_points(
    xyz: np.ndarray, camera: CameraInfo, min_depth_m: float = _MIN_DEPTH_M
) -> np.ndarray:
    """(N, 2) pixels (u right, v down) of planning-frame points xyz (N, 3) [m]; NaN rows for
    points less than min_depth_m in front of the camera."""
    pts = np.column_stack([xyz, np.ones(len(xyz))])
    cam = (np.asarray(invert_rigid(camera.sensor_to_lidar)) @ pts.T).T[:, :3]
    uv = (camera.intrinsics @ cam.T).T
    out = uv[:, :2] / np.maximum(uv[:, 2:3], 1e-9)
    out[cam[:, 2] < min_depth_m] = np.nan
    return out


def project_ground(
    xy: np.ndarray, camera: CameraInfo, ground_z_m: float, min_depth_m: float = _MIN_DEPTH_M
) -> np.ndarray:
    """(N, 2) pixels of planning-frame ground points xy (N, 2) [m] at height ground_z_m
    (`project_points`)."""
    return project_points(np.column_stack([xy, np.full(len(xy), ground_z_m)]), camera, min_depth_m)


def project_boxes(
    center_m: np.ndarray, size_wlh_m: np.ndarray, yaw_rad: np.ndarray, camera: CameraInfo
) -> np.ndarray:
    """(N, 8, 2) pixels of the corners of N planning-frame boxes (`box_corners_3d` order);
    a box with any corner less than `_MIN_DEPTH_M` in front of the camera is all NaN."""
    if len(center_m) == 0:
        return np.zeros((0, 8, 2))
    corners = np.asarray(box_corners_3d(np.asarray(center_m, dtype=np.float64),
                                        np.asarray(size_wlh_m, dtype=np.float64),
                                        np.asarray(yaw_rad, dtype=np.float64)))  # fmt: skip
    uv = project_points(corners.reshape(-1, 3), camera).reshape(-1, 8, 2)
    uv[np.isnan(uv).any(axis=(1, 2))] = np.nan
    return uv


def _draw_boxes(ax: Axes, uv: np.ndarray, color: str, label: str, gid: str) -> None:
    """Wireframes of the projected boxes uv (N, 8, 2) that are in front of the camera."""
    first = True
    for box in uv:
        if np.isnan(box).any():
            continue
        for a, b in _BOX_EDGES:
            ax.plot(box[[a, b], 0], box[[a, b], 1], color=color, lw=1.2, gid=gid,
                    label=label if first else None)  # fmt: skip
            first = False


def _densified(plan: np.ndarray) -> np.ndarray:
    """(T * n + 1, 2) points along the plan from the origin, n per segment."""
    path = np.vstack([np.zeros((1, 2)), plan])
    t = np.linspace(0.0, 1.0, _STEPS_PER_SEGMENT, endpoint=False)
    segs = [a + (b - a) * t[:, None] for a, b in itertools.pairwise(path)]
    return np.vstack([*segs, path[-1:]])


def draw_camera(
    ax: Axes,
    record: SampleRecord,
    plans: PlanRecord | None,
    image: np.ndarray,
    channel: str = "CAM_FRONT",
    marks: Mapping[str, np.ndarray] | None = None,
    style: BevStyle | None = None,
) -> None:
    """Show `image` (H, W[, 3]) of camera `channel` of `record` with the plans on the ground."""
    style = style or BevStyle()
    camera = next((c for c in record.cameras if c.channel == channel), None)
    if camera is None:
        names = [c.channel for c in record.cameras]
        raise ValueError(f"sample {record.sample_token} has no camera {channel!r} (has {names})")
    ground = -float(record.lidar_to_ego[2, 3])
    ax.imshow(image, extent=(0, camera.width, camera.height, 0))
    gt = record.ego_future.xy[record.ego_future.valid.astype(bool)]
    kinds: dict[str, np.ndarray] = {"gt": gt}
    if plans is not None:
        kinds["raw"] = np.asarray(plans.ego_plan)
        if plans.ego_plan_refined is not None:
            kinds["refined"] = np.asarray(plans.ego_plan_refined)
    boxes = record.agents
    keep = np.asarray(boxes.label) >= 0
    _draw_boxes(ax, project_boxes(boxes.center_m[keep], boxes.size_wlh_m[keep], boxes.yaw_rad[keep],
                                  camera), "limegreen", "GT boxes", "cam_gt_box")  # fmt: skip
    fc = None if plans is None else plans.agent_forecasts
    if fc is not None:
        score = fc.detection_score
        sel = np.ones(len(fc.center_m), bool) if score is None else score >= _MIN_DETECTION_SCORE
        _draw_boxes(ax, project_boxes(fc.center_m[sel], fc.size_wlh_m[sel], fc.yaw_rad[sel],
                                      camera), "orange",
                    f"detections (score >= {_MIN_DETECTION_SCORE})", "cam_det_box")  # fmt: skip
    for kind, plan in kinds.items():
        if len(plan) == 0:
            continue
        uv = project_ground(_densified(plan), camera, ground)
        ax.plot(uv[:, 0], uv[:, 1], color=style.plan_color(kind), lw=style.plan_linewidth + 1,
                label=f"plan: {kind}", gid=f"cam_plan_{kind}")  # fmt: skip
        mark = None if marks is None else marks.get(kind)
        if mark is not None and mark.any():
            hit = project_ground(plan[np.asarray(mark, dtype=bool)], camera, ground)
            ax.plot(hit[:, 0], hit[:, 1], "x", color=style.mark_color(kind),
                    ms=style.mark_markersize, mew=3, gid=f"cam_mark_{kind}")  # fmt: skip
    ax.set_xlim(0, camera.width)
    ax.set_ylim(camera.height, 0)
    ax.set_axis_off()
    ax.legend(loc="lower right", fontsize=9)
    ax.set_title(f"{record.sample_token[:8]}  {channel}: plans on the ground, boxes",
                 fontsize=10)  # fmt: skip


def render_camera(
    cache: Cache,
    index: int,
    plans: PlanRecord | None = None,
    *,
    out_png: str | Path,
    channel: str = "CAM_FRONT",
    marks: Mapping[str, np.ndarray] | None = None,
    style: BevStyle | None = None,
) -> Path:
    """Write `draw_camera` of cache sample `index` (its image read from the cache's dataroot)
    to out_png; FileNotFoundError naming the image when it is missing."""
    from matplotlib.image import imread

    record = cache.record(index)
    camera = next((c for c in record.cameras if c.channel == channel), None)
    if camera is None:
        raise ValueError(f"sample {record.sample_token} has no camera {channel!r}")
    path = Path(cache.manifest["dataroot"]) / camera.image_path
    if not path.is_file():
        raise FileNotFoundError(f"camera image {path} of sample {record.sample_token} is missing")
    image = imread(path)
    scale = max(1.0, _MIN_WIDTH_PX / camera.width)  # small renders are enlarged to be readable
    fig = Figure(figsize=(scale * camera.width / 100, scale * camera.height / 100 + 0.4), dpi=100)
    FigureCanvasAgg(fig)
    draw_camera(fig.add_axes((0, 0, 1, 0.94)), record, plans, image, channel, marks, style)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic_write_bytes(Path(out_png), buf.getvalue())
