"""The closed-loop part's pictures: constraint histograms, BEV strips of changed outcomes, mp4s.

- `kinematic_histograms_png`: per kinematic quantity of the executed trajectories (speed,
  accel, decel, lat_accel, jerk, curvature, yaw_rate; `closedloop.metrics.kinematic`), the
  per-scenario peak divided by its limit (1 = at the limit, the dashed line), raw and refined
  side by side in each bin. Ratios above `RATIO_CAP` are drawn in the last bin and counted in
  the legend, so one runaway scenario does not squash the others into the first bin.
- `event_step`: the step of the event whose outcome refinement changed, recomputed from the
  run's npz with the closed-loop metrics themselves: a collision's step is the first step of
  the first at-fault collision (`metrics.collisions.find_collisions`), a kerb strike's the
  first step at which drivable-area compliance fails (`metrics.drivable`, the step alone).
- `strip_png`: one PNG, raw above refined, of `STRIP_FRAMES` BEV frames around that step (the
  same times in both rows, the event's frame included), titled with their times.
- `outcome_mp4`: raw beside refined over the whole scenario at real time (ffmpeg; without it
  the reason is returned and nothing is written).
"""

from __future__ import annotations

import contextlib
import io
import os
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import animation
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from ppad_opt.atomic import atomic_write_bytes
from ppad_opt.closedloop.metrics import MetricsConfig, RoadIndex
from ppad_opt.closedloop.metrics.collisions import find_collisions
from ppad_opt.closedloop.metrics.drivable import drivable_area_compliance
from ppad_opt.closedloop.metrics.ego_lanes import EgoLanes, ego_lanes
from ppad_opt.closedloop.tracks import AgentTracks, EgoTrack
from ppad_opt.kinematics import KINEMATIC_QUANTITIES
from ppad_opt.report.plots import _COLOURS, _DPI
from ppad_opt.viz.closedloop_frames import RunScene, draw_frame

__all__ = [
    "RATIO_CAP",
    "STRIP_FRAMES",
    "STRIP_OFFSETS",
    "StepFlags",
    "event_step",
    "ffmpeg_available",
    "kinematic_histograms_png",
    "outcome_mp4",
    "step_flags",
    "strip_png",
    "strip_steps",
]

RATIO_CAP = 4.0  # peak / limit drawn at most this far right
STRIP_FRAMES = 5
STRIP_HALF_EXTENT_M = 20.0  # [m] a strip frame's half side: boxes large enough to read
STRIP_OFFSETS = (-20, -10, -5, 0, 10)  # [0.1 s steps] of a strip's frames from the event
MP4_EVERY = 2  # steps per mp4 frame (5 fps: real time at 0.1 s steps)


def _ratio_panel(ax: Any, q: str, ratios: Mapping[str, np.ndarray]) -> None:
    values = {k: v[np.isfinite(v)] for k, v in ratios.items()}
    ax.set_title(f"{q}: peak / limit", fontsize=10)
    if not any(v.size for v in values.values()):
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        return
    top = max(float(v.max()) for v in values.values() if v.size)
    hi = max(1.25, min(top, RATIO_CAP)) * 1.05
    over = [f"{int((v > hi).sum())} {k}" for k, v in values.items() if (v > hi).any()]
    if over:
        ax.set_title(f"{q}: peak / limit ({', '.join(over)} > {hi:.1f}: last bin)", fontsize=10)
    ax.hist([np.clip(v, 0.0, hi * 0.999) for v in values.values()],
            bins=np.linspace(0.0, hi, 22), color=[_COLOURS.get(k, "grey") for k in values],
            label=list(values))  # fmt: skip
    ax.axvline(1.0, color="black", linestyle="--", linewidth=1.0, label="limit")
    ax.set_xlabel("peak / limit [-]", fontsize=9)
    ax.set_ylabel("scenarios", fontsize=9)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.tick_params(labelsize=8)


def kinematic_histograms_png(
    rows: Sequence[Mapping[str, Any]], variants: Sequence[str], out_png: str | Path
) -> Path:
    """Write the histogram sheet (module docstring) of per_scenario.csv `rows` (columns
    `kinematic_<q>_peak` / `_limit`, one row per scenario and variant) to out_png."""
    cols = 4
    n_rows = -(-len(KINEMATIC_QUANTITIES) // cols)
    fig = Figure(figsize=(4.2 * cols, 3.3 * n_rows + 0.6), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    for i, q in enumerate(KINEMATIC_QUANTITIES):
        ratios = {
            v: np.array(
                [float(r[f"kinematic_{q}_peak"]) / float(r[f"kinematic_{q}_limit"])
                 for r in rows if r["variant"] == v]
            )
            for v in variants
        }  # fmt: skip
        _ratio_panel(fig.add_subplot(n_rows, cols, i + 1), q, ratios)
    n = len({r["scenario"] for r in rows})
    handles: list[Artist] = [
        Patch(color=_COLOURS.get(v, "grey"), label=f"{v} drive") for v in variants
    ]
    handles.append(Line2D([], [], color="black", linestyle="--", label="the limit (1)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=10,
               frameon=False)  # fmt: skip
    fig.suptitle(
        f"executed trajectories of {n} scenarios: per-scenario peak / limit of each kinematic "
        "constraint",
        fontsize=12,
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic_write_bytes(Path(out_png), buf.getvalue())


def _tracks(tr: Mapping[str, np.ndarray], scene: RunScene) -> tuple[EgoTrack, AgentTracks]:
    zeros = np.zeros(len(tr["ego_xy"]))
    ego = EgoTrack(
        xy=tr["ego_xy"], yaw=tr["ego_yaw"], speed_mps=tr["ego_speed_mps"],
        accel_mps2=tr["ego_accel_mps2"], steer_rad=tr.get("ego_steer_rad", zeros),
        dt_s=float(tr["dt_s"]), length_m=scene.ego_length_m, width_m=scene.ego_width_m,
        rear_axle_to_center_m=scene.rear_axle_to_center_m,
    )  # fmt: skip
    agents = AgentTracks(
        category=tuple(str(c) for c in tr["agent_category"]), size_wlh_m=tr["agent_size_wlh_m"],
        xy=tr["agent_xy"], yaw=tr["agent_yaw"], speed_mps=tr["agent_speed_mps"],
        present=tr["agent_present"], static=tr["agent_static"],
    )  # fmt: skip
    return ego, agents


@dataclass(frozen=True, eq=False)
class StepFlags:
    """Per step of one drive: `off_road` (N,) bool, drivable-area compliance fails at that
    step; `outside_m` (N,) the largest distance of a box corner outside the drivable area [m];
    `first_at_fault`: the first step of the first at-fault collision (None without one)."""

    off_road: np.ndarray
    outside_m: np.ndarray
    first_at_fault: int | None

    def off_road_m(self, k: int) -> float | None:
        """`outside_m` at step k when the step is off road, else None (`draw_frame`)."""
        return float(self.outside_m[k]) if self.off_road[k] else None


def step_flags(
    tr: Mapping[str, np.ndarray], scene: RunScene, road: RoadIndex, cfg: MetricsConfig
) -> StepFlags:
    """The events of one drive's tracks `tr` (`read_tracks`), step by step, as the metrics
    define them (module docstring)."""
    ego, agents = _tracks(tr, scene)
    corners = ego.corners()
    lanes = ego_lanes(road, corners, ego.center_xy)
    collisions = find_collisions(ego, agents, lanes.in_single_lane, cfg)
    at_fault = [c.step for c in collisions if c.at_fault]
    n = len(ego)
    off_road = np.zeros(n, dtype=bool)
    for k in range(n):
        one = EgoLanes(lanes.corner_in_lane[k : k + 1], lanes.in_single_lane[k : k + 1],
                       lanes.center_route[k : k + 1])  # fmt: skip
        off_road[k] = drivable_area_compliance(road, corners[k : k + 1], one, cfg)[0] == 0.0
    outside = road.outside_distance(corners.reshape(-1, 2)).reshape(n, 4).max(axis=1)
    return StepFlags(off_road, outside, min(at_fault) if at_fault else None)


def event_step(flags: StepFlags, event: str) -> int | None:
    """The step of `event` ("collision" or "kerb strike") in one drive (module docstring);
    None when the drive has none."""
    if event == "collision":
        return flags.first_at_fault
    hits = np.flatnonzero(flags.off_road)
    return int(hits[0]) if hits.size else None


def strip_steps(event: int, n_steps: int, frames: int = STRIP_FRAMES) -> list[int]:
    """Up to `frames` steps in [0, n_steps) around `event`, in time order: the event's step
    and those 2 s, 1 s, 0.5 s before and 1 s after it (`STRIP_OFFSETS`); where the drive is
    too short for some of them, the nearest other multiples of 0.5 s instead."""
    others = sorted(range(-40, 45, 5), key=lambda off: (abs(off), off < 0))
    chosen: list[int] = []
    for off in (*STRIP_OFFSETS, *others):
        k = event + off
        if 0 <= k < n_steps and k not in chosen and len(chosen) < frames:
            chosen.append(k)
    return sorted(chosen)


def _legend(fig: Figure) -> None:
    handles = [
        Patch(facecolor="#74c0fc", edgecolor="#1864ab", label="ego"),
        Patch(facecolor="#e03131", edgecolor="#1864ab", label="ego overlapping an agent"),
        Patch(facecolor="#fd7e14", edgecolor="#1864ab", label="ego off the drivable area"),
        Patch(facecolor="none", edgecolor="#2f9e44", linestyle="--", label="expert"),
        Patch(facecolor="#868e96", edgecolor="#343a40", label="agent"),
        Patch(facecolor="none", edgecolor="#868e96", hatch="///", label="static object"),
        Line2D([], [], color="#1c7ed6", lw=1.5, label="ego path so far"),
        Line2D([], [], color="#2f9e44", lw=1.2, alpha=0.6, label="route"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9,
               frameon=False)  # fmt: skip


def strip_png(
    tracks: Mapping[str, Mapping[str, np.ndarray]],
    flags: Mapping[str, StepFlags],
    scene: RunScene,
    steps: Sequence[int],
    event: int,
    title: str,
    out_png: str | Path,
) -> Path:
    """Write the BEV strip (module docstring): one row per variant of `tracks` (raw first),
    a column per step of `steps`; the column of step `event` is marked in its titles."""
    variants = list(tracks)
    cols = len(steps)
    fig = Figure(figsize=(3.3 * cols, 3.4 * len(variants) + 1.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(variants), cols, squeeze=False)
    for r, v in enumerate(variants):
        tr = tracks[v]
        dt = float(tr["dt_s"])
        for c, k in enumerate(steps):
            ax = axes[r][c]
            mark = " (event)" if k == event else ""
            draw_frame(ax, tr, k, scene, f"{v} t={k * dt:.1f} s{mark}", STRIP_HALF_EXTENT_M,
                       off_road_m=flags[v].off_road_m(k), title_size=9)  # fmt: skip
            if c == 0:
                ax.set_ylabel(v, fontsize=12)
            if k == event:
                for spine in ax.spines.values():
                    spine.set(color="#e03131", linewidth=2.0)
    fig.suptitle(title, fontsize=12)
    _legend(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic_write_bytes(Path(out_png), buf.getvalue())


def ffmpeg_available() -> bool:
    """Whether matplotlib finds ffmpeg (`animation.writers`)."""
    return bool(animation.writers.is_available("ffmpeg"))


def outcome_mp4(
    tracks: Mapping[str, Mapping[str, np.ndarray]],
    flags: Mapping[str, StepFlags],
    scene: RunScene,
    title: str,
    out_mp4: str | Path,
) -> Path:
    """Encode the variants of `tracks` side by side, every `MP4_EVERY` steps (module
    docstring), to out_mp4 under a temporary name, then rename; needs ffmpeg."""
    out = Path(out_mp4)
    tmp = out.with_name(f".{out.stem}.tmp-{os.getpid()}-{secrets.token_hex(4)}.mp4")
    variants = list(tracks)
    n = min(len(tracks[v]["ego_xy"]) for v in variants)
    fig = Figure(figsize=(6.4 * len(variants), 6.8), dpi=100)
    FigureCanvasAgg(fig)
    writer = animation.FFMpegWriter(fps=max(1, round(10 / MP4_EVERY)))
    try:
        with contextlib.ExitStack() as stack:
            stack.enter_context(writer.saving(fig, str(tmp), 100))
            for k in range(0, n, MP4_EVERY):
                fig.clear()
                for i, v in enumerate(variants):
                    width = 1.0 / len(variants)
                    ax = fig.add_axes((i * width + 0.01, 0.01, width - 0.02, 0.88))
                    t = k * float(tracks[v]["dt_s"])
                    draw_frame(ax, tracks[v], k, scene, f"{v} t={t:.1f} s",
                               off_road_m=flags[v].off_road_m(k))  # fmt: skip
                fig.suptitle(title, fontsize=12)
                writer.grab_frame()
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
