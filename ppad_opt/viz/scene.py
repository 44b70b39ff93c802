"""PNG pictures of cache samples (`render_sample`) and of whole scenes (`render_scene`).

Figures are `matplotlib.figure.Figure` objects on an Agg canvas, so no global backend is
switched and nothing needs a display. Files are written atomically (`ppad_opt.atomic`): a PNG
is rendered into memory and moved into place, an mp4 is encoded under a temporary name and
renamed. The mp4 needs ffmpeg (`matplotlib.animation.writers.is_available("ffmpeg")`); without
it `render_scene` still writes every PNG and says why there is no mp4.

`plan_marks` finds the waypoints worth crossing out: collisions with the plans' own predicted
agents, with the GT boxes (`box` detector) and curb crossings.
"""

from __future__ import annotations

import contextlib
import io
import os
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm import tqdm

from ppad_opt.atomic import atomic_write_bytes
from ppad_opt.data.cache import Cache
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.metrics.predicted_collision import predicted_collisions
from ppad_opt.metrics.sample_metrics import evaluate_plans
from ppad_opt.plans.format import PlanRecord
from ppad_opt.types import SampleRecord
from ppad_opt.viz.bev import BevStyle, draw_bev

__all__ = [
    "MARK_DETECTOR",
    "SceneRender",
    "frame_filename",
    "plan_marks",
    "render_sample",
    "render_scene",
    "sample_index",
    "scene_indices",
    "scene_name_of",
]

MARK_DETECTOR = "box"  # the GT collision detector whose hits `plan_marks` flags
_SHOWN = 5  # valid names listed in an unknown-name error


@dataclass(frozen=True)
class SceneRender:
    """What `render_scene` wrote: frames (PNG paths in frame order), the mp4 (None if not
    made) and a message saying why there is no mp4 ("" when there is one or none was asked)."""

    frames: tuple[Path, ...]
    mp4: Path | None
    message: str


def _listing(names: list[str]) -> str:
    more = f", ... ({len(names)} in all)" if len(names) > _SHOWN else ""
    return ", ".join(names[:_SHOWN]) + more


def scene_name_of(cache: Cache, index: int) -> str:
    """The scene name of cache sample `index` (from the manifest, no scene file is read)."""
    return str(cache.scenes[int(cache.scene_index[index])]["name"])


def sample_index(cache: Cache, token: str) -> int:
    """Cache index of `token`; ValueError naming it and a few valid tokens otherwise."""
    if token not in cache:
        raise ValueError(f"unknown sample token {token!r}; valid: {_listing(list(cache.tokens))}")
    return cache.index_of(token)


def scene_indices(cache: Cache, scene_name: str) -> list[int]:
    """Cache indices of the samples of scene `scene_name`, in frame order; ValueError naming
    it and a few valid scene names if the cache has no such scene."""
    js = [j for j, s in enumerate(cache.scenes) if s["name"] == scene_name]
    if not js:
        names = [str(s["name"]) for s in cache.scenes]
        raise ValueError(f"unknown scene {scene_name!r}; valid: {_listing(names)}")
    rows = np.flatnonzero(np.isin(cache.scene_index, js))
    order = np.lexsort((cache.frame_index[rows], cache.scene_index[rows]))
    return [int(i) for i in rows[order]]


def frame_filename(record: SampleRecord) -> str:
    """`<scene>_<frame:03d>_<token[:8]>.png`: sorts in frame order within a scene."""
    return f"{record.scene_name}_{record.frame_index:03d}_{record.sample_token[:8]}.png"


def plan_marks(
    record: SampleRecord, plans: PlanRecord, cfg: MetricsConfig | None = None
) -> dict[str, np.ndarray]:
    """Plan kind ("raw", and "refined" if present) -> (T,) bool: the waypoint's ego footprint
    overlaps a considered predicted agent (`predicted_collisions`), a GT box (`MARK_DETECTOR`)
    or crosses a road boundary (`evaluate_plans` curb). PlanError for a plan of the wrong shape.
    """
    cfg = cfg or MetricsConfig()
    kinds = {"raw": plans.ego_plan, "refined": plans.ego_plan_refined}
    present = {k: np.asarray(xy, dtype=np.float64) for k, xy in kinds.items() if xy is not None}
    metrics = evaluate_plans(record, list(present.values()), cfg)
    return {
        kind: predicted_collisions(xy, plans.agent_forecasts, cfg)
        | m.collision[MARK_DETECTOR]
        | m.curb
        for (kind, xy), m in zip(present.items(), metrics, strict=True)
    }


def _new_figure(style: BevStyle) -> Figure:
    fig = Figure(figsize=style.figsize_in, dpi=style.dpi)
    FigureCanvasAgg(fig)
    return fig


def _draw_frame(
    fig: Figure,
    record: SampleRecord,
    plans: PlanRecord | None,
    marks: Mapping[str, np.ndarray] | None,
    style: BevStyle,
) -> bytes:
    """Clear `fig`, draw one sample on a fresh Axes and return the PNG bytes."""
    fig.clear()
    ax = fig.add_axes(style.axes_rect)
    ax.set_anchor("W")  # equal aspect shrinks the box: keep it left, the legend to its right
    draw_bev(ax, record, plans, marks=marks, style=style)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=style.dpi)
    return buf.getvalue()


def _record(cache: Cache, index: int) -> SampleRecord:
    if not 0 <= index < len(cache):
        raise ValueError(f"sample index {index} out of range: the cache has {len(cache)} samples")
    return cache.record(index)


def render_sample(
    cache: Cache,
    index: int,
    plans: PlanRecord | None = None,
    *,
    out_png: str | Path,
    marks: Mapping[str, np.ndarray] | None = None,
    style: BevStyle | None = None,
) -> Path:
    """Write the bird's-eye view (`draw_bev`) of cache sample `index` to `out_png`, a PNG of
    `style.pixels` pixels; returns the path. ValueError for an index out of range or plans
    of another sample."""
    style = style or BevStyle()
    png = _draw_frame(_new_figure(style), _record(cache, index), plans, marks, style)
    return atomic_write_bytes(out_png, png)


def render_scene(
    cache: Cache,
    scene_name: str,
    plans_by_token: Mapping[str, PlanRecord] | None,
    out_dir: str | Path,
    mp4: bool = False,
    style: BevStyle | None = None,
    *,
    marks_by_token: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    progress: bool = True,
) -> SceneRender:
    """One PNG per sample of scene `scene_name` in `out_dir` (`frame_filename`, frame order),
    and with `mp4` also `<scene>.mp4` at `style.fps` if ffmpeg is available.

    plans_by_token / marks_by_token: the plans and marks (`draw_bev`) of the samples that have
    them. ValueError naming an unknown scene. A missing ffmpeg is no error: the result's mp4
    is None and its message says why.
    """
    style = style or BevStyle()
    indices = scene_indices(cache, scene_name)
    plans_by_token = plans_by_token or {}
    marks_by_token = marks_by_token or {}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    message = ""
    make_mp4 = mp4 and animation.writers.is_available("ffmpeg")
    if mp4 and not make_mp4:
        message = "no mp4: ffmpeg is not available (install it, or set animation.ffmpeg_path)"
    final_mp4 = out / f"{scene_name}.mp4"
    tmp_mp4 = out / f".{final_mp4.stem}.tmp-{os.getpid()}-{secrets.token_hex(4)}.mp4"
    fig = _new_figure(style)
    frames: list[Path] = []
    try:
        with contextlib.ExitStack() as stack:
            writer = None
            if make_mp4:
                writer = animation.FFMpegWriter(fps=style.fps)
                stack.enter_context(writer.saving(fig, str(tmp_mp4), style.dpi))
            for i in tqdm(indices, desc=f"viz {scene_name}", unit="frame", disable=not progress):
                record = cache.record(i)
                token = record.sample_token
                png = _draw_frame(
                    fig, record, plans_by_token.get(token), marks_by_token.get(token), style
                )
                frames.append(atomic_write_bytes(out / frame_filename(record), png))
                if writer is not None:
                    writer.grab_frame()
        if make_mp4:
            os.replace(tmp_mp4, final_mp4)
    finally:
        tmp_mp4.unlink(missing_ok=True)
    return SceneRender(tuple(frames), final_mp4 if make_mp4 else None, message)
