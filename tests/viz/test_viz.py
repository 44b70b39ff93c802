"""Bird's-eye views: the artists `draw_bev` adds (counted, by gid), the PNGs and frames that
`render_sample` / `render_scene` write, the mp4 with and without ffmpeg, the marks of a plan
driving into a predicted pedestrian, and `ppad viz` through its own parser."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib import animation
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.image import imread

from ppad_opt.data.cache import Cache
from ppad_opt.jobs.plan import plans_header
from ppad_opt.planners import GTPlanner
from ppad_opt.plans.format import AgentForecasts, MapVectors, PlanRecord, PlansError, write_plans
from ppad_opt.types import DetectionClass, SampleRecord
from ppad_opt.viz import (
    BevStyle,
    agent_kind,
    draw_bev,
    plan_marks,
    render_sample,
    render_scene,
    sample_index,
)
from ppad_opt.viz.cli_viz import add_viz_parser, run_viz
from tests.planners.tiny_cache import convert_tiny_world

SMALL = BevStyle(figsize_in=(4.0, 4.4), dpi=50)  # 200 x 220 px: fast frames
MOVING = 0  # scene-0061 frame 0: the ego drives at 12 m/s with a full 3 s future


@pytest.fixture(scope="module")
def cache(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return convert_tiny_world(tiny_world, tmp_path_factory.mktemp("viz") / "cache")


def two_agents_three_modes() -> AgentForecasts:
    """A car (detection 1.0) and a pedestrian (0.5); weights P(det) x P(mode) are
    [0.6, 0.3, 0.1] and [0.25, 0.225, 0.025]: 5 modes reach the 0.1 threshold."""
    modes = np.cumsum(np.ones((2, 3, 6, 2)), axis=2) + np.array([5.0, 10.0])
    return AgentForecasts(
        center_m=np.array([[5.0, 10.0, 0.0], [-4.0, 8.0, 0.0]]),
        size_wlh_m=np.array([[1.9, 4.5, 1.6], [0.7, 0.7, 1.8]]), yaw_rad=np.array([1.5, 0.0]),
        label=np.array([DetectionClass.CAR, DetectionClass.PEDESTRIAN], dtype=np.int64),
        modes_xy=modes, scores=np.array([[0.6, 0.3, 0.1], [0.5, 0.45, 0.05]]),
        detection_score=np.array([1.0, 0.5]),
    )  # fmt: skip


def three_map_vectors() -> MapVectors:
    rng = np.random.default_rng(3)
    return MapVectors(
        points_m=rng.normal(size=(3, 4, 2)) * 5, label=np.arange(3, dtype=np.int64),
        score=np.array([1.0, 0.5, 0.2]),
    )  # fmt: skip


def full_plans(record: SampleRecord, refined: bool = True) -> PlanRecord:
    """The GT plan as raw plan, a 1 m shifted copy as refined plan, forecasts, map."""
    gt = GTPlanner().plan(record)
    return dataclasses.replace(
        gt, ego_plan_refined=gt.ego_plan + np.array([1.0, 0.0]) if refined else None,
        refine_status="solved" if refined else None,
        agent_forecasts=two_agents_three_modes(), map_vectors=three_map_vectors(),
    )  # fmt: skip


def new_axes() -> Axes:
    fig = Figure(figsize=SMALL.figsize_in, dpi=SMALL.dpi)
    FigureCanvasAgg(fig)
    return fig.add_subplot()


def by_gid(ax: Axes) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for artist in [*ax.lines, *ax.patches]:
        out.setdefault(artist.get_gid() or "", []).append(artist)
    return out


def viz_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ppad")
    add_viz_parser(parser.add_subparsers(dest="command", required=True))
    return parser


# ----------------------------------------------------------------------------- draw_bev


def test_draw_bev_adds_one_artist_per_polyline_agent_mode_plan_and_mark(cache: Cache) -> None:
    record = cache.record(MOVING)
    plans = full_plans(record)
    marks = {"raw": np.array([0, 1, 0, 1, 0, 0], bool), "refined": np.eye(6, dtype=bool)[5]}
    ax = new_axes()
    draw_bev(ax, record, plans, marks=marks)
    got = by_gid(ax)
    assert len(got["gt_map"]) == len(record.map_vectors) > 0
    assert plans.map_vectors is not None
    shown = plans.map_vectors.score >= BevStyle().pred_map_min_score  # low scores not drawn
    assert len(got["pred_map"]) == int(shown.sum()) and 0 < shown.sum() < 3
    assert len(got["gt_agent"]) == len(record.agents) > 0
    assert len(got["gt_agent_future"]) == int(record.agent_futures.valid.any(axis=1).sum())
    assert len(got["pred_agent"]) == 2
    assert len(got["pred_mode"]) == 5  # the 0.1 weight counts, 0.025 and 0.05 do not
    assert len(got["ego"]) == 1
    for kind in ("gt", "raw", "refined"):
        (line,) = got[f"plan_{kind}"]
        np.testing.assert_allclose(line.get_xydata()[0], [0.0, 0.0])  # from the origin
        assert len(line.get_xydata()) == 7
    (raw_x,) = got["mark_raw"]
    np.testing.assert_allclose(raw_x.get_xydata(), plans.ego_plan[[1, 3]])
    (refined_x,) = got["mark_refined"]
    assert plans.ego_plan_refined is not None
    np.testing.assert_allclose(refined_x.get_xydata(), plans.ego_plan_refined[[5]])
    title = ax.get_title()
    for part in (record.sample_token[:8], record.scene_name, "frame 0", record.command.name):
        assert part in title
    assert ax.get_xlim() == (-15.0, 15.0) and ax.get_ylim() == (-10.0, 35.0)
    legend = ax.get_legend()
    assert legend is not None
    assert "raw: collision / curb" in [t.get_text() for t in legend.get_texts()]


def test_draw_bev_without_plans_draws_the_ground_truth_only(cache: Cache) -> None:
    ax = new_axes()
    draw_bev(ax, cache.record(MOVING), style=SMALL)
    got = by_gid(ax)
    assert set(got) == {"gt_map", "gt_agent", "gt_agent_future", "ego", "plan_gt"}


def test_draw_bev_with_empty_forecasts_and_map_draws_no_predictions(cache: Cache) -> None:
    record = cache.record(MOVING)
    z = np.zeros
    empty = dataclasses.replace(
        GTPlanner().plan(record),
        agent_forecasts=AgentForecasts(z((0, 3)), z((0, 3)), z(0), z(0, np.int64),
                                       z((0, 0, 6, 2)), z((0, 0))),
        map_vectors=MapVectors(z((0, 0, 2)), z(0, np.int64), z(0)),
    )  # fmt: skip
    ax = new_axes()
    draw_bev(ax, record, empty, style=SMALL)
    assert set(by_gid(ax)) == {"gt_map", "gt_agent", "gt_agent_future", "ego", "plan_gt",
                               "plan_raw"}  # fmt: skip


def test_draw_bev_rejects_marks_of_a_missing_plan_and_plans_of_another_sample(
    cache: Cache,
) -> None:
    record = cache.record(MOVING)
    plans = full_plans(record, refined=False)
    with pytest.raises(ValueError, match="no refined plan"):
        draw_bev(new_axes(), record, plans, marks={"refined": np.zeros(6, bool)})
    with pytest.raises(ValueError, match=r"expected shape \(6,\)"):
        draw_bev(new_axes(), record, plans, marks={"raw": np.zeros(4, bool)})
    other = dataclasses.replace(plans, sample_token=cache.tokens[1])
    with pytest.raises(ValueError, match=cache.tokens[1]):
        draw_bev(new_axes(), record, other)


def test_agent_kinds_follow_the_detection_classes() -> None:
    assert agent_kind(DetectionClass.TRUCK) == "vehicle"
    assert agent_kind(DetectionClass.PEDESTRIAN) == "human"
    assert agent_kind(DetectionClass.TRAFFIC_CONE) == "other"
    assert agent_kind(-1) == "other"


# ----------------------------------------------------------------------------- marks


def test_plan_into_a_predicted_pedestrian_is_marked_at_that_step_only(cache: Cache) -> None:
    record = cache.record(MOVING)
    gt = GTPlanner().plan(record)
    step3 = gt.ego_plan[2]  # 6 m between waypoints: the ego footprint reaches one step only
    pedestrian = AgentForecasts(
        center_m=np.array([[*step3, 0.0]]), size_wlh_m=np.array([[0.7, 0.7, 1.8]]),
        yaw_rad=np.zeros(1), label=np.array([DetectionClass.PEDESTRIAN]),
        modes_xy=np.tile(step3, (1, 1, 6, 1)), scores=np.ones((1, 1)),
    )  # fmt: skip
    marks = plan_marks(record, dataclasses.replace(gt, agent_forecasts=pedestrian))
    assert set(marks) == {"raw"}
    np.testing.assert_array_equal(marks["raw"], [False, False, True, False, False, False])


# ----------------------------------------------------------------------------- files


def test_sample_png_has_the_style_pixel_size(cache: Cache, tmp_path: Path) -> None:
    record = cache.record(MOVING)
    out = render_sample(cache, MOVING, full_plans(record), out_png=tmp_path / "s.png")
    image = imread(out)
    width, height = BevStyle().pixels
    assert image.shape == (height, width, 4)
    assert width >= 900 and height >= 900
    assert image[..., :3].std() > 0.05  # something drawn, not a blank page
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.png"]  # no temporary left


def test_scene_frames_are_written_in_frame_order(cache: Cache, tmp_path: Path) -> None:
    scene = cache.scenes[1]["name"]
    res = render_scene(cache, scene, None, tmp_path, style=SMALL, progress=False)
    expected = [i for i in range(len(cache)) if cache.scene_index[i] == 1]
    assert len(res.frames) == len(expected) == cache.scenes[1]["samples"]
    assert res.mp4 is None and res.message == ""
    for frame, i in zip(res.frames, expected, strict=True):
        record = cache.record(i)
        assert frame.name.startswith(f"{scene}_{record.frame_index:03d}_")
        assert record.sample_token[:8] in frame.name
        assert imread(frame).shape == (220, 200, 4)
    assert list(res.frames) == sorted(res.frames)


def test_scene_mp4_without_ffmpeg_gives_pngs_and_a_message(
    cache: Cache, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    scene = cache.scenes[0]["name"]
    res = render_scene(cache, scene, None, tmp_path, mp4=True, style=SMALL, progress=False)
    assert res.mp4 is None and "ffmpeg" in res.message
    assert len(res.frames) == cache.scenes[0]["samples"]
    assert sorted(tmp_path.iterdir()) == sorted(res.frames)


def test_scene_mp4_as_this_machine_allows(cache: Cache, tmp_path: Path) -> None:
    """With ffmpeg installed an mp4 is written; without, the unpatched path says why not."""
    scene = cache.scenes[0]["name"]
    res = render_scene(cache, scene, None, tmp_path, mp4=True, style=SMALL, progress=False)
    if animation.writers.is_available("ffmpeg"):
        assert res.mp4 == tmp_path / f"{scene}.mp4" and res.mp4.stat().st_size > 0
        assert res.message == ""
    else:
        assert res.mp4 is None and "ffmpeg" in res.message
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_unknown_token_scene_and_index_are_named(cache: Cache, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="'no-such-token'.*valid: " + cache.tokens[0]):
        sample_index(cache, "no-such-token")
    with pytest.raises(ValueError, match=r"'scene-9999'.*scene-0061"):
        render_scene(cache, "scene-9999", None, tmp_path, progress=False)
    with pytest.raises(ValueError, match="index 99 out of range"):
        render_sample(cache, 99, out_png=tmp_path / "x.png")


# ----------------------------------------------------------------------------- ppad viz


def write_cache_plans(cache: Cache, path: Path, digest: str | None = None) -> Path:
    """GT plans of every sample, the first with forecasts and a map (another dataset's
    fingerprint if `digest` is given)."""
    planner = GTPlanner()
    header = plans_header(cache, planner)
    if digest is not None:
        header = dataclasses.replace(
            header, dataset=dataclasses.replace(header.dataset, digest=digest)
        )
    records = list(planner.plan_cache(cache, range(len(cache))))
    records[MOVING] = full_plans(cache.record(MOVING), refined=False)
    return write_plans(path, header, records)


def test_run_viz_writes_a_sample_with_plans_and_prints_where(
    cache: Cache, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plans = write_cache_plans(cache, tmp_path / "p.jsonl")
    token = cache.tokens[MOVING]
    args = viz_parser().parse_args(
        ["viz", "--data", str(cache.path), "--plans", str(plans), "--sample", token,
         "--out", str(tmp_path / "out")]
    )  # fmt: skip
    assert run_viz(args) == 0
    (png,) = (tmp_path / "out").iterdir()
    assert token[:8] in png.name and imread(png).shape[2] == 4
    assert f"wrote {png}" in capsys.readouterr().out
    args.camera, args.out = True, str(tmp_path / "cam")
    assert run_viz(args) == 0
    names = sorted(p.name for p in (tmp_path / "cam").iterdir())
    assert names == [png.name, png.stem + "_cam.png"]


def test_run_viz_scene_by_index_and_errors(
    cache: Cache, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    parse = viz_parser().parse_args
    data, out = ["--data", str(cache.path)], ["--out", str(tmp_path / "o")]
    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    scene = cache.scenes[1]["name"]
    assert run_viz(parse(["viz", *data, "--scene", scene, *out, "--mp4", "--no-progress"])) == 0
    printed = capsys.readouterr().out
    assert f"wrote {cache.scenes[1]['samples']} frame(s) of {scene}" in printed
    assert "ffmpeg" in printed
    assert run_viz(parse(["viz", *data, "--index", "3", *out])) == 0
    with pytest.raises(ValueError, match="--mp4 needs --scene"):
        run_viz(parse(["viz", *data, "--index", "3", *out, "--mp4"]))
    with pytest.raises(ValueError, match="'scene-9999'"):
        run_viz(parse(["viz", *data, "--scene", "scene-9999", *out]))
    with pytest.raises(ValueError, match="--index 20 out of range"):
        run_viz(parse(["viz", *data, "--index", "20", *out]))
    other = write_cache_plans(cache, tmp_path / "other.jsonl", digest="0" * 16)
    with pytest.raises(PlansError, match="dataset"):
        run_viz(parse(["viz", *data, "--plans", str(other), "--index", "0", *out]))
    with pytest.raises(SystemExit):  # exactly one of --sample / --index / --scene
        parse(["viz", *data, *out])
