"""Pictures of a closed-loop run (`ppad viz --closedloop DIR --scenario NAME`): one BEV PNG per
frame of a driven scenario, centred on the ego in the map frame, and an mp4 with ffmpeg.

A frame shows the world's drivable area and lane centrelines, the other agents' boxes (static
objects hatched), the expert's box where the reference run had it at that time (dashed), the
route ahead, the ego's executed path so far and its box (red while it overlaps an agent,
orange while a caller marks it off the road). The map and the ego's box size come from the
world preset and seed recorded in `closedloop.json` (`load_run_scene`); the tracks from
`trajectories/<scenario>_<variant>.npz` (`read_tracks`). `draw_frame` draws one frame into a
given matplotlib Axes, so the report can lay frames out in strips.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from tqdm import tqdm

from ppad_opt.atomic import atomic_write_bytes
from ppad_opt.boxes import sat_overlap
from ppad_opt.geometry import box_corners_2d
from ppad_opt.viz.scene import SceneRender
from ppad_opt.world.drivable_area import drivable_area_polygons
from ppad_opt.world.generate import build_map
from ppad_opt.world.presets import preset
from ppad_opt.world.road_map import RoadMap

__all__ = [
    "HALF_EXTENT_M",
    "RunScene",
    "closedloop_frame_paths",
    "draw_frame",
    "ego_box",
    "load_run_scene",
    "read_run_summary",
    "read_tracks",
    "render_closedloop",
]

HALF_EXTENT_M = 40.0  # [m] half the side of a frame's square view


@dataclass(frozen=True, eq=False)
class RunScene:
    """What every frame of a run draws besides its tracks.

    road_map: the world's map; areas / holes: drivable-area outlines and their holes, (P, 2)
    each [m]; lanes: lane centrelines (P, 2) [m]; ego_length_m / ego_width_m: the ego box;
    rear_axle_to_center_m: its centre ahead of the rear axle (the tracked pose) [m].
    """

    road_map: RoadMap
    areas: tuple[np.ndarray, ...]
    holes: tuple[np.ndarray, ...]
    lanes: tuple[np.ndarray, ...]
    ego_length_m: float
    ego_width_m: float
    rear_axle_to_center_m: float


def read_run_summary(run_dir: str | Path) -> dict[str, Any]:
    """closedloop.json of a `ppad closedloop` output folder; FileNotFoundError naming
    `--closedloop` when the folder is not one."""
    path = Path(run_dir) / "closedloop.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"--closedloop {run_dir}: no closedloop.json (not a closed-loop run folder)"
        )
    data: dict[str, Any] = json.loads(path.read_text())
    return data


def load_run_scene(summary: Mapping[str, Any]) -> RunScene:
    """The map layers and ego size of the world a run's `closedloop.json` names."""
    world = preset(summary["world"]["preset"])
    road_map, _ = build_map(world, int(summary["world"]["seed"]))
    polygons = drivable_area_polygons(road_map)
    ev = world.ego_vehicle
    return RunScene(
        road_map=road_map,
        areas=tuple(np.asarray(p.exterior.coords) for p in polygons),
        holes=tuple(np.asarray(r.coords) for p in polygons for r in p.interiors),
        lanes=tuple(np.asarray(lane.centerline.xy) for lane in road_map.lanes),
        ego_length_m=ev.length_m,
        ego_width_m=ev.width_m,
        rear_axle_to_center_m=ev.rear_axle_to_center_m,
    )


def read_tracks(run_dir: str | Path, scenario: str, variant: str) -> dict[str, np.ndarray]:
    """The arrays of `trajectories/<scenario>_<variant>.npz` (`closedloop.job`); ValueError
    naming the scenarios the run has when there is no such file."""
    run = Path(run_dir)
    path = run / "trajectories" / f"{scenario}_{variant}.npz"
    if not path.is_file():
        known = sorted(p.stem for p in (run / "trajectories").glob("*.npz"))
        raise ValueError(
            f"--scenario {scenario} --variant {variant}: no {path}; the run has "
            f"{', '.join(known[:8]) or 'no trajectories'}"
        )
    with np.load(path) as npz:
        return {k: npz[k] for k in npz.files}


def closedloop_frame_paths(out: Path, scenario: str, variant: str, steps: range) -> list[Path]:
    """The PNG files `render_closedloop` writes for these steps."""
    return [out / f"{scenario}_{variant}_{k:04d}.png" for k in steps]


def render_closedloop(
    run_dir: str | Path,
    scenario: str,
    variant: str,
    out_dir: str | Path,
    mp4: bool = False,
    every: int = 5,
    progress: bool = True,
) -> SceneRender:
    """PNG frames (every `every` steps: 5 = the 2 Hz keyframe rate) of one driven scenario and
    with `mp4` `<scenario>_<variant>.mp4` (ffmpeg) in `out_dir`."""
    summary = read_run_summary(run_dir)
    tr = read_tracks(run_dir, scenario, variant)
    scene = load_run_scene(summary)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    steps = range(0, len(tr["ego_xy"]), max(every, 1))
    paths = closedloop_frame_paths(out, scenario, variant, steps)
    make_mp4 = mp4 and animation.writers.is_available("ffmpeg")
    message = "no mp4: ffmpeg is not available" if mp4 and not make_mp4 else ""
    final_mp4 = out / f"{scenario}_{variant}.mp4"
    tmp_mp4 = out / f".{final_mp4.stem}.tmp-{os.getpid()}-{secrets.token_hex(4)}.mp4"
    fig = Figure(figsize=(6.4, 6.4), dpi=100)
    FigureCanvasAgg(fig)
    dt = float(tr["dt_s"])
    try:
        with contextlib.ExitStack() as stack:
            writer = None
            if make_mp4:
                writer = animation.FFMpegWriter(fps=max(1, round(10 / max(every, 1))))
                stack.enter_context(writer.saving(fig, str(tmp_mp4), 100))
            for k, path in tqdm(
                list(zip(steps, paths, strict=True)),
                desc=f"viz {scenario}",
                unit="frame",
                disable=not progress,
            ):
                fig.clear()
                ax = fig.add_axes((0.02, 0.02, 0.96, 0.92))
                draw_frame(ax, tr, k, scene, f"{scenario} {variant} t={k * dt:.1f} s")
                buf = io.BytesIO()
                fig.savefig(buf, format="png")
                atomic_write_bytes(path, buf.getvalue())
                if writer is not None:
                    writer.grab_frame()
        if make_mp4:
            os.replace(tmp_mp4, final_mp4)
    finally:
        tmp_mp4.unlink(missing_ok=True)
    return SceneRender(tuple(paths), final_mp4 if make_mp4 else None, message)


def ego_box(scene: RunScene, xy: np.ndarray, yaw: float) -> np.ndarray:
    """(4, 2) corners [m] of the ego box of rear-axle pose (xy, yaw)."""
    center = xy + scene.rear_axle_to_center_m * np.array([np.cos(yaw), np.sin(yaw)])
    return np.asarray(box_corners_2d(center, scene.ego_length_m, scene.ego_width_m, yaw))


def draw_frame(
    ax: Any,
    tr: Mapping[str, np.ndarray],
    k: int,
    scene: RunScene,
    title: str,
    half_extent_m: float = HALF_EXTENT_M,
    off_road_m: float | None = None,
    title_size: float = 10.0,
) -> bool:
    """Draw step k of the tracks `tr` (`read_tracks`) into the Axes `ax`, centred on the ego
    over +-half_extent_m; off_road_m: the caller found the ego off the drivable area, a corner
    this far out [m] (orange box, "OFF ROAD <m>" in the title). Returns whether the ego box
    overlaps an agent ("COLLISION" in the title, red box)."""
    cx, cy = tr["ego_xy"][k]
    for polygons, face in ((scene.areas, "#e9ecef"), (scene.holes, "white")):
        ax.add_collection(
            PolyCollection(list(polygons), facecolors=face, edgecolors="#adb5bd", linewidths=0.8)
        )
    for xy in scene.lanes:
        ax.plot(xy[:, 0], xy[:, 1], color="#ced4da", lw=0.6, ls=(0, (4, 4)))
    route = tr["route_xy"]
    ax.plot(route[:, 0], route[:, 1], color="#2f9e44", lw=1.2, alpha=0.6)
    present = tr["agent_present"][:, k]
    size = tr["agent_size_wlh_m"]
    corners = np.asarray(
        box_corners_2d(tr["agent_xy"][:, k], size[:, 1], size[:, 0], tr["agent_yaw"][:, k])
    )
    near = present & (np.abs(tr["agent_xy"][:, k] - (cx, cy)).max(axis=1) < half_extent_m + 10)
    static = tr["agent_static"]
    ax.add_collection(
        PolyCollection(
            list(corners[near & ~static]),
            facecolors="#868e96",
            edgecolors="#343a40",
            linewidths=0.8,
        )
    )
    ax.add_collection(
        PolyCollection(
            list(corners[near & static]),
            facecolors="none",
            edgecolors="#868e96",
            hatch="///",
            linewidths=0.6,
        )
    )
    expert = ego_box(scene, tr["expert_xy"][k], float(tr["expert_yaw"][k]))
    ax.add_collection(
        PolyCollection(
            [expert], facecolors="none", edgecolors="#2f9e44", linestyles="--", linewidths=1.2
        )
    )
    ego = ego_box(scene, tr["ego_xy"][k], float(tr["ego_yaw"][k]))
    hit = bool(near.any() and (sat_overlap(ego[None], corners[near]) > 0).any())
    ax.plot(tr["ego_xy"][: k + 1, 0], tr["ego_xy"][: k + 1, 1], color="#1c7ed6", lw=1.5)
    face = "#e03131" if hit else "#fd7e14" if off_road_m is not None else "#74c0fc"
    ax.add_collection(PolyCollection([ego], facecolors=face, edgecolors="#1864ab", linewidths=1.4))
    ax.set_xlim(cx - half_extent_m, cx + half_extent_m)
    ax.set_ylim(cy - half_extent_m, cy + half_extent_m)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    flags = ("  COLLISION" if hit else "") + (
        f"  OFF ROAD {off_road_m:.1f} m" if off_road_m is not None else ""
    )
    ax.set_title(title + flags, fontsize=title_size)
    return hit
