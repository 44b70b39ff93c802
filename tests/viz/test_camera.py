"""The plans projected into CAM_FRONT: a pinhole worked out by hand, the drawn artists, and the
PNG of a tiny-world sample whose image the world rendered."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.types import CameraInfo
from ppad_opt.viz.camera import draw_camera, project_boxes, project_ground, render_camera
from tests.planners.tiny_cache import convert_tiny_world
from tests.plans.records import full_record

# camera at the LiDAR origin looking along +y: camera x = LiDAR x, camera y (down) = -z,
# camera z (forward) = y; f = 100 px, principal point (200, 100)
FORWARD = CameraInfo(
    channel="CAM_FRONT", image_path="none.jpg",
    intrinsics=np.array([[100.0, 0, 200], [0, 100, 100], [0, 0, 1]]),
    sensor_to_lidar=np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]]),
    width=400, height=200, timestamp_us=0,
)  # fmt: skip


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("camera") / "cache")


def test_ground_points_project_as_a_pinhole_by_hand() -> None:
    # (0, 10) 2 m below: camera (0, 2, 10) -> (200, 120); (1, 10) -> (210, 120); behind -> NaN
    uv = project_ground(np.array([[0.0, 10.0], [1.0, 10.0], [0.0, -5.0]]), FORWARD, -2.0)
    np.testing.assert_allclose(uv[:2], [[200.0, 120.0], [210.0, 120.0]])
    assert np.isnan(uv[2]).all()


def test_a_box_ahead_projects_as_its_corners_by_hand() -> None:
    """A 2 x 4 x 2 m box 10 m ahead, its length along +y: the front face (depth 12 m) spans
    u = 200 -+ 100 / 12, v = 100 -+ 100 / 12; the back face (8 m) 200 -+ 12.5. A box behind
    the camera, or straddling it, is all NaN."""
    centers = np.array([[0.0, 10.0, 0.0], [0.0, -10.0, 0.0], [0.0, 1.0, 0.0]])
    wlh = np.array([[2.0, 4.0, 2.0]] * 3)
    uv = project_boxes(centers, wlh, np.full(3, np.pi / 2), FORWARD)
    assert uv.shape == (3, 8, 2)
    front, back = uv[0, :4], uv[0, 4:]
    np.testing.assert_allclose(
        np.sort(np.unique(front[:, 0].round(9))), [200 - 100 / 12, 200 + 100 / 12]
    )
    np.testing.assert_allclose(
        np.sort(np.unique(front[:, 1].round(9))), [100 - 100 / 12, 100 + 100 / 12]
    )
    np.testing.assert_allclose(np.sort(np.unique(back[:, 0].round(9))), [187.5, 212.5])
    assert np.isnan(uv[1]).all() and np.isnan(uv[2]).all()
    assert project_boxes(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), FORWARD).shape == (
        0,
        8,
        2,
    )


def test_draw_camera_draws_each_plan_and_the_marked_steps(cache: Cache) -> None:
    record = cache.record(3)
    plans = full_record(record.sample_token)
    ax = Figure().add_subplot()
    marks = {"raw": np.eye(6, dtype=bool)[2]}
    draw_camera(ax, record, plans, np.zeros((900, 1600, 3)), marks=marks)
    gids = [line.get_gid() for line in ax.lines]
    assert gids.count("cam_plan_raw") == gids.count("cam_plan_refined") == 1
    assert gids.count("cam_plan_gt") == 1 and gids.count("cam_mark_raw") == 1
    front = next(c for c in record.cameras if c.channel == "CAM_FRONT")
    a = record.agents
    in_front = project_boxes(a.center_m, a.size_wlh_m, a.yaw_rad, front)
    boxes = int((~np.isnan(in_front).any(axis=(1, 2)) & (a.label >= 0)).sum())
    assert boxes > 0
    assert gids.count("cam_gt_box") == 12 * boxes
    with pytest.raises(ValueError, match="no camera 'CAM_NOSE'"):
        draw_camera(Figure().add_subplot(), record, plans, np.zeros((9, 16)), "CAM_NOSE")


def test_render_camera_writes_a_png_and_names_a_missing_image(cache: Cache, tmp_path) -> None:
    record = cache.record(0)
    png = render_camera(cache, 0, full_record(record.sample_token), out_png=tmp_path / "c.png")
    assert imread(png).shape[1] >= 900
    moved = tmp_path / "cache"
    shutil.copytree(cache.path, moved)
    manifest = json.loads((moved / "manifest.json").read_text())
    manifest["dataroot"] = str(tmp_path / "nowhere")
    (moved / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(FileNotFoundError, match=r"camera image .* is missing"):
        render_camera(open_cache(moved), 0, None, out_png=tmp_path / "d.png")
    assert not Path(tmp_path / "d.png").exists()
