"""Bird's-eye-view pictures of cache samples and scenes, with their plans (`ppad viz`).

`draw_bev` draws one sample in its planning frame on a matplotlib Axes; `render_sample` /
`render_scene` write PNGs (and an mp4 when ffmpeg is available); `camera` projects the plans
into CAM_FRONT (`render_camera`); `cli_viz` is the subcommand.
"""

from ppad_opt.viz.bev import GIDS, PLAN_KINDS, BevStyle, agent_kind, draw_bev
from ppad_opt.viz.camera import draw_camera, project_ground, render_camera
from ppad_opt.viz.scene import (
    SceneRender,
    frame_filename,
    plan_marks,
    render_sample,
    render_scene,
    sample_index,
    scene_indices,
    scene_name_of,
)

__all__ = [
    "GIDS",
    "PLAN_KINDS",
    "BevStyle",
    "SceneRender",
    "agent_kind",
    "draw_bev",
    "draw_camera",
    "frame_filename",
    "plan_marks",
    "project_ground",
    "render_camera",
    "render_sample",
    "render_scene",
    "sample_index",
    "scene_indices",
    "scene_name_of",
]
