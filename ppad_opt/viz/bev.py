"""`draw_bev`: one sample in its planning frame, as a bird's-eye view on a matplotlib Axes.

Frame: LiDAR_TOP of the keyframe, x right, y forward, metres; the ego stands at the origin
heading +y. Drawn, bottom to top: ground-truth map polylines (solid) and the producer's map
polylines (dashed, alpha by score) in one colour per `MapClass`; ground-truth agent boxes at
t0 (outlines) with their GT futures (thin lines); predicted agents (filled, translucent) with
their forecast modes (alpha by P(detection) x P(mode), modes below `BevStyle.mode_min_prob`
left out, the rule of `metrics/predicted_collision.py`); the ego footprint; the GT, raw and
refined ego plans (lines with a marker per waypoint, from the origin); crosses on the
waypoints that `marks` flags. Agents share one colour per kind (vehicle, human, other):
ground truth outlined or solid, predictions filled or dashed.

Every artist carries a `gid` naming what it shows (`GIDS`), so callers and tests find them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from ppad_opt.boxes import rect_corners
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.plans.format import AgentForecasts, PlanRecord
from ppad_opt.plans.format import MapVectors as PredictedMap
from ppad_opt.types import VEHICLE_CLASSES, DetectionClass, MapClass, SampleRecord

__all__ = ["GIDS", "PLAN_KINDS", "BevStyle", "agent_kind", "draw_bev"]

PLAN_KINDS: tuple[str, ...] = ("raw", "refined")  # the plan kinds `marks` may flag
GIDS: tuple[str, ...] = (
    "gt_map", "pred_map", "gt_agent", "gt_agent_future", "pred_agent", "pred_mode", "ego",
    "plan_gt", "plan_raw", "plan_refined", "mark_raw", "mark_refined",
)  # fmt: skip
_VEHICLES = frozenset(int(c) for c in VEHICLE_CLASSES)


@dataclass(frozen=True)
class BevStyle:
    """Colours, limits, thresholds and sizes of a bird's-eye view (`draw_bev`, `render_*`).

    xlim_m / ylim_m: [m] planning-frame view; figsize_in x dpi gives the PNG size in pixels
    (10 x 11 in at 100 dpi = 1000 x 1100 px; even sizes, as h264 wants); map_colors: indexed by
    `MapClass`; mode_min_prob: forecast modes with P(det) x P(mode) below it are not drawn
    (`MetricsConfig.predicted_min_prob`); metrics: the ego footprint (length, width, centre
    ahead of the LiDAR origin) comes from it.
    """

    xlim_m: tuple[float, float] = (-15.0, 15.0)
    ylim_m: tuple[float, float] = (-10.0, 35.0)
    figsize_in: tuple[float, float] = (10.0, 11.0)
    dpi: int = 100
    axes_rect: tuple[float, float, float, float] = (0.08, 0.06, 0.66, 0.88)  # figure fraction
    legend_outside: bool = True  # right of the axes (else in its lower left corner)
    fps: int = 2  # [1/s] mp4 frame rate: keyframes are 0.5 s apart, so real time
    # --- map
    map_colors: tuple[str, str, str] = ("#f59f00", "#15aabf", "#212529")  # divider, ped, bound.
    map_linewidth: float = 1.0
    pred_map_linewidth: float = 1.4
    pred_map_min_alpha: float = 0.15  # [-] alpha = max(score, this)
    pred_map_min_score: float = 0.3  # [-] predicted elements below it are not drawn (clutter)
    # --- agents
    agent_colors: tuple[tuple[str, str], ...] = (  # by `agent_kind`
        ("vehicle", "#495057"), ("human", "#d9480f"), ("other", "#a47148"),
    )  # fmt: skip
    gt_agent_linewidth: float = 1.2
    gt_future_linewidth: float = 0.8
    gt_future_alpha: float = 0.6
    pred_agent_alpha: float = 0.35  # [-] fill alpha at detection score 1
    pred_agent_min_alpha: float = 0.08
    mode_min_prob: float = MetricsConfig.predicted_min_prob
    mode_linewidth: float = 1.2
    mode_min_alpha: float = 0.2  # [-] alpha = min_alpha + (1 - min_alpha) * P(det) P(mode)
    mode_end_markersize: float = 2.5  # [pt] dot on the last forecast step
    # --- ego and plans
    ego_facecolor: str = "#74c0fc"
    ego_edgecolor: str = "#1864ab"
    ego_linewidth: float = 1.2
    plan_colors: tuple[tuple[str, str], ...] = (
        ("gt", "#2f9e44"), ("raw", "#1c7ed6"), ("refined", "#ae3ec9"),
    )  # fmt: skip
    plan_linewidth: float = 2.0
    plan_markersize: float = 5.0
    mark_colors: tuple[tuple[str, str], ...] = (("raw", "#e03131"), ("refined", "#fd7e14"))
    mark_markersize: float = 16.0
    mark_markeredgewidth: float = 3.0
    # --- text
    legend_fontsize: float = 8.0
    legend_framealpha: float = 0.85
    legend_neutral: str = "0.3"  # grey of legend entries that stand for every class
    title_fontsize: float = 10.0
    label_fontsize: float = 9.0
    metrics: MetricsConfig = field(default_factory=MetricsConfig)

    @property
    def pixels(self) -> tuple[int, int]:
        """(width, height) of a rendered PNG [px]."""
        return round(self.figsize_in[0] * self.dpi), round(self.figsize_in[1] * self.dpi)

    def plan_color(self, kind: str) -> str:
        return dict(self.plan_colors)[kind]

    def mark_color(self, kind: str) -> str:
        return dict(self.mark_colors)[kind]

    def agent_color(self, kind: str) -> str:
        return dict(self.agent_colors)[kind]


def agent_kind(label: int) -> str:
    """The kind ("vehicle", "human", "other") of a `DetectionClass` label (-1: none)."""
    if label in _VEHICLES:
        return "vehicle"
    return "human" if label == DetectionClass.PEDESTRIAN else "other"


def _box_corners(center: np.ndarray, wlh: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 4, 2) [m] footprints of N boxes: center (N, >=2), wlh (N, 3), yaw (N,) [rad]."""
    c = np.asarray(center, dtype=np.float64)[:, :2]
    size = np.asarray(wlh, dtype=np.float64)
    return rect_corners(c, size[:, 1], size[:, 0], np.asarray(yaw, dtype=np.float64))


def _draw_map(ax: Axes, points: np.ndarray, label: np.ndarray, style: BevStyle,
              score: np.ndarray | None) -> set[int]:  # fmt: skip
    """One Line2D per polyline (solid for GT, dashed with alpha = score for predicted, those
    below `pred_map_min_score` left out); returns the classes drawn."""
    drawn: set[int] = set()
    for i, (pts, cls) in enumerate(zip(points, label, strict=True)):
        kw: dict[str, Any] = {"lw": style.map_linewidth, "gid": "gt_map", "zorder": 1}
        if score is not None:
            if float(score[i]) < style.pred_map_min_score:
                continue
            alpha = max(float(score[i]), style.pred_map_min_alpha)
            kw.update(lw=style.pred_map_linewidth, ls="--", alpha=alpha, gid="pred_map")
        ax.plot(pts[:, 0], pts[:, 1], color=style.map_colors[int(cls)], **kw)
        drawn.add(int(cls))
    return drawn


def _draw_gt_agents(ax: Axes, record: SampleRecord, style: BevStyle) -> set[str]:
    """Outlined boxes at t0 (one Polygon each) and their valid GT futures (one Line2D per
    agent with any valid step); returns the agent kinds drawn."""
    agents, fut = record.agents, record.agent_futures
    kinds: set[str] = set()
    for i, corners in enumerate(_box_corners(agents.center_m, agents.size_wlh_m, agents.yaw_rad)):
        kind = agent_kind(int(agents.label[i]))
        kinds.add(kind)
        color = style.agent_color(kind)
        ax.add_patch(Polygon(corners, closed=True, fill=False, edgecolor=color, zorder=2,
                             lw=style.gt_agent_linewidth, gid="gt_agent"))  # fmt: skip
        valid = fut.valid[i]
        if valid.any():
            path = np.vstack([agents.center_m[i, :2], fut.xy[i][valid]])
            ax.plot(path[:, 0], path[:, 1], color=color, lw=style.gt_future_linewidth,
                    alpha=style.gt_future_alpha, zorder=2, gid="gt_agent_future")  # fmt: skip
    return kinds


def _draw_forecasts(ax: Axes, fc: AgentForecasts, style: BevStyle) -> tuple[set[str], int]:
    """Filled boxes (alpha by detection score) and the modes worth drawing (one Line2D each,
    from the box centre); returns the agent kinds drawn and the number of modes drawn."""
    kinds: set[str] = set()
    det = (
        np.ones(len(fc.center_m))
        if fc.detection_score is None
        else np.asarray(fc.detection_score, float)
    )
    weight = np.asarray(fc.scores, dtype=np.float64) * det[:, None]  # (A, M)
    modes = np.asarray(fc.modes_xy, dtype=np.float64)
    span = 1.0 - style.pred_agent_min_alpha
    drawn = 0
    for i, corners in enumerate(_box_corners(fc.center_m, fc.size_wlh_m, fc.yaw_rad)):
        kind = agent_kind(int(fc.label[i]))
        kinds.add(kind)
        color = style.agent_color(kind)
        alpha = style.pred_agent_alpha * (style.pred_agent_min_alpha + span * float(det[i]))
        ax.add_patch(Polygon(corners, closed=True, facecolor=color, edgecolor="none",
                             alpha=alpha, zorder=3, gid="pred_agent"))  # fmt: skip
        for m in np.flatnonzero(weight[i] >= style.mode_min_prob):
            if not np.isfinite(modes[i, m]).all():
                continue
            path = np.vstack([fc.center_m[i, :2], modes[i, m]])
            w = min(float(weight[i, m]), 1.0)
            ax.plot(path[:, 0], path[:, 1], color=color, lw=style.mode_linewidth, zorder=3,
                    alpha=style.mode_min_alpha + (1.0 - style.mode_min_alpha) * w,
                    marker="o", markevery=[-1], ms=style.mode_end_markersize,
                    gid="pred_mode")  # fmt: skip
            drawn += 1
    return kinds, drawn


def _draw_ego(ax: Axes, style: BevStyle) -> None:
    cfg = style.metrics
    corners = rect_corners(np.array([0.0, cfg.ego_center_ahead_m]), cfg.ego_length_m,
                           cfg.ego_width_m, np.array(math.pi / 2))  # fmt: skip
    ax.add_patch(Polygon(corners, closed=True, facecolor=style.ego_facecolor, zorder=4,
                         edgecolor=style.ego_edgecolor, lw=style.ego_linewidth,
                         gid="ego"))  # fmt: skip


def _draw_plan(ax: Axes, kind: str, xy: np.ndarray, mark: np.ndarray | None,
               style: BevStyle) -> None:  # fmt: skip
    """The plan xy (T, 2) [m] from the origin; crosses on its waypoints where mark (T,)."""
    path = np.vstack([np.zeros((1, 2)), xy])
    ax.plot(path[:, 0], path[:, 1], color=style.plan_color(kind), lw=style.plan_linewidth,
            marker="o", ms=style.plan_markersize, zorder=5, gid=f"plan_{kind}")  # fmt: skip
    if mark is not None and mark.any():
        hit = xy[mark]
        ax.plot(hit[:, 0], hit[:, 1], ls="none", marker="x", color=style.mark_color(kind),
                ms=style.mark_markersize, mew=style.mark_markeredgewidth, zorder=6,
                gid=f"mark_{kind}")  # fmt: skip


def _check_marks(marks: Mapping[str, np.ndarray], plans: PlanRecord | None) -> None:
    for kind, mark in marks.items():
        if kind not in PLAN_KINDS:
            raise ValueError(f"marks: unknown plan kind {kind!r}; expected one of {PLAN_KINDS}")
        xy = None if plans is None else {"raw": plans.ego_plan}.get(kind, plans.ego_plan_refined)
        if xy is None:
            raise ValueError(f"marks[{kind!r}]: the plans have no {kind} plan to mark")
        if np.shape(mark) != (len(xy),):
            raise ValueError(f"marks[{kind!r}]: expected shape ({len(xy)},), got {np.shape(mark)}")


def draw_bev(
    ax: Axes,
    record: SampleRecord,
    plans: PlanRecord | None = None,
    *,
    marks: Mapping[str, np.ndarray] | None = None,
    style: BevStyle | None = None,
) -> None:
    """Draw `record` (and its `plans`, if given) on `ax` in the planning frame (module doc).

    plans: the sample's PlanRecord (same sample token): its `ego_plan` (T, 2) [m], optional
    `ego_plan_refined` (T, 2), `agent_forecasts` and `map_vectors`. marks: plan kind ("raw" |
    "refined") -> (T,) bool, the waypoints to cross out (e.g. collisions). ValueError for
    plans of another sample or marks of a missing plan or of the wrong shape.
    """
    style = style or BevStyle()
    marks = marks or {}
    if plans is not None and plans.sample_token != record.sample_token:
        raise ValueError(
            f"plans are for sample {plans.sample_token!r}, the record is {record.sample_token!r}"
        )
    _check_marks(marks, plans)
    grey = style.legend_neutral
    handles: list[Any] = []
    gt_map = record.map_vectors
    classes = _draw_map(ax, gt_map.points_m, gt_map.label, style, None)
    pred_map: PredictedMap | None = None if plans is None else plans.map_vectors
    if pred_map is not None and len(pred_map.label):
        classes |= _draw_map(ax, pred_map.points_m, pred_map.label, style, pred_map.score)
        handles.append(Line2D([], [], color=grey, ls="--", label="predicted map (dashed)"))
    for cls in sorted(classes):
        name = MapClass(cls).name.lower().replace("_", " ")
        handles.append(Line2D([], [], color=style.map_colors[cls], label=f"map: {name}"))
    kinds = _draw_gt_agents(ax, record, style)
    if kinds:
        handles.append(Patch(fill=False, edgecolor=grey, label="GT agent (t0) + GT future"))
    fc = None if plans is None else plans.agent_forecasts
    pred_kinds, n_modes = (set(), 0) if fc is None else _draw_forecasts(ax, fc, style)
    if pred_kinds:
        alpha = style.pred_agent_alpha
        handles.append(Patch(facecolor=grey, alpha=alpha, label="predicted agent"))
    if n_modes:
        label = f"forecast mode (P >= {style.mode_min_prob:g})"
        handles.append(Line2D([], [], color=grey, label=label))
    for kind, color in style.agent_colors:
        if kind in kinds | pred_kinds:
            handles.append(Patch(color=color, label=f"agent: {kind}"))
    _draw_ego(ax, style)
    handles.append(Patch(facecolor=style.ego_facecolor, edgecolor=style.ego_edgecolor, label="ego"))
    handles += _draw_plans(ax, record, plans, marks, style)
    _decorate(ax, record, plans, handles, style)


def _draw_plans(ax: Axes, record: SampleRecord, plans: PlanRecord | None,
                marks: Mapping[str, np.ndarray], style: BevStyle) -> list[Any]:  # fmt: skip
    """The GT (valid steps), raw and refined plans with their marks; the legend handles."""
    fut = record.ego_future
    plan_xy: dict[str, np.ndarray | None] = {"gt": fut.xy[fut.valid]}
    if plans is not None:
        plan_xy.update(raw=plans.ego_plan, refined=plans.ego_plan_refined)
    lines: list[Any] = []
    crosses: list[Any] = []
    for kind, xy in plan_xy.items():
        if xy is None:
            continue
        mark = None if kind not in marks else np.asarray(marks[kind], dtype=bool)
        _draw_plan(ax, kind, np.asarray(xy, dtype=np.float64), mark, style)
        lines.append(Line2D([], [], color=style.plan_color(kind), marker="o",
                            ms=style.plan_markersize, label=f"plan: {kind}"))  # fmt: skip
        if mark is not None and mark.any():
            crosses.append(Line2D([], [], ls="none", marker="x", color=style.mark_color(kind),
                                  mew=2, label=f"{kind}: collision / curb"))  # fmt: skip
    return lines + crosses


def _decorate(ax: Axes, record: SampleRecord, plans: PlanRecord | None, handles: list[Any],
              style: BevStyle) -> None:  # fmt: skip
    """Limits, equal aspect, grid, axis labels, title and legend."""
    ax.set_xlim(*style.xlim_m)
    ax.set_ylim(*style.ylim_m)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.tick_params(labelsize=style.label_fontsize)
    ax.set_xlabel("x [m] (right)", fontsize=style.label_fontsize)
    ax.set_ylabel("y [m] (forward)", fontsize=style.label_fontsize)
    speed = float(np.hypot(*record.ego_state.velocity_mps))
    status = None if plans is None else plans.refine_status
    refine = "" if status is None else f", refine {status}"
    ax.set_title(
        f"{record.sample_token[:8]}  {record.scene_name}  frame {record.frame_index}\n"
        f"command {record.command.name}, {speed:.1f} m/s{refine}",
        fontsize=style.title_fontsize,
    )
    where: dict[str, Any] = {"loc": "lower left", "ncol": 2}
    if style.legend_outside:
        where = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0}
    alpha = style.legend_framealpha
    ax.legend(handles=handles, fontsize=style.legend_fontsize, framealpha=alpha, **where)
