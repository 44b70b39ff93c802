"""Pictures of a closed-loop run (`ppad viz --closedloop DIR --scenario NAME`): one BEV PNG per
frame of a driven scenario, centred on the ego in the map frame, and an mp4 with ffmpeg.

A frame shows the world's drivable area and lane centrelines, the other agents' boxes (static
objects hatched), the expert's box where the reference run had it at that time (dashed), the
route ahead, the ego's executed path so far and its box (red while it overlaps an agent).
The map comes from the world preset and seed recorded in `closedloop.json`; the tracks from
`trajectories/<scenario>_<variant>.npz`.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
from pathlib import Path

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

__all__ = ["closedloop_frame_paths", "render_closedloop"]

HALF_EXTENT_M = 40.0
EGO_LENGTH_M, EGO_WIDTH_M, REAR_TO_CENTER_M = 4.084, 1.85, 1.44


def _tracks(run_dir: Path, scenario: str, variant: str) -> dict[str, np.ndarray]:
    path = run_dir / "trajectories" / f"{scenario}_{variant}.npz"
    if not path.is_file():
        known = sorted(p.stem for p in (run_dir / "trajectories").glob("*.npz"))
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
    run = Path(run_dir)
    summary_path = run / "closedloop.json"
    if not summary_path.is_file():
        raise FileNotFoundError(f"--closedloop {run}: no closedloop.json (not a closed-loop run)")
    summary = json.loads(summary_path.read_text())
    tr = _tracks(run, scenario, variant)
    road_map, _ = build_map(preset(summary["world"]["preset"]), int(summary["world"]["seed"]))
    polygons = drivable_area_polygons(road_map)
    areas = [np.asarray(p.exterior.coords) for p in polygons]
    holes = [np.asarray(r.coords) for p in polygons for r in p.interiors]
    lanes = [lane.centerline.xy for lane in road_map.lanes]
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
                _draw(fig, tr, k, areas, holes, lanes, f"{scenario} {variant} t={k * 0.1:.1f} s")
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


def _ego_box(xy: np.ndarray, yaw: float) -> np.ndarray:
    center = xy + REAR_TO_CENTER_M * np.array([np.cos(yaw), np.sin(yaw)])
    return np.asarray(box_corners_2d(center, EGO_LENGTH_M, EGO_WIDTH_M, yaw))


def _draw(
    fig: Figure,
    tr: dict[str, np.ndarray],
    k: int,
    areas: list[np.ndarray],
    holes: list[np.ndarray],
    lanes: list[np.ndarray],
    title: str,
) -> None:
    fig.clear()
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.92))
    cx, cy = tr["ego_xy"][k]
    ax.add_collection(
        PolyCollection(areas, facecolors="#e9ecef", edgecolors="#adb5bd", linewidths=0.8)
    )
    ax.add_collection(
        PolyCollection(holes, facecolors="white", edgecolors="#adb5bd", linewidths=0.8)
    )
    for xy in lanes:
        ax.plot(xy[:, 0], xy[:, 1], color="#ced4da", lw=0.6, ls=(0, (4, 4)))
    route = tr["route_xy"]
    ax.plot(route[:, 0], route[:, 1], color="#2f9e44", lw=1.2, alpha=0.6, label="route")
    present = tr["agent_present"][:, k]
    size = tr["agent_size_wlh_m"]
    corners = np.asarray(
        box_corners_2d(tr["agent_xy"][:, k], size[:, 1], size[:, 0], tr["agent_yaw"][:, k])
    )
    near = present & (np.abs(tr["agent_xy"][:, k] - (cx, cy)).max(axis=1) < HALF_EXTENT_M + 10)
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
    expert = _ego_box(tr["expert_xy"][k], float(tr["expert_yaw"][k]))
    ax.add_collection(
        PolyCollection(
            [expert], facecolors="none", edgecolors="#2f9e44", linestyles="--", linewidths=1.2
        )
    )
    ego = _ego_box(tr["ego_xy"][k], float(tr["ego_yaw"][k]))
    hit = bool(near.any() and (sat_overlap(ego[None], corners[near]) > 0).any())
    ax.plot(tr["ego_xy"][: k + 1, 0], tr["ego_xy"][: k + 1, 1], color="#1c7ed6", lw=1.5)
    ax.add_collection(
        PolyCollection(
            [ego], facecolors="#e03131" if hit else "#74c0fc", edgecolors="#1864ab", linewidths=1.4
        )
    )
    ax.set_xlim(cx - HALF_EXTENT_M, cx + HALF_EXTENT_M)
    ax.set_ylim(cy - HALF_EXTENT_M, cy + HALF_EXTENT_M)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title + ("  COLLISION" if hit else ""), fontsize=10)
