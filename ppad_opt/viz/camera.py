"""The plans projected into a camera image (CAM_FRONT by default): what the driver would see.

Each plan (GT, raw, refined; planning frame = LiDAR_TOP, metres) starts at the ego and is
lifted to the ground under the LiDAR (z = -(LiDAR height above the ego frame), the ego frame's
origin being on the ground), densified along its segments (so a line bends with the lens and
stops at the image border), moved into the camera by the inverse of `CameraInfo.sensor_to_lidar`
and projected with its intrinsics. Points closer than `min_depth_m` in front of the camera are
dropped. Marked (violating) waypoints get the same crosses as the BEV picture.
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
from ppad_opt.geometry import invert_rigid
from ppad_opt.plans.format import PlanRecord
from ppad_opt.types import CameraInfo, SampleRecord
from ppad_opt.viz.bev import BevStyle

__all__ = ["draw_camera", "project_ground", "render_camera"]

_STEPS_PER_SEGMENT = 10
_MIN_DEPTH_M = 0.5
_MIN_WIDTH_PX = 900


def project_ground(
    xy: np.ndarray, camera: CameraInfo, ground_z_m: float, min_depth_m: float = _MIN_DEPTH_M
) -> np.ndarray:
    """(N, 2) pixels (u right, v down) of planning-frame ground points xy (N, 2) [m] at height
    ground_z_m; NaN rows for points less than min_depth_m in front of the camera."""
    pts = np.column_stack([xy, np.full(len(xy), ground_z_m), np.ones(len(xy))])
    cam = (np.asarray(invert_rigid(camera.sensor_to_lidar)) @ pts.T).T[:, :3]
    uv = (camera.intrinsics @ cam.T).T
    out = uv[:, :2] / np.maximum(uv[:, 2:3], 1e-9)
    out[cam[:, 2] < min_depth_m] = np.nan
    return out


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
    ax.set_title(f"{record.sample_token[:8]}  {channel}: plans on the ground", fontsize=10)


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
